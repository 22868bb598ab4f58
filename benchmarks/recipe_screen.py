"""Screen a change to the training recipe: one training, evaluated along the way.

    python benchmarks/recipe_screen.py circle rili 3000 --seed 0 --set entropy_target=normalized reward_feedback=true

trains ``Agent(ENV, ALGO, recipe=--recipe, threads=1, **--set)`` and, at 500, 1 000, 1 500, 2 000, 3 000 ...
interactions, prints one JSON line: the evaluation (mean action, no switching, 190 interactions per
partner, seed 12345) per partner and its mean, the mean training cost of the last 250 interactions, the
temperature, the latent probe's R^2 and the seconds so far. The table in docs/recipes.md was made with an earlier
form of it (the same trainings and evaluations, without the probe)
(two such runs side by side, one thread each). One seed is a screen, not a result: the learning curves
(``rili experiment learning-curves``) are the measurement.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from rili.agents import Agent
from rili.agents.diagnostics import buffer_latent_r2
from rili.commands.train import overrides

MARKS = (500, 1000, 1500, 2000, 3000, 4000, 5000, 7500, 10000)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("env")
    parser.add_argument("algorithm")
    parser.add_argument("interactions", type=int)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--recipe", default="paper", help="the recipe the --set changes go on top of")
    parser.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE")
    parser.add_argument("--env-set", nargs="*", default=[], metavar="KEY=VALUE",
                        help="environment arguments, e.g. observe_tower=true")
    parser.add_argument("--save",
                        help="write the agent's checkpoint here at every mark ({mark} in the path: one file per mark)")
    args = parser.parse_args()
    agent = Agent(args.env, args.algorithm, seed=args.seed, recipe=args.recipe, threads=1,
                  env_kwargs=overrides(args.env_set), **overrides(args.set))
    costs, alphas = [], []

    def record(_agent: Agent, row: dict) -> None:
        costs.append(row["cost"])
        if "alpha" in row:
            alphas.append(float(row["alpha"]))

    started, done = time.perf_counter(), 0
    for mark in [m for m in MARKS if m < args.interactions] + [args.interactions]:
        agent.learn(mark - done, progress=False, callback=record)
        done = mark
        results = agent.evaluate(interactions=190)
        evaluation = {name: round(r["mean_cost"], 1) for name, r in results.items()}
        print(json.dumps({"env": args.env, "algorithm": args.algorithm, "recipe": args.recipe, "set": args.set,
                          "env_set": args.env_set,
                          "seed": args.seed, "interactions": mark,
                          "evaluation": evaluation, "mean": round(float(np.mean(list(evaluation.values()))), 1),
                          "training_last250": round(float(np.mean(costs[-250:])), 1),
                          "alpha": round(float(np.mean(alphas[-50:])), 4) if alphas else None,
                          "latent_r2": round(buffer_latent_r2(agent), 3),
                          "seconds": round(time.perf_counter() - started)}), flush=True)
        if args.save:
            agent.save(args.save.format(mark=mark))


if __name__ == "__main__":
    main()
