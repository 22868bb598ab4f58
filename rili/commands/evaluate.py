"""``rili evaluate``: the mean cost per partner of a trained agent."""

from __future__ import annotations

import argparse
import json

HELP = "mean cost per partner of a trained agent"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("run",
                   help="run directory (or checkpoint file), or pretrained:NAME (a model shipped in the package)")
    p.add_argument("--partner", nargs="+", metavar="NAME",
                   help="partners to evaluate against (default: the training pool)")
    p.add_argument("--interactions", type=int, default=100, help="evaluation interactions per partner")
    p.add_argument("--seed", type=int, default=12345)
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")


def run(args: argparse.Namespace) -> int:
    from rili.agents import Agent
    from rili.agents.diagnostics import evaluation_r2

    agent = Agent.load(args.run)
    results = agent.evaluate(partners=args.partner or None, interactions=args.interactions, seed=args.seed)
    summary = {name: {k: r[k] for k in ("mean_cost", "sem", "n")} for name, r in results.items()}
    average = sum(r["mean_cost"] for r in summary.values()) / len(summary)
    r2 = evaluation_r2(results)
    if args.json:
        print(json.dumps({"env": agent.env_name, "algorithm": agent.algorithm,
                          "recipe": agent.config.recipe, "interactions_trained": agent.interactions_done,
                          "partners": summary, "average_cost": average, "latent_r2": r2}, indent=2))
    else:
        print(f"{agent.algorithm} on {agent.env_name} after {agent.interactions_done} interactions "
              f"(mean action, no switching, {args.interactions} interactions per partner)")
        print(f"{'partner':<16}{'cost':>10}{'sem':>9}")
        for name, r in summary.items():
            print(f"{name:<16}{r['mean_cost']:>10.1f}{r['sem']:>9.1f}")
        print(f"{'average':<16}{average:>10.1f}")
        if r2 is not None:
            print(f"latent probe: R^2 {r2:.3f} (held-out linear map from z to the partner's true strategy)")
    return 0
