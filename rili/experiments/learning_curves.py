"""Learning curves: evaluation cost against training interactions, training recipes side by side.

For each environment, RILI trains under every recipe asked for (``paper``, ``default``) and the
Oracle under the first recipe that is not the paper's (the Oracle is given the partner's true
strategy, so it shows what the SAC core alone reaches; RILI's distance to it is the latent's
share of the cost). Each training is evaluated at evenly spaced marks — mean action, no
switching, the training partners one at a time, the same evaluation seed for all — and the
planner that knows the dynamics (:mod:`rili.experiments.planner`) gives the line to reach
(Tower: 0, every block where the robot wants it).

Outputs in the experiment folder:

- ``learning-curves.csv`` — one row per (env, method, recipe, seed, interactions, partner):
  the mean evaluation cost and the latent probe's R^2 (:mod:`rili.agents.diagnostics`);
- ``learning-curves.png`` / ``.pdf`` — per environment, the mean over partners against
  interactions (the seeds' mean, their range shaded), the planner dashed;
- ``stats.md`` — the table of the last mark, per method and recipe, with the seeds' values.

Every training is checkpointed in its own run directory (``RUNS/learning-curves/<name>``); the seeds of one
training train together as a population (``--population-size`` caps a block; the population's manifest in
``RUNS/learning-curves/populations/``); a mark once evaluated is stored in the run's ``curve.json``, so a
rerun only does what is missing. A run directory that holds another training (say, one trained under a recipe
since changed) is an error, not a curve reused.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import pandas as pd

from rili.agents.config import RECIPES
from rili.agents.diagnostics import evaluation_r2
from rili.experiments.budgets import Budget
from rili.experiments.common import Context, footer, pyplot, save_figure, write_csv
from rili.experiments.runs import TrainSpec, run_tasks, seed_blocks, training_cpu_seconds
from rili.io import atomic_write_json, atomic_write_text, read_if_matching
from rili.logs import elapsed_seconds
from rili.runs import RUN_FILE, check_run_dir, train, train_population

NAME = "learning-curves"
ENVS = ("circle", "driving", "robot", "tower")
SWITCH_PROB = 0.01
EVAL_SEED = 12345
CURVE_FILE = "curve.json"
PLANNED_ENVS = ("circle", "driving", "robot")  # Tower's best is 0: no search needed


def train_specs(budget: Budget, seeds: int, envs: Sequence[str], recipes: Sequence[str]) -> list[TrainSpec]:
    """RILI under each recipe, and the Oracle under the first recipe other than the paper's."""
    for recipe in recipes:
        if recipe not in RECIPES:
            raise ValueError(f"unknown recipe {recipe!r}; accepted: {', '.join(RECIPES)}")
    oracle_recipe = next((r for r in recipes if r != "paper"), recipes[0])
    # The paper's recipe last: on a budget cut short, the new recipe's curves are the ones done.
    pairs = [("rili", r) for r in recipes if r != "paper"] + [("oracle", oracle_recipe)]
    pairs += [("rili", "paper")] if "paper" in recipes else []
    return [TrainSpec(env=env, algorithm=algorithm, seed=seed, interactions=curve_interactions(budget, env),
                      env_kwargs={"switch_prob": SWITCH_PROB}, config={**budget.curve_agent, "recipe": recipe},
                      checkpoint_every=budget.checkpoint_every, eval_interactions=budget.curve_eval_interactions,
                      eval_seed=EVAL_SEED)
            for env in envs for algorithm, recipe in pairs for seed in range(budget.seeds_for(env, seeds))]


def curve_interactions(budget: Budget, env: str) -> int:
    """The budget's training interactions for ``env``: its own entry, or for an environment of your own Circle's."""
    return budget.curve_interactions.get(env, budget.curve_interactions["circle"])


def check_envs(envs: Sequence[str]) -> None:
    """Raise ValueError for a name that is no environment (a built-in, a registered id or an entry point)."""
    import rili.envs

    for env in envs:
        rili.envs.env_id(env)


def stored_curve(spec: TrainSpec, run_dir: Path) -> dict[str, Any] | None:
    """The evaluations in ``run_dir``'s ``curve.json`` under ``spec``'s evaluation settings (None: none yet).

    Raises ValueError if ``run_dir`` holds a training other than ``spec``'s, so that a curve trained under
    another configuration is never reported, or continued, as this one.
    """
    if (run_dir / RUN_FILE).exists():
        check_run_dir(spec, run_dir, remedy="not the one this experiment asks for: pass another --runs folder (or "
                      "delete that run) to train it")
    return read_if_matching(run_dir / CURVE_FILE, {"settings": eval_settings(spec)})


def eval_settings(spec: TrainSpec) -> dict[str, Any]:
    """How a curve's marks are evaluated: they are kept only under the same settings."""
    return {"interactions": spec.eval_interactions, "seed": spec.eval_seed, "policy": "mean"}


