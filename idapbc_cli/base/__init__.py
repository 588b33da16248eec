"""The bottom layer: the error hierarchy, the deadline, exact-arithmetic primitives and text formatting.

It imports nothing else of the package.
"""
