"""Experiment 1, "Playing With Changing Partner Dynamics" (the paper's Figure of Simulations).

Oracle, SAC, LILI, SILI and RILI train on Dynamics 1-3 of Circle, Driving and Robot, the
partner switching with probability 0.01 after each interaction. Every trained agent is then
evaluated against each dynamics alone: mean action, no switching, the same evaluation seed
for every agent (so evaluation interaction i of every agent starts from the same partner
state). The planner of :mod:`rili.experiments.planner`, which knows the true dynamics, gives
the upper bound.

Outputs in the experiment folder:

- ``changing-partners.csv`` — one row per evaluation interaction:
  ``env, method, dynamics, seed, interaction, cost``;
- ``upper-bound.csv`` — the planner's interactions: ``env, dynamics, interaction, cost``;
- ``changing-partners.png`` / ``.pdf`` — per environment, the cost per dynamics and their
  average, one bar per method (SEM error bars), the upper bound as a line;
- ``stats.md`` — each seed's average cost and latent probe, the ANOVAs and post-hoc tests of :func:`analyse`.

Statistics (see :func:`analyse`): the subjects of the one-way repeated-measures ANOVA across
the five methods are *evaluation slots* (seed, interaction index): every method is measured
in every slot, from the same partner state at its start. With several seeds the same ANOVA on
per-seed means (subjects = seeds) is reported too; it is the stricter test, since
interactions of one agent are not independent. The paper's degrees of freedom (F(4, 49995)
for Circle) are those of a between-subjects ANOVA on interactions (N - k), which is reported
for comparison.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from rili.experiments import stats
from rili.experiments.budgets import Budget, PlannerSettings
from rili.experiments.common import Context, footer, pyplot, save_figure, write_csv
from rili.experiments.runs import TrainSpec, run_trainings, training_cpu_seconds
from rili.io import atomic_write_text, reuse_or_compute

NAME = "changing-partners"
ENVS = ("circle", "driving", "robot")
METHODS = ("oracle", "sac", "lili", "sili", "rili")
LABELS = {"oracle": "Oracle", "sac": "SAC", "lili": "LILI", "sili": "SILI", "rili": "RILI"}
DYNAMICS = ("dynamics1", "dynamics2", "dynamics3")
SWITCH_PROB = 0.01
EVAL_SEED = 12345


def train_specs(budget: Budget, seeds: int, envs: tuple[str, ...] = ENVS,
                methods: tuple[str, ...] = METHODS) -> list[TrainSpec]:
    """The trainings of experiment 1 (experiment 2 reuses its RILI ones)."""
    return [TrainSpec(env=env, algorithm=method, seed=seed, interactions=budget.train_interactions[env],
                      env_kwargs={"switch_prob": SWITCH_PROB}, config=dict(budget.agent),
                      checkpoint_every=budget.checkpoint_every, eval_partners=DYNAMICS,
                      eval_interactions=budget.eval_interactions[env], eval_seed=EVAL_SEED)
            for env in envs for method in methods for seed in range(budget.seeds_for(env, seeds))]


@dataclass(frozen=True)
class UpperBoundTask:
    """The planner's costs against ``partner``, kept in ``out_dir/upper-bound/<env>-<partner>.json``."""

    env: str
    partner: str
    settings: PlannerSettings
    out_dir: str

    def describe(self) -> str:
        return f"upper bound {self.env} {self.partner}"

    def __call__(self) -> list[float]:
        from rili.experiments.planner import plan_costs

        path = Path(self.out_dir) / "upper-bound" / f"{self.env}-{self.partner}.json"
        match = {"settings": asdict(self.settings), "seed": EVAL_SEED}
        return reuse_or_compute(path, match, lambda: {"costs": plan_costs(
            self.env, self.partner, self.settings, env_kwargs={}, seed=EVAL_SEED)})["costs"]


