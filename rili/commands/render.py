"""``rili render``: a GIF of a few interactions, with random actions or a trained agent's."""

from __future__ import annotations

import argparse
from typing import Any

from rili.commands import CLIError

HELP = "save a GIF of a few interactions"


def add_arguments(p: argparse.ArgumentParser) -> None:
    from rili.envs import ENVIRONMENTS

    p.add_argument("env", nargs="?", help=f"the environment ({', '.join(ENVIRONMENTS)}, a registered Gymnasium id or "
                                          "an entry point package.module:Class); with --model, the model's")
    p.add_argument("--env-arg", nargs="+", metavar="KEY=VALUE",
                   help="keyword arguments of the environment (JSON values; with --model, on top of the model's)")
    p.add_argument("--partner", help="the partner (default: drawn from the env's pool)")
    p.add_argument("--model", metavar="DIR",
                   help="act with a trained agent (a run directory, or pretrained:NAME) instead of random actions")
    p.add_argument("--interactions", type=int, default=3)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True, help="the GIF to write")


def run(args: argparse.Namespace) -> int:
    import rili.envs
    from rili.commands.train import env_arguments
    from rili.envs.rendering import record_frames, save_gif

    if args.interactions < 1:
        raise CLIError(f"--interactions must be at least 1, got {args.interactions}")
    extra = env_arguments(args.env_arg)
    kwargs: dict[str, Any] = {**extra, "render_mode": "rgb_array", "switch_prob": 0.0}
    if args.partner:
        kwargs["partners"] = [args.partner]
    if args.model:
        from rili.agents import Agent

        agent = Agent.load(args.model)
        if args.env is not None and rili.envs.env_id(args.env) != agent.env_name:
            raise CLIError(f"--model {args.model} is a model for {agent.env_name}, not for {args.env}: "
                           "drop ENV (the model's is used) or give a model of it")
        env = agent.make_env(partner=args.partner, **{**extra, "render_mode": "rgb_array", "switch_prob": 0.0})
        frames = agent.rollout(env, args.interactions, seed=args.seed, render=True)["frames"]
    else:
        if args.env is None:
            raise CLIError("render needs ENV (or --model DIR)")
        env = rili.envs.make(args.env, **kwargs)
        frames = record_frames(env, args.interactions, seed=args.seed)
    path = save_gif(frames, args.out)
    print(f"wrote {path} ({len(frames)} frames)")
    return 0
