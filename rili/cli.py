"""The ``rili`` command line: train, evaluate, render, demo (and more as they land).

Every command reports bad input as one line ``rili: error: ...`` and exit status 2.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any, Sequence

RUN_FILE = "run.json"


class CLIError(Exception):
    """A problem with the user's input, reported without a stack trace."""


def _parse_value(text: str) -> Any:
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def _overrides(pairs: Sequence[str]) -> dict[str, Any]:
    out = {}
    for pair in pairs or []:
        if "=" not in pair:
            raise CLIError(f"--set takes KEY=VALUE, got {pair!r}")
        key, value = pair.split("=", 1)
        out[key.strip()] = _parse_value(value)
    return out


def _env_kwargs(args) -> dict[str, Any]:
    kwargs: dict[str, Any] = {}
    if args.partners:
        kwargs["partners"] = list(args.partners)
    if args.switch_prob is not None:
        kwargs["switch_prob"] = args.switch_prob
    return kwargs


# ------------------------------------------------------------------ commands
def cmd_train(args) -> int:
    from rili.agents import Agent
    from rili.io import atomic_write_json

    if args.resume:
        out = Path(args.resume)
        run_file = out / RUN_FILE
        if not run_file.exists():
            raise CLIError(f"{out} holds no {RUN_FILE}: not a run directory made by `rili train --out`")
        run = json.loads(run_file.read_text())
        agent = Agent.load(out / "checkpoint.pt") if (out / "checkpoint.pt").exists() else _new_agent(run)
        total = args.interactions if args.interactions is not None else run["interactions"]
        run["interactions"] = total
    else:
        if args.env is None or args.algorithm is None:
            raise CLIError("train needs ENV and ALGO (or --resume DIR)")
        total = args.interactions if args.interactions is not None else 1000
        config = {**_overrides(args.set), "device": args.device}
        if args.recipe is not None:
            config["recipe"] = args.recipe
        run = {"env": args.env, "algorithm": args.algorithm, "seed": args.seed, "interactions": total,
               "env_kwargs": _env_kwargs(args), "config": config}
        agent = _new_agent(run)  # validates everything before anything is written
        out = Path(args.out) if args.out else Path("runs") / f"{args.env}-{args.algorithm}-s{args.seed}"
        if (out / "checkpoint.pt").exists():
            raise CLIError(f"{out} already holds a run: continue it with --resume {out}, or choose another --out")
        run["config"] = agent.config.to_dict()
    atomic_write_json(out / RUN_FILE, run)
    remaining = max(0, total - agent.interactions_done)
    print(f"training {agent.algorithm} on {agent.env_name}: interactions {agent.interactions_done} -> {total}, into {out}")
    agent.learn(remaining, progress=not args.no_progress, log_dir=out, checkpoint_every=args.checkpoint_every)
    print(f"done: {agent.interactions_done} interactions; checkpoint {out / 'checkpoint.pt'}; log {out / 'progress.csv'}")
    return 0


def _new_agent(run: dict):
    from rili.agents import Agent

    return Agent(run["env"], run["algorithm"], seed=run["seed"], env_kwargs=run["env_kwargs"], **run["config"])


def cmd_evaluate(args) -> int:
    from rili.agents import Agent

    agent = Agent.load(args.run)
    results = agent.evaluate(partners=args.partner or None, interactions=args.interactions, seed=args.seed)
    summary = {name: {k: r[k] for k in ("mean_cost", "sem", "n")} for name, r in results.items()}
    average = sum(r["mean_cost"] for r in summary.values()) / len(summary)
    if args.json:
        print(json.dumps({"env": agent.env_name, "algorithm": agent.algorithm,
                          "interactions_trained": agent.interactions_done, "partners": summary,
                          "average_cost": average}, indent=2))
    else:
        print(f"{agent.algorithm} on {agent.env_name} after {agent.interactions_done} interactions "
              f"(mean action, no switching, {args.interactions} interactions per partner)")
        print(f"{'partner':<16}{'cost':>10}{'sem':>9}")
        for name, r in summary.items():
            print(f"{name:<16}{r['mean_cost']:>10.1f}{r['sem']:>9.1f}")
        print(f"{'average':<16}{average:>10.1f}")
    return 0


