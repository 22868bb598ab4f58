"""The subcommands of ``rili``, one module each, all written the same way.

A command module has ``HELP`` (its line in ``rili --help``), ``add_arguments(parser)`` and
``run(args) -> int``, and imports what it needs inside ``run`` (so that ``rili --help`` stays
fast). :data:`COMMANDS` lists them in the order ``rili --help`` shows; :mod:`rili.cli` builds the
parser from it.
"""

from __future__ import annotations

COMMANDS = ("train", "evaluate", "experiment", "render", "demo", "adapt", "app", "check")


class CLIError(Exception):
    """A problem with the user's input, reported without a stack trace."""
