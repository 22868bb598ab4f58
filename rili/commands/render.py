"""``rili render``: a GIF of a few interactions, with random actions or a trained agent's."""

from __future__ import annotations

import argparse
from typing import Any

from rili.commands import CLIError

HELP = "save a GIF of a few interactions"


def add_arguments(p: argparse.ArgumentParser) -> None:
    from rili.envs import ENVIRONMENTS

    p.add_argument("env", help=f"one of {', '.join(ENVIRONMENTS)}")
    p.add_argument("--partner", help="the partner (default: drawn from the env's pool)")
    p.add_argument("--model", metavar="DIR",
                   help="act with a trained agent (a run directory, or pretrained:NAME) instead of random actions")
    p.add_argument("--interactions", type=int, default=3)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True, help="the GIF to write")


def run(args: argparse.Namespace) -> int:
    import rili
    from rili.envs.rendering import record_frames, save_gif

    if args.interactions < 1:
        raise CLIError(f"--interactions must be at least 1, got {args.interactions}")
    kwargs: dict[str, Any] = {"render_mode": "rgb_array", "switch_prob": 0.0}
    if args.partner:
        kwargs["partners"] = [args.partner]
    if args.model:
        from rili.agents import Agent
        from rili.envs import env_id

        wanted = env_id(args.env)
        agent = Agent.load(args.model)
        if env_id(agent.env_name) != wanted:  # rendering the model's own env instead would be a silent surprise
            raise CLIError(f"--model {args.model} was trained on {agent.env_name}, not {wanted}; accepted: a model "
                           f"of {args.env}, or `rili render {agent.env_name} --model {args.model}`")
        env = agent.make_env(partner=args.partner, render_mode="rgb_array", switch_prob=0.0)
        frames = agent.rollout(env, args.interactions, seed=args.seed, render=True)["frames"]
    else:
        env = rili.make(args.env, **kwargs)
        frames = record_frames(env, args.interactions, seed=args.seed)
    path = save_gif(frames, args.out)
    print(f"wrote {path} ({len(frames)} frames)")
    return 0
