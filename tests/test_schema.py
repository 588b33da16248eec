"""Tests of the shipped JSON Schemas and ``idapbc schema``.

The conftest plugin validates every JSON document any test makes the CLI print;
the tests here make sure the paths that matter are among them (every bundled
system, invalid input, symbolic mode, scans, the classical route, several files,
sweeps and merges), that a schema rejects what it must (so the plugin can fail),
and that the additive keys other work will add are accepted.
"""

from __future__ import annotations

import copy
import json
from collections import Counter
from importlib import resources
from pathlib import Path

import pytest
from conftest import VALIDATORS, validate_document
from typer.testing import CliRunner

from idapbc_cli.cli import app
from idapbc_cli.output.schema import ALIASES, SCHEMAS

ROOT = Path(__file__).resolve().parents[1]
SYSTEMS = ROOT / "systems"
DATA = Path(__file__).parent / "data"
BUNDLED = sorted(SYSTEMS.glob("*.yaml"))


def run(*args: object) -> tuple[int, str, str]:
    r = CliRunner().invoke(app, [str(a) for a in args])
    assert r.exception is None or isinstance(r.exception, SystemExit), repr(r.exception)
    return r.exit_code, r.stdout, r.stderr


def checked(args: list[object], schema: str, validated: Counter[str]) -> tuple[int, object]:
    """Run the CLI; its stdout must be a JSON document the plugin validated as ``schema``."""
    before = validated[schema]
    code, out, _ = run(*args)
    doc = json.loads(out)
    assert validated[schema] == before + 1, f"the plugin did not validate {args} as {schema}"
    assert validate_document(doc) == schema  # and once more, explicitly
    return code, doc


# ----------------------------------------------------------------------------- idapbc schema


@pytest.mark.parametrize("name", [*ALIASES, *SCHEMAS])
def test_schema_command_prints_the_shipped_file(name: str) -> None:
    code, out, err = run("schema", name)
    assert code == 0 and err == ""
    sid = ALIASES.get(name, name)
    shipped = resources.files("idapbc_cli.output.schemas").joinpath(SCHEMAS[sid]).read_text(encoding="utf-8")
    assert out == shipped if shipped.endswith("\n") else out == shipped + "\n"
    doc = json.loads(out)
    assert doc["title"] == sid
    assert doc["$schema"] == "https://json-schema.org/draft/2020-12/schema"


def test_unknown_schema_exits_2_with_the_list() -> None:
    code, out, err = run("schema", "idapbc.check/2")
    assert code == 2 and out == ""
    assert err.strip() == (
        "schema 'idapbc.check/2': unknown; known schemas: check (idapbc.check/1),"
        " validate (idapbc.validate/1), sweep (idapbc.sweep/1), invariants (idapbc.invariants/1),"
        " tune (idapbc.tune/1), region (idapbc.region/1), sweep-meta (idapbc.sweep-meta/1)"
    )


def test_schemas_are_valid_draft_2020_12() -> None:
    from jsonschema import Draft202012Validator

    for sid in SCHEMAS:
        Draft202012Validator.check_schema(VALIDATORS[sid].schema)


def test_schemas_are_package_data() -> None:
    # pyproject ships idapbc_cli/output/schemas/*.json; every schema id maps to a file there.
    names = {p.name for p in resources.files("idapbc_cli.output.schemas").iterdir()}
    assert set(SCHEMAS.values()) <= names


# ----------------------------------------------------------------------------- check and validate


@pytest.mark.parametrize("path", BUNDLED, ids=lambda p: p.stem)
def test_check_json_of_every_bundled_system_is_valid(path: Path, validated: Counter[str]) -> None:
    code, doc = checked(["check", path, "--json"], "idapbc.check/1", validated)
    assert isinstance(doc, dict) and doc["exit_code"] == code


@pytest.mark.parametrize("path", BUNDLED, ids=lambda p: p.stem)
def test_validate_json_of_every_bundled_system_is_valid(path: Path, validated: Counter[str]) -> None:
    code, doc = checked(["validate", path, "--json"], "idapbc.validate/1", validated)
    assert code == 0 and isinstance(doc, dict) and doc["ok"] is True


