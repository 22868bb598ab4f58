"""RILI-Transfer's options on experiment 2's agent: several runs with the new partner, summarised.

    python benchmarks/transfer_options.py driving --runs-dir runs/exp2 --set latent_updates=40

trains (or reuses, in ``--runs-dir``) experiment 2's RILI agent for ENV at ``--budget`` (seed 0, as
``rili experiment new-partner`` trains it), then adapts it to the ``new`` partner by RILI-Transfer ``--runs``
times (run r seeded with r, as the experiment does) with the budget's Transfer options and the ``--set`` ones on
top. It prints one JSON line: the reward per interaction over the first 50, the last 50 and the whole run (the
mean over the runs), the standard deviation of the runs' means, and where the runs' mean curve comes within 10 %
of its last fifth, first and for good (``within_tolerance``, as the experiment's stats.md gives it).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from rili.agents import Agent
from rili.agents.adapt import adapt
from rili.commands.train import overrides
from rili.experiments.budgets import get_budget
from rili.experiments.changing_partners import train_specs
from rili.experiments.new_partner import PARTNER, within_tolerance
from rili.experiments.runs import run_trainings


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("env")
    parser.add_argument("--budget", default="quick")
    parser.add_argument("--runs-dir", default="runs/transfer-options", help="where the trained agent is kept")
    parser.add_argument("--runs", type=int, help="adaptation runs (default: the budget's)")
    parser.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", help="RILI-Transfer options")
    args = parser.parse_args()
    budget = get_budget(args.budget)
    trained, _ = run_trainings(train_specs(budget, 1, envs=(args.env,), methods=("rili",)), args.runs_dir,
                               jobs=1, population_size=1)
    checkpoint = Path(trained[0]["run_dir"]) / "checkpoint.pt"
    options = {**budget.transfer, **overrides(args.set)}
    started, curves = time.perf_counter(), []
    for run in range(args.runs or budget.adapt_runs):
        result = adapt(Agent.load(checkpoint), PARTNER, "transfer", interactions=budget.adapt_interactions,
                       seed=run, progress=False, **options)
        curves.append(result.rewards)
    rewards = np.stack(curves)
    mean = rewards.mean(0)
    first, stays = within_tolerance(mean, len(mean) // 5)
    print(json.dumps({"env": args.env, "budget": budget.name, "options": options, "runs": len(curves),
                      "first50": round(float(mean[:50].mean()), 1), "last50": round(float(mean[-50:].mean()), 1),
                      "all": round(float(mean.mean()), 1), "sd_of_runs": round(float(rewards.mean(1).std()), 1),
                      "within_10pct_at": first, "stays_from": stays,
                      "seconds": round(time.perf_counter() - started)}))


if __name__ == "__main__":
    main()