def marks(total: int, count: int) -> list[int]:
    """``count`` evenly spaced evaluation points up to ``total`` (at least 1 apart)."""
    return sorted({max(1, round(total * (i + 1) / count)) for i in range(count)})


@dataclass(frozen=True)
class CurveTask:
    """Train ``specs`` (one training at one or more seeds; several train as one population) up to
    each of ``points`` in turn and evaluate every member there; evaluations already in a run's
    ``curve.json`` (with the same evaluation settings) are kept, not redone."""

    specs: tuple[TrainSpec, ...]
    runs_dir: str
    points: tuple[int, ...]

    def describe(self) -> str:
        names = self.specs[0].name + (f"-{self.specs[-1].seed}" if len(self.specs) > 1 else "")
        return f"learning curve {names}"

    def __call__(self) -> list[dict[str, Any]]:
        lead = self.specs[0]
        run_dirs = [Path(self.runs_dir) / NAME / spec.name for spec in self.specs]  # apart from experiment 1's
        paths = [run_dir / CURVE_FILE for run_dir in run_dirs]
        stored = [stored_curve(spec, run_dir) or {"settings": eval_settings(spec), "marks": {}}
                  for spec, run_dir in zip(self.specs, run_dirs)]
        started = time.perf_counter()
        for point in self.points:
            if all(str(point) in s["marks"] for s in stored):
                continue
            specs = [replace(spec, interactions=point) for spec in self.specs]
            if len(specs) == 1:
                agents = [train(specs[0], run_dirs[0])]
            else:
                directory = Path(self.runs_dir) / NAME / "populations" / f"{lead.name}-{specs[-1].seed}"
                agents = train_population(specs, directory, run_dirs=run_dirs).members
            for agent, mark, path in zip(agents, stored, paths):
                if str(point) in mark["marks"]:
                    continue
                results = agent.evaluate(interactions=lead.eval_interactions, seed=lead.eval_seed)
                mark["marks"][str(point)] = {"costs": {p: r["mean_cost"] for p, r in results.items()},
                                             "latent_r2": evaluation_r2(results)}
                atomic_write_json(path, mark)
        return [{"spec": spec, "marks": mark["marks"], "seconds": time.perf_counter() - started}
                for spec, mark in zip(self.specs, stored)]


def training_partners(env: str) -> list[str]:
    """The environment's default training pool: the partners each curve is evaluated against."""
    import rili.envs

    made = rili.envs.make(env)
    names = list(made.partners)
    made.close()
    return names


def run(budget: Budget, seeds: int, ctx: Context, command: str = "", envs: Sequence[str] = ("circle",),
        recipes: Sequence[str] = ("paper", "default")) -> dict[str, Any]:
    """Train and evaluate at every mark (and the planner), then :func:`report`."""
    check_envs(envs)
    from rili.experiments.changing_partners import UpperBoundTask

    blocks = seed_blocks(train_specs(budget, seeds, envs, recipes), ctx.population_size)
    curves = [CurveTask(block, str(ctx.runs), tuple(marks(block[0].interactions, budget.curve_marks)))
              for block in blocks]
    bounds = [UpperBoundTask(env, partner, budget.planner[env], str(ctx.out))
              for env in envs if env in PLANNED_ENVS for partner in training_partners(env)]
    run_tasks([*curves, *bounds], jobs=ctx.jobs, address=ctx.address)
    return report(budget, seeds, ctx, command, envs, recipes)


def report(budget: Budget, seeds: int, ctx: Context, command: str = "", envs: Sequence[str] = ("circle",),
           recipes: Sequence[str] = ("paper", "default")) -> dict[str, Any]:
    """Write the CSV, the figure and stats.md from what the runs hold on disk: every mark evaluated
    so far (so an experiment stopped part way can be reported as far as it got)."""
    from rili.experiments.changing_partners import UpperBoundTask

    rows, run_dirs = [], []
    for spec in train_specs(budget, seeds, envs, recipes):
        run_dir = Path(ctx.runs) / NAME / spec.name
        run_dirs.append(run_dir)
        stored = stored_curve(spec, run_dir)
        seconds = elapsed_seconds(run_dir)
        for point, mark in (stored or {"marks": {}})["marks"].items():
            for partner, cost in mark["costs"].items():
                rows.append({"env": spec.env, "method": spec.algorithm, "recipe": spec.config["recipe"],
                             "seed": spec.seed, "interactions": int(point), "partner": partner, "cost": cost,
                             "latent_r2": mark["latent_r2"], "train_seconds": seconds.get(int(point), float("nan"))})
    if not rows:
        raise ValueError(f"no learning-curve evaluations under {Path(ctx.runs) / NAME} for these settings")
    frame = pd.DataFrame(rows).sort_values(["env", "method", "recipe", "seed", "interactions", "partner"])
    envs = [env for env in envs if env in set(frame["env"])]
    planner = {env: float(np.mean([np.mean(UpperBoundTask(env, p, budget.planner[env], str(ctx.out))())
                                   for p in training_partners(env)]))
               if env in PLANNED_ENVS else 0.0 for env in envs if env in ENVS}  # Tower: 0, every block in place;
    # an environment of your own has no planner
    write_csv(frame, ctx.out / f"{NAME}.csv")
    plot(frame, planner, ctx.out / NAME)
    text = (f"# Learning curves (budget `{budget.name}`, {budget.seeds_text(tuple(envs), seeds)}, recipes "
            f"{', '.join(recipes)})\n\n"
            f"Training interactions: { {e: curve_interactions(budget, e) for e in envs} }; agent overrides: "
            f"`{budget.curve_agent}`; evaluation: mean action, no switching, {budget.curve_eval_interactions} "
            f"interactions per partner.\n\n{summary(frame, planner)}"
            + footer(ctx, command or f"rili experiment {NAME} --budget {budget.name} --seeds {seeds}",
                     {"training": training_cpu_seconds(run_dirs)}))
    atomic_write_text(ctx.out / "stats.md", text)
    return {"csv": ctx.out / f"{NAME}.csv", "stats": ctx.out / "stats.md", "planner": planner}