def run(budget: Budget, seeds: int, ctx: Context, command: str = "", envs: tuple[str, ...] = ENVS) -> dict[str, Any]:
    """Train, evaluate, plan, then write the CSVs, the figure and stats.md into ``ctx.out``; ``envs``: a subset of
    :data:`ENVS` (the report covers those alone; a later run with all of them reuses every training)."""
    specs = train_specs(budget, seeds, envs)
    # Longest first, so parallel workers finish together: Robot, then by interactions; RILI before the other methods
    # (the slowest, and experiment 2 adapts its agents: with --env it can start on them while the others train).
    specs.sort(key=lambda s: (s.env != "robot", -s.interactions, s.algorithm != "rili"))
    bounds = [UpperBoundTask(env, partner, budget.planner[env], str(ctx.out)) for env in envs for partner in DYNAMICS]
    trained, planned = run_trainings(specs, ctx.runs, ctx.jobs, ctx.address, ctx.population_size, extra=bounds)
    rows, bound_rows = [], []
    for result in trained:
        for dynamics, costs in result["costs"].items():
            rows += [{"env": result["env"], "method": result["algorithm"], "dynamics": dynamics,
                      "seed": result["seed"], "interaction": i + 1, "cost": c} for i, c in enumerate(costs)]
    for task, costs in zip(bounds, planned):
        bound_rows += [{"env": task.env, "dynamics": task.partner, "interaction": i + 1, "cost": c}
                       for i, c in enumerate(costs)]
    frame = pd.DataFrame(rows).sort_values(["env", "method", "dynamics", "seed", "interaction"])
    bound = pd.DataFrame(bound_rows)
    write_csv(frame, ctx.out / f"{NAME}.csv")
    write_csv(bound, ctx.out / "upper-bound.csv")
    plot(frame, bound, ctx.out / NAME)
    probe = {}
    for result in trained:
        probe.setdefault((result["env"], result["algorithm"]), []).append(final_probe_r2(result["run_dir"]))
    report = analyse(frame, bound, probe)
    wall = {r["name"]: round(r["seconds"], 1) for r in trained}
    text = (f"# Experiment 1: changing partners (budget `{budget.name}`, {budget.seeds_text(envs, seeds)})\n\n"
            f"Training interactions: {budget.train_interactions}; agent overrides: `{budget.agent}`; "
            f"evaluation interactions per dynamics: {budget.eval_interactions}.\n\n{report}"
            + footer(ctx, command or f"rili experiment {NAME} --budget {budget.name} --seeds {seeds}",
                     {"training": training_cpu_seconds([r["run_dir"] for r in trained])}))
    atomic_write_text(ctx.out / "stats.md", text)
    return {"csv": ctx.out / f"{NAME}.csv", "stats": ctx.out / "stats.md", "task_seconds": wall}


# ---------------------------------------------------------------- analysis
def with_average(frame: pd.DataFrame) -> pd.DataFrame:
    """``frame`` plus rows ``dynamics="average"``: each slot's (seed, interaction) mean over the dynamics."""
    avg = (frame.groupby(["env", "method", "seed", "interaction"], as_index=False)["cost"].mean()
           .assign(dynamics="average"))
    return pd.concat([frame, avg[frame.columns]], ignore_index=True)


def _methods_in(frame: pd.DataFrame) -> list[str]:
    present = list(dict.fromkeys(frame["method"]))
    return [m for m in METHODS if m in present] + [m for m in present if m not in METHODS]


def final_probe_r2(run_dir: str | Path) -> float:
    """The latent probe's R^2 (:func:`rili.agents.diagnostics.buffer_latent_r2`: how well z tells the partner's true
    strategy, on the training buffer) at the last interaction the training logged it; NaN where it never did (no
    learned latent, or no log)."""
    path = Path(run_dir) / "progress.csv"
    if not path.exists():
        return float("nan")
    logged = pd.read_csv(path, usecols=["latent_r2"])["latent_r2"].dropna()
    return float(logged.iloc[-1]) if len(logged) else float("nan")


