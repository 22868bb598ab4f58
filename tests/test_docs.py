"""The docs stay true to the code: every ``rili ...`` command they show parses, and every relative link and image
points at a file of the repository.

Commands in shell code blocks are parsed whole by the CLI's own parser (placeholders such as ENV or DIR substituted);
commands in inline code are checked for their subcommand and their flags. A region between
``<!-- docs-test: pending -->`` and ``<!-- docs-test: end -->`` names what another change is adding: a command there
whose subcommand or flag does not exist yet, or a link to a file not there yet, is skipped, not failed.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import re
import shlex
from pathlib import Path

import pytest

from rili.cli import build_parser

ROOT = Path(__file__).resolve().parents[1]
DOCS = sorted([ROOT / "README.md", *(ROOT / "docs").glob("*.md")])
LINKED = DOCS + [ROOT / "CHANGELOG.md", ROOT / "rili" / "models" / "README.md", ROOT / "rili" / "models" / "tower" / "README.md",
                 ROOT / "benchmarks" / "README.md"]

# What a placeholder in a shown command stands for when it is parsed.
PLACEHOLDERS = {
    "ENV": "circle", "ALGO": "rili", "DIR": "runs/x", "RUN": "runs/x", "RUNS": "runs", "OUT": "out",
    "NAME": "circle", "KEY=VALUE": "threads=1", "M": "100", "P": "0.01", "S": "1", "J": "2", "N": "10",
    "K": "0", "PARTNER": "new", "METHOD": "transfer", "CHECKPOINT": "runs/x/checkpoint.pt",
}
SHELL = ("bash", "sh", "shell", "console")  # code blocks whose lines are commands
PENDING_START = "<!-- docs-test: pending -->"
PENDING_END = "<!-- docs-test: end -->"


def _lines_with_pending(text: str):
    """(line number, line, inside a pending region, the language of the code block it is in or None) for each line
    of a markdown file."""
    pending, fenced = False, None
    for number, line in enumerate(text.splitlines(), 1):
        stripped = line.strip()
        if stripped == PENDING_START:
            pending = True
            continue
        if stripped == PENDING_END:
            pending = False
            continue
        if stripped.startswith("```"):
            fenced = None if fenced is not None else stripped[3:].strip()
            continue
        yield number, line, pending, fenced


def _commands():
    """Every rili command shown in the docs: (file, line, command, whole (a code block's) or inline, pending)."""
    found = []
    for path in DOCS:
        for number, line, pending, fenced in _lines_with_pending(path.read_text()):
            if fenced in SHELL:
                text = line.split(" # ")[0].strip().removeprefix("$ ")
                if text.startswith("rili ") or text == "rili":
                    found.append((path, number, text, True, pending))
            elif fenced is None:
                for inline in re.findall(r"`(rili(?: [^`]*)?)`", line):
                    found.append((path, number, inline, False, pending))
    return found


def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(action.choices)


def _tokens(command: str) -> list[str]:
    tokens = shlex.split(command)[1:]
    return [PLACEHOLDERS.get(t, t) for t in tokens]


def _missing(parser: argparse.ArgumentParser, tokens: list[str]) -> str | None:
    """What the parser lacks for these tokens: an unknown subcommand or flag, or None."""
    subparsers = _subparsers(parser)
    if not tokens or tokens[0].startswith("-"):
        return None
    if tokens[0] not in subparsers:
        return f"no subcommand {tokens[0]!r} (accepted: {', '.join(subparsers)})"
    options = subparsers[tokens[0]]._option_string_actions
    for token in tokens[1:]:
        flag = token.split("=")[0]
        if flag.startswith("-") and not re.fullmatch(r"-\d.*", flag) and flag not in options:
            return f"`rili {tokens[0]}` has no option {flag}"
    return None


COMMANDS = _commands()


def test_the_docs_show_commands():
    assert len([c for c in COMMANDS if c[3]]) >= 20


@pytest.mark.parametrize("path, line, command, whole, pending", COMMANDS,
                         ids=[f"{c[0].relative_to(ROOT)}:{c[1]}" for c in COMMANDS])
def test_a_shown_command_parses(path, line, command, whole, pending):
    parser = build_parser()
    tokens = _tokens(command)
    missing = _missing(parser, tokens)
    if missing and pending:
        pytest.skip(f"pending: {missing}")
    assert missing is None, f"{path.relative_to(ROOT)}:{line}: `{command}`: {missing}"
    if not whole:
        return
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        try:
            parser.parse_args(tokens)
        except SystemExit as exc:
            pytest.fail(f"{path.relative_to(ROOT)}:{line}: `{command}` does not parse "
                        f"(exit {exc.code}): {err.getvalue().strip()}")


def _links():
    found = []
    for path in LINKED:
        if not path.exists():
            continue
        for number, line, pending, fenced in _lines_with_pending(path.read_text()):
            if fenced is not None:
                continue
            for target in re.findall(r"!?\[[^\]]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)", line):
                if re.match(r"[a-z][a-z0-9+.-]*:", target) or target.startswith("#"):
                    continue  # a web address, or an anchor on the same page
                found.append((path, number, target, pending))
    return found


LINKS = _links()


def test_the_docs_have_links():
    assert len(LINKS) >= 20


@pytest.mark.parametrize("path, line, target, pending", LINKS,
                         ids=[f"{link[0].relative_to(ROOT)}:{link[1]}:{link[2]}" for link in LINKS])
def test_a_relative_link_points_at_a_file_of_the_repository(path, line, target, pending):
    resolved = (path.parent / target.split("#")[0]).resolve()
    where = f"{path.relative_to(ROOT)}:{line}: ({target})"
    assert resolved.is_relative_to(ROOT), f"{where} points outside the repository"
    if not resolved.exists() and pending:
        pytest.skip(f"pending: {where}")
    assert resolved.exists(), f"{where}: no such file"


def test_the_docs_name_no_work_period():
    """Figures carry the commit and date they were measured at, never the name of a work period."""
    pattern = re.compile(r"\bsessions? ?\d", re.IGNORECASE)
    for path in LINKED:
        if path.exists():
            hits = [n for n, line in enumerate(path.read_text().splitlines(), 1) if pattern.search(line)]
            assert not hits, f"{path.relative_to(ROOT)}: lines {hits}"
