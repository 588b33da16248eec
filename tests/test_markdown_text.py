"""A file's own text stays text in the markdown outputs (issue 23, "Markdown injection").

A system name, description and source with newlines, code fences, ``</details>``,
``<script>``, ``<!--`` and links go into ``report``, ``report --github`` and ``sweep
--format md``; none of them may start a block, open raw HTML or a link there.  The
escaper (idapbc_cli.base.fmt) is tested on hand-written expectations, and the outputs
are read line by line as a markdown renderer would see them: a heading, a fence and
an HTML tag are recognised by how their line begins (CommonMark), so these checks do
not depend on the escaper's own code.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from typer.testing import CliRunner

from idapbc_cli.base.errors import display_path
from idapbc_cli.base.fmt import md_cell, md_code, md_fence, md_inline, md_link, md_text
from idapbc_cli.cli import app

ROOT = Path(__file__).resolve().parents[1]
TOY = ROOT / "tests" / "data" / "toy.yaml"
runner = CliRunner()

NAME = "toy\\n# Injected heading\\n```\\n</details><script>alert(1)</script><!-- open"
DESCRIPTION = "line one\\n\\n## Second heading\\n- item\\n1. one\\n> quote\\n[click](http://example.com)\\n|a|b|\\n```"
SOURCE = "src\\n```python\\n<img src=x onerror=alert(1)>"


def _hostile(tmp: Path) -> Path:
    text = TOY.read_text()
    text = text.replace("name: toy", f'name: "{NAME}"')
    text = text.replace("description: two unit masses, the first one actuated", f'description: "{DESCRIPTION}"')
    text = text.replace("source: tests/data (hand derivation)", f'source: "{SOURCE}"')
    f = tmp / "hostile.yaml"
    f.write_text(text)
    return f


def _assert_inert(md: str, own_details: bool) -> None:
    """No line the file's text produced starts a block; no raw HTML from it anywhere."""
    lines = md.splitlines()
    assert not any(re.match(r" {0,3}#{1,6} (Injected|Second heading)", ln) for ln in lines), md
    assert not any(re.match(r" {0,3}(```|~~~)", ln) for ln in lines), md  # the report has no fence of its own here
    assert not any(re.match(r" {0,3}(- item|1\. one|> quote|\|a\|b\|)", ln) for ln in lines), md
    assert "<script" not in md and "<!--" not in md and "<img" not in md and "](http://example.com)" not in md
    if own_details:
        # the report's own collapsed blocks, each on a line of its own, and no other
        assert md.count("</details>") == sum(ln == "</details>" for ln in lines) == md.count("<details>")
    else:
        assert "</details>" not in md


def test_report_keeps_the_files_text_inert(tmp_path: Path) -> None:
    f = _hostile(tmp_path)
    r = runner.invoke(app, ["report", str(f), "--no-plots"])
    assert r.exit_code == 1, r.output  # toy with these gains: fail (no admissible k), as test_report
    _assert_inert(r.stdout, own_details=True)
    assert "## 1. toy \\# Injected heading \\`\\`\\` &lt;/details>&lt;script>alert(1)&lt;/script>&lt;!-- open" in r.stdout


def test_github_summary_keeps_the_files_text_inert(tmp_path: Path) -> None:
    f = _hostile(tmp_path)
    summary = tmp_path / "summary.md"
    r = runner.invoke(app, ["report", str(f), "--github", "--no-plots"], env={"GITHUB_STEP_SUMMARY": str(summary)})
    assert r.exit_code == 1, r.output
    _assert_inert(summary.read_text(), own_details=True)


def test_sweep_markdown_keeps_the_files_text_inert(tmp_path: Path) -> None:
    f = _hostile(tmp_path)
    r = runner.invoke(app, ["sweep", str(f), "--grid", "k=1:2:2", "--format", "md", "--spot-checks", "0"])
    assert r.exit_code == 0, r.output
    _assert_inert(r.stdout, own_details=False)
    assert r.stdout.splitlines()[0] == (
        f"# Sweep of toy \\# Injected heading \\`\\`\\` &lt;/details>&lt;script>alert(1)&lt;/script>&lt;!-- open (`{f}`)"
    )


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("pendubot", "pendubot"),
        ("Harandi & Taghirad, k > 0, [1, 0]^T, q_1", "Harandi & Taghirad, k > 0, [1, 0]^T, q_1"),
        ("a\n# b", "a\n\\# b"),
        ("a\r\n```\rc", "a\n\\`\\`\\`\nc"),
        ("toy` and `x", "toy\\` and \\`x"),
        ("  - x\n+ y\n= z\n* w\n_ v\n~~~\n| t\n[r]: http://e\n> q", "\\- x\n\\+ y\n\\= z\n\\* w\n\\_ v\n\\~~~\n\\| t\n\\[r]: http://e\n\\> q"),
        ("12. twelve\n3) three", "12\\. twelve\n3\\) three"),
        ("<!-- c --> </details> &lt; <?x <b", "&lt;!-- c --> &lt;/details> &amp;lt; &lt;?x &lt;b"),
        ("on |q2| < pi/2, k > 0, a<1", "on |q2| < pi/2, k > 0, a<1"),
        ("[x](javascript:alert(1))", "\\[x]\\(javascript:alert(1))"),
    ],
)
def test_md_text(text: str, expected: str) -> None:
    assert md_text(text) == expected


def test_md_inline_cell_code_and_fence() -> None:
    assert md_inline("a\n\n# b\n") == "a \\# b"
    assert md_cell("a|b\nc") == "a\\|b c"
    assert md_code("p.yaml") == "`p.yaml`"
    assert md_code("a`b\nc|d") == "``a`b c\\|d``"
    assert md_code("`x`") == "`` `x` ``"
    assert md_fence("e ``` f") == ["````", "e ``` f", "````"]
    assert md_fence("plain") == ["```", "plain", "```"]


def test_md_link_and_display_path() -> None:
    import os

    # the link reaches the file whose name is not UTF-8 and holds a space and parentheses
    assert md_link(os.fsdecode(b"r\xff (x)-1-min-eig.png")) == "r%FF%20%28x%29-1-min-eig.png"
    assert md_link("report-1-pendubot-min-eig.png") == "report-1-pendubot-min-eig.png"
    # a file name in a message stays on one line and holds only characters UTF-8 can encode
    assert display_path("a\nb.yaml") == "a\\x0ab.yaml"
    assert display_path(os.fsdecode(b"p\xff.yaml")) == "p\\xff.yaml"
    assert display_path("\u202egnp.yaml") == "\\u202egnp.yaml"
    assert display_path("systems/pendubot.yaml") == "systems/pendubot.yaml"