def test_check_json_symbolic(validated: Counter[str]) -> None:
    # a1 free: entries of alpha/beta become sympy text, signs stay undecided.
    code, doc = checked(["check", SYSTEMS / "pendubot.yaml", "--set", "a1=null", "--json"], "idapbc.check/1", validated)
    assert isinstance(doc, dict)
    assert code == 3 and doc["verdict"] == "inconclusive"
    assert any(isinstance(e, str) for row in doc["beta"] for e in row)


def test_check_json_invalid_input(tmp_path: Path, validated: Counter[str]) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\ncoordinates: [q1]\nM: [[1]]\nV: 'q1 ^ 2'\n")
    code, doc = checked(["check", bad, "--json"], "idapbc.check/1", validated)
    assert code == 2 and isinstance(doc, dict) and set(doc) == {"schema", "file", "errors"}


def test_validate_json_invalid_input(validated: Counter[str]) -> None:
    code, doc = checked(["validate", DATA / "several_mistakes.yaml", "--json"], "idapbc.validate/1", validated)
    assert code == 2 and isinstance(doc, dict) and len(doc["errors"]) > 1


def test_several_files_give_an_array(tmp_path: Path, validated: Counter[str]) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: [\n")
    code, doc = checked(["check", SYSTEMS / "cable_robot.yaml", bad, "--json"], "idapbc.check/1", validated)
    assert code == 2 and isinstance(doc, list) and len(doc) == 2
    code, doc = checked(["validate", SYSTEMS / "cable_robot.yaml", bad, "--json"], "idapbc.validate/1", validated)
    assert code == 2 and isinstance(doc, list) and len(doc) == 2


def test_check_json_scan_and_classical_route(validated: Counter[str]) -> None:
    _, doc = checked(["check", SYSTEMS / "pendubot.yaml", "--scan", "--scan-range", "1:1e5", "--json"], "idapbc.check/1", validated)
    assert isinstance(doc, dict) and doc["scan"] is not None
    _, doc = checked(["check", DATA / "iwp_vdn.yaml", "--json"], "idapbc.check/1", validated)
    assert isinstance(doc, dict) and doc["classical"] is not None


def test_check_json_failed_model_check(validated: Counter[str]) -> None:
    code, doc = checked(["check", DATA / "checks" / "M_pd_bad.yaml", "--json"], "idapbc.check/1", validated)
    assert code == 1 and isinstance(doc, dict) and doc["alpha"] is None


# ----------------------------------------------------------------------------- sweep and merge


def test_sweep_and_merge_json_are_valid(tmp_path: Path, validated: Counter[str]) -> None:
    grid = ["--grid", "k1=1:10:3", "--grid", "k2=1:10:2", "--linearize"]
    _, whole = checked(["sweep", SYSTEMS / "cable_robot.yaml", *grid, "--format", "json"], "idapbc.sweep/1", validated)
    shards = []
    for i in range(2):
        out = tmp_path / f"s{i}.json"
        before = validated["idapbc.sweep/1"]
        code, _, _ = run("sweep", SYSTEMS / "cable_robot.yaml", *grid, "--format", "json", "--shard", f"{i}/2", "-o", out)
        assert code == 0 and validated["idapbc.sweep/1"] == before + 1
        shards.append(out)
    before = validated["idapbc.sweep/1"]
    code, out, _ = run("merge", *shards)
    assert code == 0 and validated["idapbc.sweep/1"] == before + 1
    assert json.loads(out) == whole


def test_sweep_json_from_a_point_file(tmp_path: Path, validated: Counter[str]) -> None:
    pts = tmp_path / "points.csv"
    pts.write_text("k\n100\n3000\n")
    code, doc = checked(["sweep", SYSTEMS / "pendubot.yaml", "--points", pts, "--format", "json"], "idapbc.sweep/1", validated)
    assert code == 0 and isinstance(doc, dict) and doc["source"] == {"points": str(pts)}


# ----------------------------------------------------------------------------- what the schemas accept and reject


def _golden(name: str) -> dict:
    return json.loads((Path(__file__).parent / "golden" / name).read_text())


def test_the_sidecar_of_a_csv_sweep_and_merge_is_valid(tmp_path: Path) -> None:
    """``idapbc schema sweep-meta`` describes the OUT.meta.json a CSV sweep and a CSV merge
    write (grid and point-file sources), and rejects a sidecar whose identity is not strings
    or whose digest is not a sha256 (so the check can fail)."""
    import hashlib

    from jsonschema import Draft202012Validator

    code, text, _ = run("schema", "sweep-meta")
    assert code == 0
    validator = Draft202012Validator(json.loads(text))
    assert validator.schema == VALIDATORS["idapbc.sweep-meta/1"].schema
    grid = ["--grid", "k=100:20000:5:log"]
    shards = []
    for i in range(2):
        out = tmp_path / f"s{i}.csv"
        code, _, _ = run("sweep", SYSTEMS / "pendubot.yaml", *grid, "--shard", f"{i}/2", "-o", out)
        assert code == 0
        shards.append(out)
    pts = tmp_path / "points.csv"
    pts.write_text("k,X0\n1000,27\n2000,40\n")
    from_points = tmp_path / "p.csv"
    assert run("sweep", SYSTEMS / "pendubot.yaml", "--points", pts, "-o", from_points)[0] == 0
    merged = tmp_path / "all.csv"
    assert run("merge", *shards, "-o", merged)[0] == 0
    docs = {}
    for csv_path in (*shards, from_points, merged):
        doc = json.loads((tmp_path / (csv_path.name + ".meta.json")).read_text())
        assert list(validator.iter_errors(doc)) == [], csv_path
        # what the schema says of the digest and size holds for the file beside it
        data = csv_path.read_bytes()
        assert doc["digest"] == "sha256:" + hashlib.sha256(data).hexdigest() and doc["bytes"] == len(data)
        assert doc["columns"] == data.decode().splitlines()[0].split(",")
        docs[csv_path.name] = doc
    # the grid of 5 points in 2 shards: 3 and 2 rows; the merged output is the run of one shard
    assert [docs[f"s{i}.csv"]["sweep"]["rows"] for i in range(2)] == ["3", "2"]
    assert docs["all.csv"]["sweep"]["shard"] == "0/1" and docs["all.csv"]["sweep"]["rows"] == "5"
    assert "points" in docs["p.csv"]["source"] and "grid" in docs["s0.csv"]["source"]
    bad = copy.deepcopy(docs["s0.csv"])
    bad["sweep"]["rows"] = 3
    assert list(validator.iter_errors(bad))
    bad = copy.deepcopy(docs["s0.csv"])
    bad["digest"] = "md5:abc"
    assert list(validator.iter_errors(bad))


def test_invariants_json_found_and_not_found_are_valid(validated: Counter[str]) -> None:
    checked(["invariants", SYSTEMS / "cable_robot.yaml", "--json"], "idapbc.invariants/1", validated)
    checked(["invariants", DATA / "no_closed_form.yaml", "--json"], "idapbc.invariants/1", validated)
    # and the schema can fail: a derived invariant without its expression is rejected
    _, out = checked(["invariants", DATA / "toy.yaml", "--json"], "idapbc.invariants/1", validated)
    assert isinstance(out, dict)
    broken = copy.deepcopy(out)
    del broken["invariants"][0]["expr"]
    with pytest.raises(AssertionError, match="violates idapbc.invariants/1"):
        validate_document(broken)


def test_additive_keys_are_accepted() -> None:
    doc = _golden("check_pendubot.json")
    doc["future_key"] = {"kind": "added later", "anything": [1, 2]}  # (correction now has its own schema)
    doc["bounds"]["k"]["note"] = "new key in a nested object"
    assert validate_document(doc) == "idapbc.check/1"


def test_sweep_identity_metadata_is_accepted() -> None:
    doc = {
        "schema": "idapbc.sweep/1", "system": "s", "file": "s.yaml", "swept": ["k"],
        "source": {"grid": [{"name": "k", "start": 1.0, "stop": 2.0, "num": 2, "log": False}]},
        "description": "k", "points": 2, "fixed": {}, "linearize": False, "tolerance": 1e-9,
        "checks": [{"id": "M_pd", "kind": "once", "status": "pass", "detail": "ok"}],
        "columns": ["index", "k", "verdict", "reason", "feasible"],
        "identity": {"sha256": "0" * 64, "shard": "0/2", "total": 2},  # a header added by other work
        "rows": [{"index": 0, "k": 1.0, "verdict": "fail", "reason": "infeasible", "feasible": False}],
        "summary": {"points": 1, "verdicts": {"pass": 0, "fail": 1, "inconclusive": 0}, "feasible": 0,
                    "model_failed": 0, "cases": {}},
    }  # fmt: skip
    assert validate_document(doc) == "idapbc.sweep/1"


@pytest.mark.parametrize(
    ("mutate", "where"),
    [
        (lambda d: d.pop("verdict"), "(root)"),
        (lambda d: d.update(verdict="maybe"), "verdict"),
        (lambda d: d.update(exit_code=0), "exit_code"),  # fail with exit code 0
        (lambda d: d["checks"][0].update(status="ok"), "checks/0/status"),
        (lambda d: d["bounds"]["k"].update(lower="2444"), "bounds/k/lower"),
        (lambda d: d["linearization"]["eigenvalues"].append([1.0]), "linearization/eigenvalues"),
        (lambda d: d.update(robustness={"margins": None}), "robustness"),
        # issue 19: every linearization carries its figures, with the stable warning codes
        (lambda d: d["linearization"].pop("figures"), "linearization"),
        (lambda d: d["linearization"]["figures"].update(warnings=["slow"]), "linearization/figures/warnings/0"),
        (lambda d: d["linearization"]["figures"].update(zeta_min=1.5), "linearization/figures/zeta_min"),
        (lambda d: d["linearization"]["figures"]["K"].pop("K_qqdot"), "linearization/figures/K"),
        (lambda d: d["linearization"]["figures"].update(time_scale_source="plant"), "linearization/figures/time_scale_source"),
    ],
)
def test_check_schema_rejects(mutate, where: str) -> None:  # type: ignore[no-untyped-def]
    doc = copy.deepcopy(_golden("check_pendubot.json"))
    assert doc["verdict"] == "fail" and doc["exit_code"] == 1
    mutate(doc)
    with pytest.raises(AssertionError, match="violates idapbc.check/1") as info:
        validate_document(doc)
    assert f"  at {where}" in str(info.value)


def test_check_json_robustness_is_valid(validated: Counter[str]) -> None:
    """Margins and a box (the corrected cart-pole over M_c +-10% and an actuator range) validate."""
    _, doc = checked(
        ["check", "--correct", SYSTEMS / "cart_pole.yaml", "--perturb", "M_c=-10%:+10%", "--actuator-gain", "0.9:1.1",
         "--samples", "16", "--json"], "idapbc.check/1", validated,
    )  # fmt: skip
    rob = doc["robustness"]  # type: ignore[index]
    assert rob["margins"]["fragile"] is True and rob["box"]["verdict"] == "fail" and rob["box"]["points"] == 20
    bad = copy.deepcopy(doc)
    bad["robustness"]["box"]["verdict"] = "maybe"  # type: ignore[index]
    with pytest.raises(AssertionError, match="violates idapbc.check/1"):
        validate_document(bad)


def test_error_documents_must_carry_their_problems() -> None:
    with pytest.raises(AssertionError):
        validate_document({"schema": "idapbc.validate/1", "file": "x.yaml", "errors": []})
    with pytest.raises(AssertionError):
        validate_document({"schema": "idapbc.validate/1", "file": "x.yaml", "errors": [{"message": "m"}]})
    with pytest.raises(AssertionError):
        validate_document({"schema": "idapbc.check/1", "file": "x.yaml"})


def test_golden_files_are_valid() -> None:
    for name in ("check_pendubot.json", "check_cable_robot.json"):
        assert validate_document(_golden(name)) == "idapbc.check/1"
