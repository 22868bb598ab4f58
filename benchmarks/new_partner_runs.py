"""Experiment 2 on a trained agent of your choice: RILI-Transfer, Scratch and Resume with the new partner.

    python benchmarks/new_partner_runs.py pretrained:circle --methods scratch --runs 5 --interactions 500

adapts the agent (a checkpoint, a run directory or ``pretrained:NAME``) to the ``new`` partner ``--runs`` times per
method (run r seeded with r, as ``rili experiment new-partner`` does; RILI-Transfer with ``--budget``'s options and the
``--set`` ones on top, e.g. ``--set explore_interactions=10``) and prints one JSON line per method: the reward per
interaction over the first 50 interactions, the first and last fifth and the whole run (means over the runs, and the
standard deviation of the runs' means), where the runs' mean curve has covered 90 % of the way from its first 10
interactions' mean to its last 100's (``converged_at``) and where it comes within 10 % of its last fifth
(``within_tolerance``), first and for good, and where each run on its own covers 90 % (median and range,
``each_run_converged``), as the experiment's stats.md gives them. ``--save`` writes the rewards
(runs x interactions) per method as .npy.

``--methods frozen`` adds a reference that is not a method of experiment 2: the trained agent as it is, playing the
new partner with its mean action and learning nothing (its own encoder, policy and, where it has them, reward feedback
and refined latent). What each method scores above it is what its adaptation buys.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from rili.agents import Agent
from rili.agents.adapt import METHODS, adapt, partner_env_kwargs
from rili.agents.transfer import TransferConfig
from rili.commands.train import overrides
from rili.experiments.budgets import get_budget
from rili.experiments.new_partner import EARLY, PARTNER, converged_at, each_run_converged, within_tolerance


REFERENCE = "frozen"  # the trained agent unadapted: not one of experiment 2's methods


def frozen_rewards(agent: Agent, interactions: int, seed: int) -> np.ndarray:
    """The trained agent's rewards with the new partner, unadapted: its mean action from a fresh history, the
    partner's stream seeded with ``seed`` as :func:`~rili.agents.adapt.adapt`'s is."""
    env = agent.make_env(**partner_env_kwargs(agent, PARTNER))
    played = agent.rollout(env, interactions, seed=seed, policy="mean")
    env.close()
    return -np.asarray(played["costs"], dtype=float)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("agent", help="checkpoint, run directory or pretrained:NAME")
    parser.add_argument("--methods", nargs="+", default=list(METHODS), choices=[*METHODS, REFERENCE])
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--first-run", type=int, default=0,
                        help="seed of the first run (runs first-run .. first-run + runs - 1: more runs in pieces)")
    parser.add_argument("--interactions", type=int, default=500)
    parser.add_argument("--budget", default="paper", help="whose RILI-Transfer options (bank size, exploration)")
    parser.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE",
                        help="RILI-Transfer options on top of the budget's (fields of TransferConfig)")
    parser.add_argument("--save", help="write each method's rewards here ({method} in the path)")
    parser.add_argument("--precision", choices=["float32", "bfloat16", "auto"],
                        help="the adaptations' updates (as rili adapt --set precision=...; default: the agent's)")
    args = parser.parse_args()
    try:  # an unknown option or an impossible value fails here, before any run
        options = {**get_budget(args.budget).transfer, **overrides(args.set)}
        TransferConfig.make(**options)
    except ValueError as error:
        parser.error(str(error))
    # adapt() leaves it unmodified: every run starts from the same agent
    agent = Agent.load(args.agent, precision=args.precision)
    for method in args.methods:
        started, curves = time.perf_counter(), []
        for run in range(args.first_run, args.first_run + args.runs):
            if method == REFERENCE:
                curves.append(frozen_rewards(agent, args.interactions, run))
                continue
            result = adapt(agent, PARTNER, method, interactions=args.interactions, seed=run,
                           progress=False, **(options if method == "transfer" else {}))
            curves.append(result.rewards)
        rewards = np.stack(curves)
        if args.save:
            np.save(args.save.format(method=method), rewards)
        fifth = max(1, args.interactions // 5)
        means = rewards.mean(1)
        first, settled = within_tolerance(rewards.mean(0), fifth)
        converged, kept = converged_at(rewards.mean(0))
        print(json.dumps({"agent": args.agent, "method": method, "precision": agent.precision, "runs": args.runs,
                          "first_run": args.first_run,
                          "interactions": args.interactions,
                          "options": options if method == "transfer" else {},
                          f"first_{EARLY}": round(float(rewards[:, :EARLY].mean()), 1),
                          "first_fifth": round(float(rewards[:, :fifth].mean()), 1),
                          "last_fifth": round(float(rewards[:, -fifth:].mean()), 1),
                          "all": round(float(means.mean()), 1), "sd_of_run_means": round(float(means.std(ddof=1)), 1)
                          if args.runs > 1 else None,
                          "converged_90_percent_at": converged, "converged_90_percent_for_good": kept,
                          "each_run_converged_90_percent": each_run_converged(rewards),
                          "within_10_percent_first": first, "within_10_percent_for_good": settled,
                          "seconds": round(time.perf_counter() - started)}), flush=True)


if __name__ == "__main__":
    main()
