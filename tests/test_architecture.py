"""The package's shape as a contract: layers, no import cycles, no private names across modules.

The layers (pyproject.toml, ``[tool.importlinter]``) are, top to bottom::

    cli | api > output > design > sweeps > analysis > model > base

and imports only go down.  These tests run import-linter on that contract, and
show that the contract can fail (an upward import added to the graph is found).
"""

from __future__ import annotations

import ast
import sys
import tomllib
from pathlib import Path

import grimp
import pytest

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "idapbc_cli"


def _layers() -> list[str]:
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["importlinter"]
    (contract,) = [c for c in cfg["contracts"] if c["type"] == "layers"]
    return list(contract["layers"])


@pytest.fixture(scope="module")
def graph() -> grimp.ImportGraph:
    return grimp.build_graph("idapbc_cli", exclude_type_checking_imports=True, cache_dir=None)


def test_import_linter_contracts_are_kept(monkeypatch: pytest.MonkeyPatch) -> None:
    from importlinter.cli import lint_imports

    monkeypatch.chdir(ROOT)
    assert lint_imports(config_filename=str(ROOT / "pyproject.toml"), no_cache=True, no_logo=True) == 0


def test_every_module_lives_in_a_layer() -> None:
    layers = {p.strip() for layer in _layers() for p in layer.split("|")}
    for path in PKG.rglob("*.py"):
        rel = path.relative_to(PKG).parts
        top = rel[0].removesuffix(".py")
        assert top in layers | {"__init__", "__main__"}, f"{path} is in no layer of the contract"


def test_an_upward_import_breaks_the_contract(graph: grimp.ImportGraph) -> None:
    g = grimp.build_graph("idapbc_cli", exclude_type_checking_imports=True, cache_dir=None)
    layers = tuple(_layers())

    def illegal(gr: grimp.ImportGraph) -> set[tuple[str, str]]:
        found = gr.find_illegal_dependencies_for_layers(layers=layers, containers={"idapbc_cli"})
        return {(d.importer, d.imported) for d in found}

    assert illegal(g) == set()
    g.add_import(importer="idapbc_cli.analysis.check", imported="idapbc_cli.output.render", line_number=1, line_contents="x")
    assert ("idapbc_cli.analysis", "idapbc_cli.output") in illegal(g)


def _cycles(adj: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on: set[str] = set()
    stack: list[str] = []
    out: list[list[str]] = []
    counter = 0
    for root in sorted(adj):
        if root in index:
            continue
        work = [(root, iter(sorted(adj[root])))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on.add(root)
        while work:
            v, it = work[-1]
            for w in it:
                if w not in index:
                    index[w] = low[w] = counter
                    counter += 1
                    stack.append(w)
                    on.add(w)
                    work.append((w, iter(sorted(adj.get(w, ())))))
                    break
                if w in on:
                    low[v] = min(low[v], index[w])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[v])
                if low[v] == index[v]:
                    comp = []
                    while True:
                        w = stack.pop()
                        on.discard(w)
                        comp.append(w)
                        if w == v:
                            break
                    if len(comp) > 1:
                        out.append(sorted(comp))
    return out


def test_cycle_finder_finds_a_cycle() -> None:
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_cycles_between_modules(graph: grimp.ImportGraph) -> None:
    mods = {m for m in graph.modules if m.startswith("idapbc_cli")}
    adj = {m: {x for x in graph.find_modules_directly_imported_by(m) if x in mods} for m in mods}
    # A package's __init__ is imported with each of its modules; it is not a cycle of the code.
    assert _cycles(adj) == []


def _private_imports(text: str, label: str) -> list[str]:
    """``label:line: name`` for each private name imported from the package in ``text``."""
    found = []
    for node in ast.walk(ast.parse(text)):
        if isinstance(node, ast.ImportFrom) and (node.level > 0 or (node.module or "").startswith("idapbc_cli")):
            found += [
                f"{label}:{node.lineno}: {a.name}"
                for a in node.names
                if a.name.startswith("_") and not a.name.startswith("__")
            ]
    return found


def test_no_private_name_is_imported_across_modules() -> None:
    assert _private_imports("from .writers import Failures, _shortfalls\n", "x") == ["x:1: _shortfalls"]
    assert _private_imports("from idapbc_cli.model.system import _real\n", "x") == ["x:1: _real"]
    bad = [s for p in sorted(PKG.rglob("*.py")) for s in _private_imports(p.read_text(), str(p.relative_to(ROOT)))]
    assert bad == []


def test_every_module_says_what_it_owns() -> None:
    for path in PKG.rglob("*.py"):
        doc = ast.get_docstring(ast.parse(path.read_text()))
        assert doc and len(doc) > 40, f"{path.relative_to(ROOT)} has no docstring saying what it owns"


def test_python_dash_m_runs_the_cli() -> None:
    import subprocess

    out = subprocess.run([sys.executable, "-m", "idapbc_cli", "--version"], capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 0 and out.stdout.strip().endswith(__import__("idapbc_cli").__version__)
