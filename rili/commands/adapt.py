"""``rili adapt``: adapt a trained run to a new partner (see :mod:`rili.agents.adapt`)."""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

from rili.commands import CLIError, check_folder

HELP = "adapt a trained run to a new partner (RILI-Transfer, -Scratch, -Resume)"


def explore_top(value: str) -> int | str:
    """``--explore-top``: a number of rows, or ``all`` (the whole bank)."""
    if value == "all":
        return value
    try:
        return int(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"a number of rows or 'all', got {value!r}") from None


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from rili.agents.adapt import METHODS
    from rili.agents.transfer import TransferConfig

    defaults = TransferConfig()
    parser.add_argument("run", help="run directory (or checkpoint file) of the trained agent, or pretrained:NAME")
    parser.add_argument("--partner", required=True, help="the new partner, e.g. new")
    parser.add_argument("--method", required=True, help=f"one of {', '.join(METHODS)}")
    parser.add_argument("--interactions", type=int, default=500)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", help="where to write (default RUN/adapt-PARTNER-METHOD-sSEED)")
    parser.add_argument("--bank-size", type=int, default=defaults.bank_size,
                        help=f"transfer: trajectories in the bank (d, default {defaults.bank_size})")
    parser.add_argument("--epsilon", type=float, default=defaults.epsilon,
                        help=f"transfer: initial exploration probability (default {defaults.epsilon})")
    parser.add_argument("--explore-interactions", type=int, default=defaults.explore_interactions,
                        help=f"transfer: interactions over which epsilon decays to 0 (default "
                             f"{defaults.explore_interactions})")
    parser.add_argument("--explore-top", type=explore_top, metavar="N|all",
                        help=f"transfer: an exploring interaction draws among the decoder's N best-scored rows; all: "
                             f"the whole bank, the paper's draw (default {defaults.explore_top})")
    parser.add_argument("--latent-updates", type=int, default=defaults.latent_updates,
                        help="transfer: encoder/decoder steps after each interaction (default: the agent's "
                             "updates_per_step x H)")
    parser.add_argument("--anchor", type=float,
                        help=f"transfer: after each encoder/decoder step, the fraction of the way back to the trained "
                             f"weights, fading to 0 with exploration (default {defaults.anchor}; 0: the paper's free "
                             "fine-tuning)")
    parser.add_argument("--set", nargs="+", metavar="KEY=VALUE",
                        help="precision=float32, bfloat16 or auto: the adaptation's updates (default: the run's)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    # The transfer options default to None here, so that one given with another method is seen and refused;
    # Transfer fills in TransferConfig's defaults for those not given.
    parser.set_defaults(**{f.name: None for f in dataclasses.fields(TransferConfig)})


def run(args: argparse.Namespace) -> int:
    from rili.agents import Agent
    from rili.agents.adapt import METHODS, adapt
    from rili.agents.transfer import TransferConfig
    from rili.commands.train import precision_set

    if args.method not in METHODS:
        raise ValueError(f"unknown method {args.method!r}; accepted: {', '.join(METHODS)}")
    if args.interactions < 1:
        raise CLIError(f"--interactions must be at least 1, got {args.interactions}")
    options = {f.name: getattr(args, f.name) for f in dataclasses.fields(TransferConfig)
               if getattr(args, f.name, None) is not None}
    if options.get("explore_top") == "all":
        options["explore_top"] = None  # the whole bank: None in TransferConfig, which here means "not given"
    if options and args.method != "transfer":
        given = ", ".join("--" + name.replace("_", "-") for name in options)
        raise CLIError(f"{given}: for --method transfer only, not {args.method}; drop "
                       f"{'it' if len(options) == 1 else 'them'}")
    TransferConfig.make(**options)  # refused here, before the agent loads, if out of range
    from rili.pretrained import PREFIX

    agent = Agent.load(args.run, precision=precision_set(args.set, "adapt"))
    run_path = Path(args.run)
    run_dir = run_path if run_path.is_dir() else run_path.parent
    if args.run.startswith(PREFIX):  # a shipped model: its adaptations go to ./runs, not into the package
        run_dir = Path("runs") / f"pretrained-{args.run[len(PREFIX):]}"
    out = Path(args.out) if args.out else run_dir / f"adapt-{args.partner}-{args.method}-s{args.seed}"
    check_folder(out)
    print(f"adapting {agent.algorithm} on {agent.env_name} to partner {args.partner} by {args.method}: "
          f"{args.interactions} interactions, into {out}")
    result = adapt(agent, args.partner, args.method, interactions=args.interactions, seed=args.seed, out=out,
                   progress=not args.no_progress, **options)
    r = result.rewards
    print(f"done in {result.seconds:.0f} s: mean reward {r.mean():.1f} (first 50: {r[:50].mean():.1f}, "
          f"last 50: {r[-50:].mean():.1f}); {out / 'rewards.csv'}, {out / 'rewards.png'}, {out / 'checkpoint.pt'}")
    return 0