def seed_summary(frame: pd.DataFrame, probe: dict[tuple[str, str], list[float]] | None = None) -> str:
    """Markdown: per env and method, each seed's average cost over the dynamics as mean (median, range) over seeds,
    and with ``probe`` (``{(env, method): [R^2 per seed]}``, :func:`final_probe_r2`) the latent probe's R^2 at the
    end of training, mean (range); "—" for a method without a learned latent."""
    per_seed = frame.groupby(["env", "method", "seed"])["cost"].mean()
    out = ["## Average cost per seed: mean (median, range over seeds)" + ("; the latent probe at the end of training"
           if probe else "") + "\n"]
    out += ["| env | method | seeds | average cost | median | range |" + (" probe R² |" if probe else ""),
            "|---|---|---:|---:|---:|---:|" + ("---:|" if probe else "")]
    for env in sorted(frame["env"].unique(), key=lambda e: ENVS.index(e) if e in ENVS else 99):
        for method in _methods_in(frame[frame["env"] == env]):
            costs = per_seed[env][method]
            row = (f"| {env} | {LABELS.get(method, method)} | {len(costs)} | {costs.mean():.1f} | {costs.median():.1f}"
                   f" | {costs.min():.1f} to {costs.max():.1f} |")
            if probe:
                r2 = np.asarray(probe.get((env, method), []), dtype=float)
                r2 = r2[np.isfinite(r2)]
                row += f" {r2.mean():.2f} ({r2.min():.2f} to {r2.max():.2f}) |" if len(r2) else " — |"
            out.append(row)
    return "\n".join(out) + "\n"


def analyse(frame: pd.DataFrame, bound: pd.DataFrame | None = None,
            probe: dict[tuple[str, str], list[float]] | None = None) -> str:
    """The statistics of experiment 1 as markdown: a table of means, each seed's average (:func:`seed_summary`, with
    the latent probe's R^2 where ``probe`` is given) and, per env and dynamics, the repeated-measures ANOVA
    (subjects = (seed, interaction) slots), partial eta squared, Holm-corrected paired t-tests, the ANOVA on seed
    means when there are >= 2 seeds, and the paper's between-subjects ANOVA on interactions."""
    data = with_average(frame)
    data = data.assign(slot=data["seed"].astype(str) + ":" + data["interaction"].astype(str))
    methods = _methods_in(data)
    columns = list(DYNAMICS) + ["average"]
    out = ["## Mean cost per interaction (SEM over evaluation slots)\n"]
    header = "| env | method | " + " | ".join(columns) + " |"
    out += [header, "|---|---|" + "---:|" * len(columns)]
    for env in sorted(data["env"].unique(), key=lambda e: ENVS.index(e) if e in ENVS else 99):
        sub = data[data["env"] == env]
        for method in methods:
            cells = []
            for dyn in columns:
                c = sub[(sub["method"] == method) & (sub["dynamics"] == dyn)]["cost"]
                cells.append(f"{c.mean():.1f} ± {c.std(ddof=1) / math.sqrt(len(c)):.1f}" if len(c) > 1 else
                             (f"{c.mean():.1f}" if len(c) else "—"))
            out.append(f"| {env} | {LABELS.get(method, method)} | " + " | ".join(cells) + " |")
        if bound is not None and len(bound) and env in set(bound["env"]):
            b = bound[bound["env"] == env].groupby("dynamics")["cost"].mean()
            cells = [f"{b[d]:.1f}" if d in b else "—" for d in DYNAMICS] + [f"{b.mean():.1f}"]
            out.append(f"| {env} | *upper bound (planner)* | " + " | ".join(cells) + " |")
    out.append("")
    out.append(seed_summary(frame, probe))

    seeds = data["seed"].nunique()
    for env in sorted(data["env"].unique(), key=lambda e: ENVS.index(e) if e in ENVS else 99):
        out.append(f"## {env}\n")
        anovas: dict[str, stats.AnovaResult] = {}
        posthoc_text = []
        for dyn in columns:
            sub = data[(data["env"] == env) & (data["dynamics"] == dyn)]
            if sub["method"].nunique() < 2:
                continue
            try:
                anovas[f"{dyn}: RM, subjects = slots"] = stats.rm_anova(sub, "cost", "slot", "method")
            except ValueError as exc:
                out.append(f"- {dyn}: repeated-measures ANOVA not possible ({exc})")
                continue
            if seeds >= 2:
                per_seed = sub.groupby(["seed", "method"], as_index=False)["cost"].mean()
                anovas[f"{dyn}: RM, subjects = seeds"] = stats.rm_anova(per_seed, "cost", "seed", "method")
            anovas[f"{dyn}: between, interactions (paper's df)"] = stats.oneway_anova(sub, "cost", "method")
            comparisons = stats.pairwise_paired(sub, "cost", "slot", "method", order=methods)
            posthoc_text.append(f"**{dyn}** — paired t-tests over slots, Holm-corrected:\n\n"
                                + stats.posthoc_markdown([_relabel(c) for c in comparisons], unit="cost") + "\n")
            if seeds >= 3:
                by_seed = stats.pairwise_paired(per_seed, "cost", "seed", "method", order=methods)
                posthoc_text.append(f"**{dyn}** — paired t-tests over seed means, Holm-corrected:\n\n"
                                    + stats.posthoc_markdown([_relabel(c) for c in by_seed], unit="cost") + "\n")
        out.append(stats.anova_markdown(anovas) + "\n")
        out += posthoc_text
    return "\n".join(out)