def per_seed(frame: pd.DataFrame) -> pd.DataFrame:
    """Mean cost over partners per (env, method, recipe, seed, interactions)."""
    keys = ["env", "method", "recipe", "seed", "interactions"]
    return frame.groupby(keys, as_index=False).agg(cost=("cost", "mean"), latent_r2=("latent_r2", "first"),
                                                   train_seconds=("train_seconds", "first"))


def summary(frame: pd.DataFrame, planner: dict[str, float]) -> str:
    """A markdown table of the last mark: per method and recipe, the seeds' median and values."""
    seeds = per_seed(frame)
    lines = ["| env | method | recipe | interactions | median cost | per seed | per partner (seed mean) | latent R^2 "
             "| training s per seed |", "|---|---|---|---|---|---|---|---|---|"]
    for (env, method, recipe), group in seeds.groupby(["env", "method", "recipe"]):
        last = group["interactions"].max()
        at = group[group["interactions"] == last]
        partners = frame[(frame["env"] == env) & (frame["method"] == method) & (frame["recipe"] == recipe)
                         & (frame["interactions"] == last)].groupby("partner")["cost"].mean()
        r2 = at["latent_r2"].dropna()
        lines.append(f"| {env} | {method} | {recipe} | {last} | {at['cost'].median():.0f} | "
                     f"{', '.join(f'{c:.0f}' for c in at['cost'])} | "
                     f"{', '.join(f'{p} {c:.0f}' for p, c in partners.items())} | "
                     f"{', '.join(f'{v:.3f}' for v in r2) if len(r2) else '-'} | "
                     f"{', '.join(f'{v:.0f}' for v in at['train_seconds'])} |")
    lines.append("")
    lines += [f"Planner (knows the dynamics), {env}: {cost:.0f}" for env, cost in planner.items()]
    return "\n".join(lines) + "\n"


def plot(frame: pd.DataFrame, planner: dict[str, float], stem: str | Path) -> list[Path]:
    """Per environment: the seeds' mean cost over partners against interactions, range shaded."""
    plt = pyplot()
    seeds = per_seed(frame)
    envs = list(dict.fromkeys(seeds["env"]))
    fig, axes = plt.subplots(1, len(envs), figsize=(4.8 * len(envs), 3.9), dpi=120, squeeze=False)
    for ax, env in zip(axes[0], envs):
        sub = seeds[seeds["env"] == env]
        for j, ((method, recipe), group) in enumerate(sub.groupby(["method", "recipe"])):
            stats = group.groupby("interactions")["cost"].agg(["mean", "min", "max"])
            label = f"{'RILI' if method == 'rili' else method.capitalize()} ({recipe})"
            ax.plot(stats.index, stats["mean"], marker="o", ms=3, color=f"C{j}", label=label)
            ax.fill_between(stats.index, stats["min"], stats["max"], color=f"C{j}", alpha=0.15)
        if env in planner:
            ax.axhline(planner[env], color="black", ls="--", lw=1.2, label="planner (knows the dynamics)")
        ax.set_title(env.capitalize() if env in ENVS else env.split(":")[-1])
        ax.set_xlabel("training interactions")
        ax.set_ylabel("evaluation cost per interaction")
        ax.grid(alpha=0.3)
    handles, labels = axes[0][0].get_legend_handles_labels()
    columns = min(len(labels), 2 * len(envs))  # a single panel's legend in two columns, so it fits
    rows = -(-len(labels) // columns)
    fig.legend(handles, labels, loc="lower center", ncol=columns, frameon=False, fontsize=9)
    fig.tight_layout(rect=(0, 0.05 + 0.05 * rows, 1, 1))
    paths = save_figure(fig, stem)
    plt.close(fig)
    return paths
