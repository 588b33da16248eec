"""JSON Schemas (draft 2020-12) of idapbc's JSON outputs, shipped as package data.

The files are read by :mod:`idapbc_cli.output.schema`; nothing here is imported at run time.
"""
