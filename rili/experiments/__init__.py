"""The paper's experiments, end to end: ``rili experiment changing-partners | new-partner | user-study``,
and ``learning-curves`` (evaluation cost against training interactions, recipes side by side).

- :mod:`~rili.experiments.changing_partners` — experiment 1 (five methods, Dynamics 1-3, the
  upper-bound planner of :mod:`~rili.experiments.planner`);
- :mod:`~rili.experiments.new_partner` — experiment 2 (RILI-Transfer, -Scratch, -Resume);
- :mod:`~rili.experiments.user_study` — the user study with simulated participants;
- :mod:`~rili.experiments.learning_curves` — learning curves of RILI under each training recipe and the Oracle;
- :mod:`~rili.experiments.stats` — the ANOVAs and post-hoc tests;
- :mod:`~rili.experiments.budgets` — ``smoke``, ``quick``, ``standard``, ``paper``;
- :mod:`~rili.experiments.runs` — trainings and evaluations as tasks, run in-process or through Ray.

Example::

    from rili.experiments import run_experiment
    run_experiment("changing-partners", budget="quick", jobs=2)
"""

from __future__ import annotations

import dataclasses
import os
from typing import Any, Sequence

from rili.experiments.budgets import get_budget, with_precision

EXPERIMENTS = ("changing-partners", "new-partner", "user-study", "learning-curves")


def run_experiment(name: str, budget: str = "quick", seeds: int | None = None, jobs: int = 1,
                   ray_address: str | None = None, out: str | os.PathLike | None = None,
                   runs: str | os.PathLike | None = None, command: str = "",
                   recipe: Sequence[str] | str | None = None, envs: Sequence[str] | None = None,
                   population_size: int | None = None, precision: str | None = None) -> dict[str, Any]:
    """Run (or finish) experiment ``name`` at ``budget``; returns the paths written.

    ``out`` defaults to ``results/<budget>/<name>``, ``runs`` (the trainings, shared by the
    experiments) to ``<out>/../runs``. ``seeds`` defaults to the budget's (per environment where it has
    ``env_seeds``); given, it holds on every environment. ``recipe``: the training
    recipe of every agent (default: :data:`~rili.agents.config.DEFAULT_RECIPE`); ``learning-curves``
    takes several and ``envs`` (default: Circle; any environment); ``changing-partners`` and ``new-partner`` take
    ``envs``, some of Circle, Driving and Robot (default: all three; a later run with more reuses the work done).
    ``population_size``: the most seeds of one training trained together as a population (default: all; 1: every
    training alone). ``precision``: every
    agent's (:class:`~rili.agents.config.AgentConfig`; None: the budget's, float32). It is part of each training's
    configuration, so trainings of another precision in ``runs`` are not reused (an error names them).
    """
    from rili.experiments import changing_partners, learning_curves, new_partner, user_study
    from rili.experiments.common import make_context

    modules = {"changing-partners": changing_partners, "new-partner": new_partner, "user-study": user_study,
               "learning-curves": learning_curves}
    b, n_seeds, recipes = _settings(name, budget, seeds, recipe, envs, population_size, precision)
    ctx = make_context(name, budget, out, runs, jobs, ray_address, population_size)
    if name == "learning-curves":
        return learning_curves.run(b, n_seeds, ctx, command=command, envs=tuple(envs or ("circle",)),
                                   recipes=tuple(recipes))
    if envs:  # some of experiment 1's or 2's environments (_settings checked them), each once
        return modules[name].run(b, n_seeds, ctx, command=command, envs=tuple(dict.fromkeys(envs)))
    return modules[name].run(b, n_seeds, ctx, command=command)


def experiment_status(name: str, budget: str = "quick", seeds: int | None = None,
                      out: str | os.PathLike | None = None, runs: str | os.PathLike | None = None,
                      recipe: Sequence[str] | str | None = None, envs: Sequence[str] | None = None,
                      precision: str | None = None) -> str:
    """How far :func:`run_experiment` with these arguments has got, read from its folders (nothing is run or made):
    per training its logged interactions, finished and evaluated seeds; for ``new-partner`` its adaptation runs
    done (:mod:`rili.experiments.status`)."""
    from rili.experiments import changing_partners, learning_curves, new_partner, user_study
    from rili.experiments.common import folders
    from rili.experiments.status import status_text, training_status

    b, n_seeds, recipes = _settings(name, budget, seeds, recipe, envs, None, precision)
    out_path, runs_path = folders(name, budget, out, runs)
    adaptations = None
    paper_envs = tuple(dict.fromkeys(envs or changing_partners.ENVS)) if name != "learning-curves" else ()
    if name == "changing-partners":
        specs = changing_partners.train_specs(b, n_seeds, paper_envs)
    elif name == "new-partner":
        specs = new_partner.training_specs(b, n_seeds, paper_envs)
        tasks = new_partner.adapt_tasks(b, n_seeds, out_path, runs_path, paper_envs)
        adaptations = (sum(task.is_done() for task in tasks), len(tasks))
    elif name == "user-study":
        specs = user_study.train_specs(b, n_seeds)
    else:
        specs = learning_curves.train_specs(b, n_seeds, tuple(envs or ("circle",)), tuple(recipes))
    return status_text(f"{name}, budget {b.name}", training_status(specs, runs_path), runs_path, adaptations)


def _settings(name: str, budget: str, seeds: int | None, recipe: Sequence[str] | str | None,
              envs: Sequence[str] | None, population_size: int | None,
              precision: str | None) -> tuple[Any, int, list[str]]:
    """The budget as ``run_experiment``'s arguments change it, the seeds and the recipes (learning-curves' default:
    the paper's and ``default``); ValueError for a wrong one."""
    from rili.agents.config import DEFAULT_RECIPE, RECIPES

    if name not in EXPERIMENTS:
        raise ValueError(f"unknown experiment {name!r}; accepted: {', '.join(EXPERIMENTS)}")
    recipes = [recipe] if isinstance(recipe, str) else list(recipe or [])
    for r in recipes:
        if r not in RECIPES:
            raise ValueError(f"unknown recipe {r!r}; accepted: {', '.join(RECIPES)}")
    if name != "learning-curves" and len(recipes) > 1:
        raise ValueError(f"{name} trains under one recipe; several are for learning-curves")
    b = get_budget(budget)
    if precision is not None:
        b = with_precision(b, precision)
    n_seeds = b.seeds if seeds is None else int(seeds)
    if n_seeds < 1:
        raise ValueError(f"--seeds must be at least 1, got {n_seeds}")
    if seeds is not None:  # --seeds N: N on every environment
        b = dataclasses.replace(b, seeds=n_seeds, env_seeds={})
    if population_size is not None and population_size < 1:
        raise ValueError(f"--population-size must be at least 1, got {population_size}")
    if name != "learning-curves":
        if envs and name == "user-study":
            raise ValueError("--env is not for user-study: it runs on Tower alone")
        if envs:  # some of experiments 1 and 2's
            from rili.experiments.changing_partners import ENVS

            unknown = [env for env in envs if env not in ENVS]
            if unknown:
                raise ValueError(f"{name} runs on {', '.join(ENVS)} (their new partners are built in), not on "
                                 f"{', '.join(map(repr, unknown))}; --env picks some of them")
        b = dataclasses.replace(b, agent={**b.agent, "recipe": recipes[0] if recipes else DEFAULT_RECIPE})
    elif not recipes:
        recipes = ["paper", DEFAULT_RECIPE]
    return b, n_seeds, recipes


__all__ = ["EXPERIMENTS", "experiment_status", "run_experiment"]
