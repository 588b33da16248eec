"""docs/method.md is the method's reference, and nothing in the repository points outside it.

The docstrings cite docs/method.md by section title, as ``docs/method.md, "Title"``
or ``docs/method.md "Title"`` (several titles may follow, joined by commas or
"and", and may wrap across lines). Every title cited that way must be a heading
of docs/method.md, so that a reader who follows a citation finds the section.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
METHOD = ROOT / "docs" / "method.md"

#: Files that must not cite anything outside the repository.
CHECKED = sorted(
    [
        *(ROOT / "idapbc_cli").rglob("*.py"),
        ROOT / "README.md",
        ROOT / "CHANGELOG.md",
        *(ROOT / "docs").glob("*.md"),
        *(p for p in (ROOT / "systems").rglob("*") if p.is_file()),
        *(p for p in (ROOT / "tests").glob("*.py") if p.name != "test_docs.py"),  # this file names them
        *(ROOT / "bench").glob("*.py"),
    ]
)

#: What a reference to a file outside the repository looks like.
FORBIDDEN = ("MATH.md", "../shared", "/work/shared")

#: ``docs/method.md`` (or a markdown link to it, as docs/*.md write it) followed by one or more
#: quoted titles.
CITATION = re.compile(r'(?:docs/method\.md|\]\((?:docs/)?method\.md\)),?\s+((?:"[^"]+"(?:\s*,\s*|\s+and\s+)?)+)')

#: Section titles the package cites today, and the sections issue 10 asks for.
REQUIRED = (
    "Setting",
    "What to compute at q_d",
    "When Theorem 1 does not hold",
    "Feasibility before choosing gains",
    "Exact bound for one gain, any n",
    "Formula (15) and the cases, exactly",
    "Decisions on numbers",
    "The LMI",
    "Linearized closed loop",
    "Verdict",
    "Model checks",
    "Sweeps",
    "The paper's examples as printed",
    "The exactness correction",
    "Invariants of (6)",
)


def _headings() -> set[str]:
    out: set[str] = set()
    fenced = False
    for line in METHOD.read_text(encoding="utf-8").splitlines():
        if line.startswith("```"):
            fenced = not fenced
            continue
        m = re.match(r"#{1,6}\s+(.+?)\s*#*\s*$", line)
        if m and not fenced:
            out.add(m.group(1))
    return out


def _citations(text: str) -> list[str]:
    titles = []
    for m in CITATION.finditer(text):
        titles += [" ".join(t.split()) for t in re.findall(r'"([^"]+)"', m.group(1))]
    return titles


def _text(path: Path) -> str:
    return path.read_text(encoding="utf-8", errors="replace")


@pytest.mark.parametrize("path", CHECKED, ids=lambda p: str(p.relative_to(ROOT)))
def test_no_reference_outside_the_repository(path: Path) -> None:
    text = _text(path)
    found = [f for f in FORBIDDEN if f in text]
    assert not found, f"{path.relative_to(ROOT)} mentions {', '.join(found)}: cite docs/method.md instead"


def test_method_has_the_required_sections() -> None:
    missing = [t for t in REQUIRED if t not in _headings()]
    assert not missing, f"docs/method.md has no heading {missing}"


def test_every_cited_section_exists() -> None:
    headings = _headings()
    cited: dict[str, list[str]] = {}
    for path in CHECKED:
        for title in _citations(_text(path)):
            cited.setdefault(title, []).append(str(path.relative_to(ROOT)))
    # The package cites several sections today; an empty result means the pattern broke.
    assert "Linearized closed loop" in cited and "Exact bound for one gain, any n" in cited
    missing = {t: where for t, where in cited.items() if t not in headings}
    assert not missing, f"cited but not a heading of docs/method.md: {missing}"


def test_citation_pattern() -> None:
    text = 'see docs/method.md, "A" and "B\n  c", docs/method.md "D", "E" and docs/method.md (no title)'
    assert _citations(text) == ["A", "B c", "D", "E"]
    linked = '([method.md](method.md), "F"), [docs/method.md](docs/method.md) "G" and [method.md](method.md)'
    assert _citations(linked) == ["F", "G"]


def _readme_commands() -> set[str]:
    """The subcommands README.md and docs/*.md show: their command tables and code blocks."""
    text = "\n".join(p.read_text(encoding="utf-8") for p in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))])
    names = set(re.findall(r"^\| `idapbc ([a-z]+)", text, re.M))
    for block in re.findall(r"^```[a-z]*\n(.*?)^```", text, re.M | re.S):
        code = "\n".join(line.split("#")[0] for line in block.splitlines())  # not the comments
        names |= set(re.findall(r"(?:^|[\s$;(])idapbc ([a-z]+)\b", code, re.M))
    return names


def test_every_command_the_readme_shows_is_registered() -> None:
    # The merge of issue 13 once dropped `@app.command()` from `invariants`, and the
    # README's `idapbc invariants ...` then said "No such command".
    from typer.testing import CliRunner

    from idapbc_cli.cli import app

    names = _readme_commands()
    assert {"check", "controller", "invariants", "schema", "sweep", "merge", "report"} <= names
    for name in sorted(names):
        res = CliRunner().invoke(app, [name, "--help"])
        assert res.exit_code == 0, f"the docs show `idapbc {name}`, but: {res.output}"
        assert f"Usage: idapbc {name}" in " ".join(res.output.split())
