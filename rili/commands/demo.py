"""``rili demo``: the README's first command (see :mod:`rili.demo`)."""

from __future__ import annotations

import argparse

HELP = "a short RILI training on Circle, ending in a plot and a GIF"


def add_arguments(p: argparse.ArgumentParser) -> None:
    from rili.demo import DEFAULT_INTERACTIONS

    p.add_argument("--out", default="demo", help="where to write (default ./demo)")
    p.add_argument("--interactions", type=int, default=DEFAULT_INTERACTIONS,
                   help=f"training interactions (default {DEFAULT_INTERACTIONS})")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--set", nargs="+", metavar="KEY=VALUE",
                   help="precision=float32, bfloat16 or auto: the training's updates (default float32)")
    p.add_argument("--no-progress", action="store_true")


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from rili.commands import check_folder
    from rili.commands.train import precision_set
    from rili.demo import run_demo

    check_folder(args.out)
    run_demo(out=Path(args.out), interactions=args.interactions, seed=args.seed, progress=not args.no_progress,
             precision=precision_set(args.set, "demo"))
    return 0