def cmd_render(args) -> int:
    import rili
    from rili.envs.rendering import record_frames, save_gif

    kwargs: dict[str, Any] = {"render_mode": "rgb_array", "switch_prob": 0.0}
    if args.partner:
        kwargs["partners"] = [args.partner]
    if args.model:
        from rili.agents import Agent

        agent = Agent.load(args.model)
        env = agent.make_env(partner=args.partner, render_mode="rgb_array", switch_prob=0.0)
        frames = agent.rollout(env, args.interactions, seed=args.seed, render=True)["frames"]
    else:
        env = rili.make(args.env, **kwargs)
        frames = record_frames(env, args.interactions, seed=args.seed)
    path = save_gif(frames, args.out)
    print(f"wrote {path} ({len(frames)} frames)")
    return 0


def cmd_demo(args) -> int:
    from rili.demo import run_demo

    run_demo(out=Path(args.out), interactions=args.interactions, seed=args.seed, progress=not args.no_progress)
    return 0


# -------------------------------------------------------------------- parser
def build_parser() -> argparse.ArgumentParser:
    from rili.agents.config import ALGORITHMS
    from rili.envs import ENVIRONMENTS

    parser = argparse.ArgumentParser(prog="rili", description="Robots that learn to influence changing partners.")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("train", help="train an agent (or --resume a killed run)")
    p.add_argument("env", nargs="?", help=f"one of {', '.join(ENVIRONMENTS)}")
    p.add_argument("algorithm", nargs="?", help=f"one of {', '.join(ALGORITHMS)}")
    p.add_argument("--interactions", type=int, help="total interactions to train for (default 1000)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--partners", nargs="+", metavar="NAME", help="the partner pool (default: the env's training partners)")
    p.add_argument("--switch-prob", type=float, help="probability of a partner switch after each interaction (0.01)")
    p.add_argument("--device", default="cpu", help="cpu or cuda")
    p.add_argument("--recipe", help="training recipe: default (faster learning) or paper (the paper's exactly)")
    p.add_argument("--out", help="run directory (default runs/ENV-ALGO-sSEED)")
    p.add_argument("--resume", metavar="DIR", help="continue the run in DIR from its last checkpoint")
    p.add_argument("--checkpoint-every", type=int, default=100, metavar="M", help="interactions between checkpoints")
    p.add_argument("--set", nargs="+", metavar="KEY=VALUE", help="agent parameters, e.g. --set batch_size=64 lr=1e-3")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_train)

    p = sub.add_parser("evaluate", help="mean cost per partner of a trained agent")
    p.add_argument("run", help="run directory (or checkpoint file)")
    p.add_argument("--partner", nargs="+", metavar="NAME", help="partners to evaluate against (default: the training pool)")
    p.add_argument("--interactions", type=int, default=100, help="evaluation interactions per partner")
    p.add_argument("--seed", type=int, default=12345)
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.set_defaults(func=cmd_evaluate)

    from rili import experiments
    p = sub.add_parser("experiment", help="reproduce one of the paper's experiments (figure, CSV, stats.md)")
    experiments.add_arguments(p)
    p.set_defaults(func=experiments.cmd_experiment)

    p = sub.add_parser("render", help="save a GIF of a few interactions")
    p.add_argument("env", help=f"one of {', '.join(ENVIRONMENTS)}")
    p.add_argument("--partner", help="the partner (default: drawn from the env's pool)")
    p.add_argument("--model", metavar="DIR", help="act with a trained agent instead of random actions")
    p.add_argument("--interactions", type=int, default=3)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True, help="the GIF to write")
    p.set_defaults(func=cmd_render)

    p = sub.add_parser("demo", help="a short RILI training on Circle, ending in a plot and a GIF")
    p.add_argument("--out", default="demo", help="where to write (default ./demo)")
    p.add_argument("--interactions", type=int, default=600)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=cmd_demo)

    from rili.agents import transfer
    p = sub.add_parser("adapt", help="adapt a trained run to a new partner (RILI-Transfer, -Scratch, -Resume)")
    transfer.add_arguments(p)
    p.set_defaults(func=transfer.cmd_adapt)

    from rili.app import cli as app_cli
    p = sub.add_parser("app", help="a browser app in which you build the towers and the robot adapts (Tower)")
    app_cli.add_arguments(p)
    p.set_defaults(func=app_cli.cmd_app)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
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