def _relabel(c: stats.Comparison) -> stats.Comparison:
    c.a, c.b = LABELS.get(c.a, c.a), LABELS.get(c.b, c.b)
    return c


def analyse_csv(path: str | Path, bound_path: str | Path | None = None) -> str:
    """:func:`analyse` on a ``changing-partners.csv`` (and optionally its ``upper-bound.csv``)."""
    frame = pd.read_csv(path)
    bound = pd.read_csv(bound_path) if bound_path is not None and Path(bound_path).exists() else None
    return analyse(frame, bound)


# -------------------------------------------------------------------- figure
def plot(frame: pd.DataFrame, bound: pd.DataFrame | None, stem: str | Path) -> list[Path]:
    """Per environment: bars of mean cost per dynamics and their average, SEM error bars; the
    planner's cost as a black line over each group."""
    plt = pyplot()
    data = with_average(frame)
    envs = [e for e in ENVS if e in set(data["env"])]
    methods = _methods_in(data)
    columns = list(DYNAMICS) + ["average"]
    fig, axes = plt.subplots(1, len(envs), figsize=(4.6 * len(envs), 4.1), dpi=120, squeeze=False)
    width = 0.8 / len(methods)
    for ax, env in zip(axes[0], envs):
        sub = data[data["env"] == env]
        for j, method in enumerate(methods):
            means, sems = [], []
            for dyn in columns:
                c = sub[(sub["method"] == method) & (sub["dynamics"] == dyn)]["cost"].to_numpy()
                means.append(c.mean() if len(c) else np.nan)
                sems.append(c.std(ddof=1) / math.sqrt(len(c)) if len(c) > 1 else 0.0)
            x = np.arange(len(columns)) - 0.4 + width * (j + 0.5)
            ax.bar(x, means, width, yerr=sems, capsize=2, label=LABELS.get(method, method), color=f"C{j}")
        if bound is not None and len(bound) and env in set(bound["env"]):
            b = bound[bound["env"] == env].groupby("dynamics")["cost"].mean()
            values = [b.get(d, np.nan) for d in DYNAMICS] + [b.mean()]
            for i, v in enumerate(values):
                ax.hlines(v, i - 0.42, i + 0.42, colors="black", linestyles="--", lw=1.4,
                          label="upper bound (planner)" if i == 0 else None)
        ax.set_xticks(range(len(columns)))
        ax.set_xticklabels(["Dynamics 1", "Dynamics 2", "Dynamics 3", "Average"])
        ax.set_title(env.capitalize())
        ax.set_ylabel("cost per interaction")
        ax.grid(axis="y", alpha=0.3)
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=len(labels), frameon=False, fontsize=9)
    fig.tight_layout(rect=(0, 0.07, 1, 1))
    paths = save_figure(fig, stem)
    plt.close(fig)
    return paths
