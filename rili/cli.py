"""The ``rili`` command line: train, evaluate, experiment, render, demo, adapt, app, check.

Each subcommand is a module of :mod:`rili.commands` (``HELP``, ``add_arguments``, ``run``).
Every command reports bad input as one line ``rili: error: ...`` and exit status 2.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from typing import Sequence

from rili.commands import COMMANDS, CLIError


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="rili", description="Robots that learn to influence changing partners.")
    sub = parser.add_subparsers(dest="command", required=True)
    for name in COMMANDS:
        module = importlib.import_module(f"rili.commands.{name}")
        p = sub.add_parser(name, help=module.HELP)
        module.add_arguments(p)
        p.set_defaults(func=module.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    # An environment of your own is named by its entry point (mytask:MyEnv): its module imports from the current
    # directory, as with `python -m`, whatever directory the `rili` script lives in.
    if "" not in sys.path and os.getcwd() not in sys.path:
        sys.path.append(os.getcwd())
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except (CLIError, ValueError, FileNotFoundError) as exc:
        print(f"rili: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("rili: interrupted; the last checkpoint is kept (continue with --resume)", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
