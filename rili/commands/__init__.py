"""The subcommands of ``rili``, one module each, all written the same way.

A command module has ``HELP`` (its line in ``rili --help``), ``add_arguments(parser)`` and
``run(args) -> int``, and imports what it needs inside ``run`` (so that ``rili --help`` stays
fast). :data:`COMMANDS` lists them in the order ``rili --help`` shows; :mod:`rili.cli` builds the
parser from it.
"""

from __future__ import annotations

from pathlib import Path

COMMANDS = ("train", "evaluate", "experiment", "render", "demo", "adapt", "app", "check")


class CLIError(Exception):
    """A problem with the user's input, reported without a stack trace."""


def check_folder(path: str | Path | None, option: str = "--out") -> None:
    """Refuse ``path`` for ``option`` if it names an existing file (a folder is to be written there)."""
    if path is not None and Path(path).exists() and not Path(path).is_dir():
        raise CLIError(f"{option} {path} is an existing file; accepted: a folder (new, or one this command wrote)")
