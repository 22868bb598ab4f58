"""The paper's experiments, end to end: ``rili experiment changing-partners | new-partner | user-study``.

- :mod:`~rili.experiments.changing_partners` — experiment 1 (five methods, Dynamics 1-3, the
  upper-bound planner of :mod:`~rili.experiments.planner`);
- :mod:`~rili.experiments.new_partner` — experiment 2 (RILI-Transfer, -Scratch, -Resume);
- :mod:`~rili.experiments.user_study` — the user study with simulated participants;
- :mod:`~rili.experiments.stats` — the ANOVAs and post-hoc tests;
- :mod:`~rili.experiments.budgets` — ``smoke``, ``quick``, ``paper``;
- :mod:`~rili.experiments.runs` — trainings and evaluations as tasks, run in-process or through Ray.

Example::

    from rili.experiments import run_experiment
    run_experiment("changing-partners", budget="quick", jobs=2)
"""

from __future__ import annotations

import os
from typing import Any

from rili.experiments.budgets import get_budget

EXPERIMENTS = ("changing-partners", "new-partner", "user-study")


def run_experiment(name: str, budget: str = "quick", seeds: int | None = None, jobs: int = 1,
                   ray_address: str | None = None, out: str | os.PathLike | None = None,
                   runs: str | os.PathLike | None = None, command: str = "") -> dict[str, Any]:
    """Run (or finish) experiment ``name`` at ``budget``; returns the paths written.

    ``out`` defaults to ``results/<budget>/<name>``, ``runs`` (the trainings, shared by the
    experiments) to ``<out>/../runs``. ``seeds`` defaults to the budget's.
    """
    from rili.experiments import changing_partners, new_partner, user_study
    from rili.experiments.common import make_context

    modules = {"changing-partners": changing_partners, "new-partner": new_partner, "user-study": user_study}
    if name not in modules:
        raise ValueError(f"unknown experiment {name!r}; accepted: {', '.join(EXPERIMENTS)}")
    b = get_budget(budget)
    n_seeds = b.seeds if seeds is None else int(seeds)
    if n_seeds < 1:
        raise ValueError(f"--seeds must be at least 1, got {n_seeds}")
    ctx = make_context(name, budget, out, runs, jobs, ray_address)
    return modules[name].run(b, n_seeds, ctx, command=command)


__all__ = ["EXPERIMENTS", "run_experiment"]
