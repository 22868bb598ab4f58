"""Experiment 2, "Playing With New Partner Dynamics": RILI-Transfer, -Scratch and -Resume.

The RILI agents of experiment 1 (trained on Dynamics 1-3) meet each environment's ``new``
partner for ``adapt_interactions`` interactions (the paper: 500), ``adapt_runs`` runs per
method (the paper: 5), by :func:`rili.agents.adapt.adapt`. Run r starts from the RILI
agent of seed ``r mod seeds`` (the environment's seeds) and seeds its adaptation with r.

Outputs in the experiment folder: ``new-partner.csv`` (``env, method, run, agent_seed,
interaction, reward``), ``new-partner.png``/``.pdf`` (reward against interaction, mean and
standard-deviation band over runs, one panel per environment) and ``stats.md``. Each
adaptation run writes its own folder under ``adapt/`` (rewards, checkpoint) and is skipped
by a rerun once finished.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from rili.experiments import stats
from rili.experiments.budgets import Budget
from rili.experiments.changing_partners import ENVS, train_specs
from rili.experiments.common import Context, footer, pyplot, save_figure, write_csv
from rili.experiments.runs import TrainSpec, run_tasks, run_trainings, training_cpu_seconds
from rili.io import atomic_write_text, read_if_matching, reuse_or_compute
from rili.plots import running_mean

NAME = "new-partner"
METHODS = ("transfer", "scratch", "resume")
LABELS = {"transfer": "RILI-Transfer", "scratch": "RILI-Scratch", "resume": "RILI-Resume"}
PARTNER = "new"
DONE_FILE = "done.json"
SETTLE_WINDOW = 10  # how soon a method settles: its running mean over this many interactions ...
SETTLE_TOLERANCE = 0.1  # ... within this fraction of its end (issue 13: within 10 % in under 50 interactions)
# Convergence as the share of the way covered from the start (the first CONVERGE_START interactions' mean) to the end
# (the last CONVERGE_END's), by the SETTLE_WINDOW running mean: unlike "within 10 % of the end", it does not
# become meaningless where the end is near zero (Robot), and it does not reward a method that never moved.
CONVERGE_SHARE, CONVERGE_START, CONVERGE_END = 0.9, 10, 100
EARLY = 50  # the "first 50 interactions" that a method must also lead over


@dataclass(frozen=True)
class AdaptTask:
    """Adapt the agent in ``run_dir`` to the new partner by ``method``; its ``rewards`` and ``seconds``, kept in
    ``out_dir``.

    ``env`` and ``run`` (the run's number) only label the results.
    """

    env: str
    method: str
    run: int
    run_dir: str
    interactions: int
    out_dir: str
    options: dict[str, Any] = field(default_factory=dict)  # RILI-Transfer's (transfer only)

    @property
    def seed(self) -> int:
        return self.run  # run r seeds its adaptation with r

    @property
    def method_options(self) -> dict[str, Any]:
        """The options this run's method takes: RILI-Transfer's, none for the others."""
        return self.options if self.method == "transfer" else {}

    def describe(self) -> str:
        return f"adapt {Path(self.out_dir).name}"

    def __call__(self) -> dict[str, Any]:
        from rili.agents import Agent
        from rili.agents.adapt import adapt

        def compute() -> dict[str, Any]:
            agent = Agent.load(Path(self.run_dir) / "checkpoint.pt")
            result = adapt(agent, PARTNER, self.method, interactions=self.interactions, seed=self.seed,
                           out=self.out_dir, progress=False, **self.method_options)
            return {"rewards": [float(r) for r in result.rewards], "seconds": result.seconds}

        return reuse_or_compute(Path(self.out_dir) / DONE_FILE, self.settings(), compute)

    def settings(self) -> dict[str, Any]:
        """What its ``done.json`` records the run was made with; one made otherwise is made again."""
        return {"settings": {"run": str(self.run_dir), "method": self.method, "interactions": self.interactions,
                             "seed": self.seed, "options": self.method_options}}

    def is_done(self) -> bool:
        """Whether its ``done.json`` holds this run's rewards."""
        return read_if_matching(Path(self.out_dir) / DONE_FILE, self.settings()) is not None


def training_specs(budget: Budget, seeds: int, envs: tuple[str, ...] = ENVS) -> list[TrainSpec]:
    """The agents experiment 2 adapts: experiment 1's RILI ones."""
    return train_specs(budget, seeds, envs, methods=("rili",))


def adapt_tasks(budget: Budget, seeds: int, out: str | Path, runs: str | Path,
                envs: tuple[str, ...] = ENVS) -> list[AdaptTask]:
    """Experiment 2's adaptation runs: ``budget.adapt_runs`` per environment and method, run r adapting the agent of
    seed r mod the environment's seeds, each kept in ``out/adapt/``; the slow ones (Scratch and Resume train, Robot
    most) first."""
    agents = {(spec.env, spec.seed): str(Path(runs) / spec.name) for spec in training_specs(budget, seeds, envs)}
    tasks = [AdaptTask(env, method, r, agents[(env, r % budget.seeds_for(env, seeds))], budget.adapt_interactions,
                       str(Path(out) / "adapt" / f"{env}-{method}-r{r}"), dict(budget.transfer))
             for env in envs for method in METHODS for r in range(budget.adapt_runs)]
    return sorted(tasks, key=lambda t: (t.method == "transfer", t.env != "robot"))


def run(budget: Budget, seeds: int, ctx: Context, command: str = "", envs: tuple[str, ...] = ENVS) -> dict[str, Any]:
    """Make sure experiment 1's RILI agents exist (training any that are missing), adapt, report; ``envs``: a subset
    of :data:`ENVS` (the report covers those alone; a later run with all of them reuses every run)."""
    trained, _ = run_trainings(training_specs(budget, seeds, envs), ctx.runs, ctx.jobs, ctx.address,
                               ctx.population_size)
    tasks = adapt_tasks(budget, seeds, ctx.out, ctx.runs, envs)
    results = run_tasks(tasks, jobs=ctx.jobs, address=ctx.address)
    rows = []
    for task, result in zip(tasks, results):
        rows += [{"env": task.env, "method": task.method, "run": task.run,
                  "agent_seed": task.run % budget.seeds_for(task.env, seeds),
                  "interaction": i + 1, "reward": reward} for i, reward in enumerate(result["rewards"])]
    frame = pd.DataFrame(rows).sort_values(["env", "method", "run", "interaction"])
    write_csv(frame, ctx.out / f"{NAME}.csv")
    plot(frame, ctx.out / NAME)
    text = (f"# Experiment 2: new partner (budget `{budget.name}`, {budget.adapt_runs} runs per method, "
            f"{budget.adapt_interactions} interactions)\n\nThe RILI agents of experiment 1 "
            f"({budget.seeds_text(envs, seeds)}, {budget.train_interactions} training interactions) meet each "
            f"environment's `new` partner. RILI-Transfer options: `{budget.transfer}`.\n\n{analyse(frame)}"
            + footer(ctx, command or f"rili experiment {NAME} --budget {budget.name} --seeds {seeds}",
                     {"training": training_cpu_seconds([r["run_dir"] for r in trained]),
                      "adaptation": sum(result["seconds"] for result in results)}))
    atomic_write_text(ctx.out / "stats.md", text)
    return {"csv": ctx.out / f"{NAME}.csv", "stats": ctx.out / "stats.md"}


def within_tolerance(curve: np.ndarray, late: int, window: int = SETTLE_WINDOW,
                     tolerance: float = SETTLE_TOLERANCE) -> tuple[int | None, int | None]:
    """When the ``window``-interaction running mean of ``curve`` comes within ``tolerance`` (a fraction) of the
    mean of its last ``late`` interactions: the first interaction (1-based) where it is, and the first from which
    on it stays so. Either is None where there is none (it never comes within, or it is outside again at the
    end). Interactions before the first full window count as outside.
    """
    curve = np.asarray(curve, dtype=float)
    final = curve[-late:].mean()
    inside = np.abs(running_mean(curve, window) - final) <= tolerance * abs(final)
    return first_and_for_good(inside, window)


def converged_at(curve: np.ndarray, share: float = CONVERGE_SHARE, start: int = CONVERGE_START,
                 end: int = CONVERGE_END, window: int = SETTLE_WINDOW) -> tuple[int | None, int | None]:
    """When ``curve``'s ``window``-interaction running mean has covered ``share`` of the way from the mean of its first
    ``start`` interactions to the mean of its last ``end`` (both cut to a fifth of the curve where it is shorter than
    five times them): the first interaction (1-based) where it has, and the first from which on it stays so. Either is
    None where there is none; both are None where the curve ends where it started (no way to cover).
    """
    curve = np.asarray(curve, dtype=float)
    n = len(curve)
    start, end = min(start, max(1, n // 5)), min(end, max(1, n // 5))
    first_mean, last_mean = curve[:start].mean(), curve[-end:].mean()
    if last_mean == first_mean:
        return None, None
    covered = (running_mean(curve, window) - first_mean) / (last_mean - first_mean)
    return first_and_for_good(covered >= share, window)


def each_run_converged(runs: np.ndarray) -> str:
    """Where each run (a row of ``runs``) on its own first covers 90 % of its way (:func:`converged_at`), as "median
    (earliest-latest)"; a run that never does counts as later than every other and reads "never". The mean curve's
    point follows its slowest runs; this says where a typical run settles."""
    points = [np.inf if p is None else p for p in (converged_at(run)[0] for run in np.asarray(runs, dtype=float))]
    text = lambda p: "never" if np.isinf(p) else f"{p:g}"  # noqa: E731
    return f"{text(np.median(points))} ({text(min(points))}-{text(max(points))})"


def first_and_for_good(inside: np.ndarray, window: int) -> tuple[int | None, int | None]:
    """The first interaction (1-based) of a running mean over ``window`` where ``inside`` holds, and the first from
    which on it holds to the end (None where there is none); interactions before the first full window count as
    outside."""
    inside = inside.copy()
    inside[: min(window, len(inside)) - 1] = False
    first = int(np.argmax(inside)) + 1 if inside.any() else None
    if not inside[-1]:
        return first, None
    outside = np.flatnonzero(~inside)
    return first, int(outside[-1]) + 2 if len(outside) else 1


def _windows(n: int) -> tuple[int, int]:
    """Lengths of the early and late windows summarised: a fifth of the run each (at least 1)."""
    w = max(1, n // 5)
    return w, w


def analyse(frame: pd.DataFrame) -> str:
    """Markdown: per env and method the mean reward over the first 50 interactions, early and late (mean ± std over
    runs), when the mean curve over runs has covered 90 % of its way (:func:`converged_at`) and when it comes within
    10 % of its end (:func:`within_tolerance`), and a one-way ANOVA across
    methods on each run's late mean (runs are independent), with Welch t-tests of RILI-Transfer against
    each other method (Holm)."""
    from scipy import stats as sps

    out = []
    n = int(frame["interaction"].max())
    early, late = _windows(n)
    out.append(f"## Reward per interaction, first {early} and last {late} interactions (mean ± std over runs)\n")
    out.append(f"Of the runs' mean curve, by its {SETTLE_WINDOW}-interaction running mean: "
               f"\"{CONVERGE_SHARE:.0%} at\" is the first interaction where it has covered {CONVERGE_SHARE:.0%} of the "
               f"way from its first {CONVERGE_START} interactions' mean to its last {CONVERGE_END}'s, \"stays\" the "
               f"first from which on it stays so; \"within {SETTLE_TOLERANCE:.0%} at\" the first where it is within "
               f"{SETTLE_TOLERANCE:.0%} of its last {late} interactions' mean, and the first from which on it "
               "stays so; \"each run\" where every run on its own first has covered "
               f"{CONVERGE_SHARE:.0%} of its way: median (earliest-latest).\n")
    out.append(f"| env | method | runs | first {EARLY} | first | last | all | {CONVERGE_SHARE:.0%} at | stays | "
               f"each run | within {SETTLE_TOLERANCE:.0%} at | stays from |")
    out.append("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    anovas, tests = {}, []
    for env in [e for e in ENVS if e in set(frame["env"])]:
        sub = frame[frame["env"] == env]
        late_means = {}
        for method in [m for m in METHODS if m in set(sub["method"])]:
            runs = sub[sub["method"] == method].pivot(index="run", columns="interaction", values="reward").to_numpy()
            first, last, whole = runs[:, :early].mean(1), runs[:, -late:].mean(1), runs.mean(1)
            late_means[method] = last
            fmt = lambda v: f"{v.mean():.1f} ± {v.std(ddof=1) if len(v) > 1 else 0.0:.1f}"  # noqa: E731
            reached, stays = (("never" if i is None else i) for i in within_tolerance(runs.mean(0), late))
            converged, kept = (("never" if i is None else i) for i in converged_at(runs.mean(0)))
            out.append(f"| {env} | {LABELS[method]} | {len(runs)} | {fmt(runs[:, :EARLY].mean(1))} | {fmt(first)} "
                       f"| {fmt(last)} | {fmt(whole)} | {converged} | {kept} | {each_run_converged(runs)} | {reached} "
                       f"| {stays} |")
        if len(late_means) >= 2 and min(len(v) for v in late_means.values()) >= 2:
            per_run = pd.DataFrame([{"method": m, "reward": v} for m, vals in late_means.items() for v in vals])
            anovas[f"{env}: last {late}, subjects = runs"] = stats.oneway_anova(per_run, "reward", "method")
            if "transfer" in late_means:
                pvals, rows = [], []
                for other in [m for m in late_means if m != "transfer"]:
                    with warnings.catch_warnings():  # identical runs: scipy warns, nan is the answer
                        warnings.simplefilter("ignore", RuntimeWarning)
                        t, p = sps.ttest_ind(late_means["transfer"], late_means[other], equal_var=False)
                    rows.append((env, other, float(t), float(p)))
                    pvals.append(float(p) if np.isfinite(p) else 1.0)
                for row, adj in zip(rows, stats.holm(pvals)):
                    tests.append((*row, adj))
    out.append("")
    if anovas:
        out.append("## One-way ANOVA across methods on each run's late mean\n")
        out.append(stats.anova_markdown(anovas) + "\n")
    if tests:
        out.append("## RILI-Transfer against each other method (Welch t-test on late means, Holm per env)\n")
        out.append("| env | vs | t | p | p (Holm) |")
        out.append("|---|---|---:|---:|---:|")
        for env, other, t, p, adj in tests:
            out.append(f"| {env} | {LABELS[other]} | {t:.2f} | {stats.format_p(p)} | {stats.format_p(adj)} |")
        out.append("")
    return "\n".join(out)


def plot(frame: pd.DataFrame, stem: str | Path, window: int | None = None) -> list[Path]:
    """Reward against interaction: mean over runs (running mean over ``window``) and a ±1 std band."""
    plt = pyplot()
    envs = [e for e in ENVS if e in set(frame["env"])]
    n = int(frame["interaction"].max())
    window = window or max(1, n // 25)
    fig, axes = plt.subplots(1, len(envs), figsize=(4.6 * len(envs), 3.6), dpi=120, squeeze=False)
    for ax, env in zip(axes[0], envs):
        sub = frame[frame["env"] == env]
        for j, method in enumerate([m for m in METHODS if m in set(sub["method"])]):
            runs = sub[sub["method"] == method].pivot(index="run", columns="interaction", values="reward")
            smooth = np.array([running_mean(r, window) for r in runs.to_numpy(dtype=float)])
            mean, std = smooth.mean(0), smooth.std(0)
            x = runs.columns.to_numpy()
            ax.plot(x, mean, color=f"C{j}", lw=1.6, label=LABELS[method])
            ax.fill_between(x, mean - std, mean + std, color=f"C{j}", alpha=0.2, lw=0)
        ax.set_title(f"{env.capitalize()}, new partner")
        ax.set_xlabel("interaction with the new partner")
        ax.set_ylabel(f"reward (running mean over {window})")
        ax.grid(alpha=0.3)
    axes[0][0].legend(frameon=False, fontsize=8)
    fig.tight_layout()
    paths = save_figure(fig, stem)
    plt.close(fig)
    return paths


def analyse_csv(path: str | Path) -> str:
    """:func:`analyse` on a ``new-partner.csv``."""
    return analyse(pd.read_csv(path))
