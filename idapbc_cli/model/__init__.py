"""The model layer: a system file's text (spec, expr), the :class:`System` it builds, the gains' parser and
the sympy front door (``from_sympy``).  It imports only :mod:`idapbc_cli.base`.
"""
