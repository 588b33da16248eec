"""The design layer: the controller export, the invariants' derivation and the tuner.
"""
