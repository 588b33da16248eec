"""The JSON Schemas of idapbc's JSON outputs: which exist, and their text.

This module owns the mapping from a schema name to the schema file shipped in
:mod:`idapbc_cli.output.schemas` (package data).  ``idapbc schema NAME`` prints one.  Besides the
documents the commands print, ``idapbc.sweep-meta/1`` describes the sidecar
``OUT.meta.json`` a CSV sweep or merge writes (:func:`idapbc_cli.sweeps.writers.sidecar_doc`).
The formats are additive: every schema lists the keys that are always present
as ``required`` and lets objects carry keys it does not name, so that a key
added later (a sweep-identity header, an exactness correction) does not need a
new version.  Validating documents against these schemas is the tests' job
(they use ``jsonschema``); the package itself does not depend on it.
"""

from __future__ import annotations

import json
from importlib import resources
from typing import Any

from ..base.errors import UsageError

#: Schema id -> file name in :mod:`idapbc_cli.output.schemas`.
SCHEMAS: dict[str, str] = {
    "idapbc.check/1": "check.json",
    "idapbc.validate/1": "validate.json",
    "idapbc.sweep/1": "sweep.json",
    "idapbc.invariants/1": "invariants.json",
    "idapbc.tune/1": "tune.json",
    "idapbc.region/1": "region.json",
    "idapbc.sweep-meta/1": "sweep-meta.json",
}

#: Short names accepted by ``idapbc schema`` next to the full ids.
ALIASES: dict[str, str] = {
    "check": "idapbc.check/1",
    "validate": "idapbc.validate/1",
    "sweep": "idapbc.sweep/1",
    "invariants": "idapbc.invariants/1",
    "tune": "idapbc.tune/1",
    "region": "idapbc.region/1",
    "sweep-meta": "idapbc.sweep-meta/1",
}


def resolve(name: str) -> str:
    """The schema id for a full id or a short name.

    Parameters
    ----------
    name
        ``idapbc.check/1`` or ``check`` (likewise validate, sweep, invariants).

    Returns
    -------
    str
        The full schema id.

    Raises
    ------
    UsageError
        For an unknown name; the message lists the known ones.
    """
    key = ALIASES.get(name, name)
    if key not in SCHEMAS:
        known = ", ".join(f"{a} ({full})" for a, full in ALIASES.items())
        raise UsageError(f"schema {name!r}: unknown; known schemas: {known}")
    return key


def schema_text(name: str) -> str:
    """The text of one schema file, as shipped.

    Parameters
    ----------
    name
        A full id or a short name (see :func:`resolve`).

    Returns
    -------
    str
        The JSON text of the schema.
    """
    return resources.files("idapbc_cli.output.schemas").joinpath(SCHEMAS[resolve(name)]).read_text(encoding="utf-8")


def load_schema(name: str) -> dict[str, Any]:
    """One schema as a dict (see :func:`schema_text`)."""
    doc: dict[str, Any] = json.loads(schema_text(name))
    return doc
