"""One method's trainings of the learning-curve experiment, alone: the experiment's own runs and evaluations.

    python benchmarks/curve_runs.py circle oracle --runs RUNS

trains the ``--seeds`` seeds of ALGORITHM under ``--recipe`` exactly as ``rili experiment learning-curves --budget
BUDGET --env ENV --recipe RECIPE ... --runs RUNS`` trains them (one population, its evaluation marks), into the same
RUNS folder (``--precision P``: as the experiment's ``--set precision=P``; ``--first-seed F``: only the seeds from F
on, as a population of their own), and prints each seed's mean cost over the training partners at every mark. The
experiment run later with that RUNS folder keeps these runs and trains only the rest. It is how a method whose
training a change cannot affect (the Oracle under a new latent), or one measured on new code, is rerun without its
experiment's other methods.
"""

from __future__ import annotations

import argparse
import dataclasses
import json

import numpy as np

from rili.experiments.budgets import get_budget, with_precision
from rili.experiments.learning_curves import CurveTask, marks, train_specs
from rili.experiments.runs import seed_blocks


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("env")
    parser.add_argument("algorithm", choices=["rili", "oracle"])
    parser.add_argument("--runs", required=True, help="the experiment's --runs folder")
    parser.add_argument("--recipe", default="default", help="the recipe the experiment gives this method")
    parser.add_argument("--budget", default="quick")
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--first-seed", type=int, default=0,
                        help="train only the seeds from this one on (more seeds later, in a population of their own)")
    parser.add_argument("--precision", help="float32, bfloat16 or auto, as the experiment's --set precision=...")
    args = parser.parse_args()
    # --seeds holds on every environment, as the experiment's --seeds does (the budget's env_seeds set aside)
    budget = dataclasses.replace(get_budget(args.budget), env_seeds={})
    if args.precision:
        try:
            budget = with_precision(budget, args.precision)
        except ValueError as error:
            raise SystemExit(str(error)) from None
    # The experiment's own specs: with "paper" listed too, as `--recipe default paper` makes them
    specs = [spec for spec in train_specs(budget, args.seeds, [args.env], [args.recipe, "paper"])
             if spec.algorithm == args.algorithm and spec.config["recipe"] == args.recipe
             and spec.seed >= args.first_seed]
    if not specs:
        raise SystemExit(f"the experiment trains no {args.algorithm} under recipe {args.recipe!r}")
    for block in seed_blocks(specs):
        for row in CurveTask(block, args.runs, tuple(marks(block[0].interactions, budget.curve_marks)))():
            means = {mark: round(float(np.mean(list(v["costs"].values()))), 1) for mark, v in row["marks"].items()}
            print(json.dumps({"run": row["spec"].name, "mean_cost": means, "seconds": round(row["seconds"])}),
                  flush=True)


if __name__ == "__main__":
    main()
