"""The docs cannot drift from the command line: docs/cli.md names every option of every command.

The commands and their options are read from the typer app itself (the click objects
``typer.main.get_command(app)`` builds, the same ones that print ``--help``), never from a
list kept here: a command or option added to ``idapbc_cli/cli.py`` without a line in its
``## idapbc COMMAND`` section of docs/cli.md fails this test.  README.md stays a front door
of at most 250 lines, and every relative link of README.md and docs/*.md points to a file
(and, for a ``#anchor`` into a markdown file, to one of its headings).
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import pytest
import typer

from idapbc_cli.cli import app

ROOT = Path(__file__).resolve().parents[1]
CLI_MD = ROOT / "docs" / "cli.md"
README = ROOT / "README.md"
README_MAX_LINES = 250

#: Files whose relative links must resolve.
LINKED = [README, *sorted((ROOT / "docs").glob("*.md"))]


# ----------------------------------------------------------------------------- the app


def _group() -> Any:
    return typer.main.get_command(app)


def _option_strings(command: Any, ctx: Any) -> list[str]:
    """Every option string ``--help`` lists for ``command``: ``-o``, ``--output``, ``--no-plots``, ``-h``."""
    out: list[str] = []
    for param in command.get_params(ctx):  # includes the help option, with its -h
        if param.param_type_name != "option" or getattr(param, "hidden", False):
            continue
        out += [*param.opts, *param.secondary_opts]
    return out


def _commands() -> dict[str, list[str]]:
    """Command name -> its option strings, from the app object."""
    group = _group()
    root = group.make_context("idapbc", [], resilient_parsing=True)
    out: dict[str, list[str]] = {}
    for name in group.list_commands(root):
        command = group.get_command(root, name)
        if command is None or command.hidden:
            continue
        ctx = command.make_context(name, [], parent=root, resilient_parsing=True)
        out[name] = _option_strings(command, ctx)
    return out


def _group_options() -> list[str]:
    group = _group()
    return _option_strings(group, group.make_context("idapbc", [], resilient_parsing=True))


# ----------------------------------------------------------------------------- the markdown


def _without_code_blocks(text: str) -> list[str]:
    """The lines of ``text`` with fenced code blocks blanked (their ``#`` lines are no headings)."""
    lines, fenced = [], False
    for line in text.splitlines():
        if line.lstrip().startswith("```"):
            fenced = not fenced
            lines.append("")
            continue
        lines.append("" if fenced else line)
    return lines


def sections(text: str) -> tuple[str, dict[str, str]]:
    """docs/cli.md cut at its ``## `` headings: (the text before the first one, title -> body).

    A section runs from its ``## `` heading to the next one, its ``###`` subsections included.
    """
    raw = text.splitlines()
    heads = [i for i, line in enumerate(_without_code_blocks(text)) if line.startswith("## ")]
    preamble = "\n".join(raw[: heads[0]] if heads else raw)
    out: dict[str, str] = {}
    for k, i in enumerate(heads):
        end = heads[k + 1] if k + 1 < len(heads) else len(raw)
        out[raw[i][3:].strip()] = "\n".join(raw[i + 1 : end])
    return preamble, out


def mentions(text: str, option: str) -> bool:
    """Whether ``option`` occurs as a whole option string (``--t`` is not in ``--theorem-only``)."""
    return re.search(rf"(?<![\w-]){re.escape(option)}(?![\w-])", text) is not None


def missing_options(text: str, commands: dict[str, list[str]], group_options: list[str]) -> list[str]:
    """What docs/cli.md (``text``) lacks: a section per command, each option in its own section."""
    _, body = sections(text)
    problems: list[str] = []
    for name, options in commands.items():
        section = body.get(f"idapbc {name}")
        if section is None:
            problems.append(f"no section '## idapbc {name}'")
            continue
        problems += [f"'## idapbc {name}' does not mention {opt}" for opt in options if not mentions(section, opt)]
    # the program's own options (--version, -h/--help) belong before the first command's section
    first = min((text.find(f"\n## idapbc {name}\n") for name in commands), default=-1)
    head = text[: first if first >= 0 else len(text)]
    problems += [f"docs/cli.md does not mention idapbc {opt} before the commands" for opt in group_options if not mentions(head, opt)]
    return problems


def test_the_app_has_commands_and_options_to_check() -> None:
    # Read from the app object; these few are what makes the walk above meaningful.
    commands = _commands()
    assert {"check", "sweep", "controller", "schema"} <= set(commands)
    assert "--correct" in commands["check"] and "-o" in commands["sweep"] and "--no-plots" in commands["report"]
    assert all("--help" in opts and "-h" in opts for opts in commands.values())
    assert "--version" in _group_options()


def test_every_option_of_every_command_is_in_its_section_of_cli_md() -> None:
    problems = missing_options(CLI_MD.read_text(encoding="utf-8"), _commands(), _group_options())
    assert not problems, "docs/cli.md is behind `idapbc --help`:\n" + "\n".join(problems)


def test_a_missing_option_or_section_is_caught() -> None:
    # The check itself, on the real docs/cli.md with one option taken out of one section.
    text = CLI_MD.read_text(encoding="utf-8")
    commands, group_options = _commands(), _group_options()
    _, body = sections(text)
    section = body["idapbc check"]
    cut = re.sub(r"(?<![\w-])--scan-range(?![\w-])", "--scan", section)
    assert cut != section
    damaged = text.replace(section, cut)
    assert missing_options(damaged, commands, group_options) == ["'## idapbc check' does not mention --scan-range"]
    # the option documented under another command does not count for this one
    assert mentions(body["idapbc sweep"], "--grid") and not mentions(body["idapbc check"], "--grid")
    renamed = text.replace("\n## idapbc merge\n", "\n## idapbc join\n")
    assert "no section '## idapbc merge'" in missing_options(renamed, commands, group_options)


def test_option_matching_is_whole_words() -> None:
    assert mentions("| `--t SECONDS` | time |", "--t")
    assert not mentions("--theorem-only and --t-max", "--t")
    assert mentions("`-o`, `--output FILE`", "-o") and not mentions("--output", "-o")
    assert not mentions("--no-plots", "--plots") and mentions("`--plots` / `--no-plots`", "--plots")


def test_sections_skip_headings_in_code_blocks() -> None:
    text = "intro\n## idapbc a\nx --y\n```sh\n## idapbc b\n```\n## idapbc c\nz\n"
    preamble, body = sections(text)
    assert preamble == "intro" and list(body) == ["idapbc a", "idapbc c"]
    assert "## idapbc b" in body["idapbc a"]


# ----------------------------------------------------------------------------- README


def test_readme_is_a_front_door() -> None:
    n = len(README.read_text(encoding="utf-8").splitlines())
    assert n <= README_MAX_LINES, f"README.md has {n} lines (at most {README_MAX_LINES}): move detail to docs/"


def test_readme_command_table_has_every_command_once() -> None:
    text = README.read_text(encoding="utf-8")
    rows = re.findall(r"^\| `idapbc ([a-z][a-z-]*)", text, re.M)
    assert sorted(rows) == sorted(_commands()), "README's command table: one row per command of the app"


def test_readme_quickstart_has_the_two_commands_and_make_has_them() -> None:
    text = README.read_text(encoding="utf-8")
    quick = text.split("## Quickstart", 1)[1].split("\n## ", 1)[0]
    block = re.search(r"```sh\n(.*?)```", quick, re.S)
    assert block is not None
    commands = [line.split("#")[0].strip() for line in block.group(1).splitlines() if line.strip()]
    assert commands == ["make demo", "make test"]
    targets = re.findall(r"^([a-z]+):", (ROOT / "Makefile").read_text(encoding="utf-8"), re.M)
    assert {"demo", "test"} <= set(targets)


def test_readme_picture_is_committed_and_its_command_named() -> None:
    text = README.read_text(encoding="utf-8")
    images = re.findall(r"!\[[^\]]*\]\(([^)\s]+)\)", text)
    assert len(images) == 1, "the tour has one picture"
    assert (ROOT / images[0]).is_file()
    # the README says which idapbc command wrote it
    assert re.search(rf"`idapbc [^`]*{re.escape(images[0])}`", text), "name the command that made the picture"


# ----------------------------------------------------------------------------- links

LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")


def _prose(text: str) -> str:
    """``text`` without fenced code blocks and inline code, where ``[a](b)`` is no link."""
    return re.sub(r"`[^`\n]*`", "", "\n".join(_without_code_blocks(text)))


def slug(title: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces to hyphens."""
    title = re.sub(r"`", "", title.strip().lower())
    return re.sub(r"[^\w\- ]", "", title).replace(" ", "-")


def anchors(path: Path) -> set[str]:
    out: set[str] = set()
    seen: dict[str, int] = {}
    for line in _without_code_blocks(path.read_text(encoding="utf-8")):
        m = re.match(r"#{1,6}\s+(.+?)\s*#*\s*$", line)
        if m:
            s = slug(m.group(1))
            n = seen.get(s, 0)
            seen[s] = n + 1
            out.add(s if n == 0 else f"{s}-{n}")
    return out


def broken_links(path: Path) -> list[str]:
    problems = []
    for target in LINK.findall(_prose(path.read_text(encoding="utf-8"))):
        if re.match(r"[a-z][a-z0-9+.-]*:", target):  # https:, mailto:
            continue
        file, _, anchor = target.partition("#")
        dest = (path.parent / file).resolve() if file else path
        if not dest.exists():
            problems.append(f"{target}: no such file")
        elif anchor and dest.suffix == ".md" and dest.is_file() and anchor not in anchors(dest):
            problems.append(f"{target}: no heading #{anchor} in {file or path.name}")
    return problems


@pytest.mark.parametrize("path", LINKED, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_relative_link_resolves(path: Path) -> None:
    problems = broken_links(path)
    assert not problems, f"{path.relative_to(ROOT)}: " + "; ".join(problems)


def test_links_are_found_and_a_broken_one_is_caught(tmp_path: Path) -> None:
    (tmp_path / "there.md").write_text("# Title\n## idapbc check\n", encoding="utf-8")
    page = tmp_path / "page.md"
    page.write_text(
        "[ok](there.md) [ok](there.md#idapbc-check) ![img](there.md) [web](https://example.com)\n"
        "[gone](missing.md) [bad anchor](there.md#nope) `[code](missing2.md)`\n"
        "```\n[fenced](missing3.md)\n```\n",
        encoding="utf-8",
    )
    assert broken_links(page) == ["missing.md: no such file", "there.md#nope: no heading #nope in there.md"]
    assert slug("GitHub Actions: a sweep over N jobs") == "github-actions-a-sweep-over-n-jobs"
    assert slug("idapbc check") == "idapbc-check"
