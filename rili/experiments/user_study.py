"""The paper's user study, in simulation: a robot passes blocks, simulated people build towers.

The robot is trained (SILI and RILI) on Tower's four default simulated dynamics — bottom-up,
top-down, middle-out-a and middle-out-b — with partner switching (probability 0.01). Then
18 simulated participants (``study_per_group`` in each of three groups) each meet it for 35
interactions in both conditions:

- ``transfer`` — RILI-Transfer (:class:`rili.agents.transfer.Transfer`) from the RILI agent;
- ``sili`` — the SILI agent keeps learning as it trained (acting by sampling its policy and
  updating after each interaction, its training buffer kept), as the app's ``sili``
  condition does.

Groups (the paper's instructions): ``top-down`` and ``middle-out`` (trained dynamics; we
use ``middle-out-a``, the two closest blocks in the middle, lower middle first) and
``ends-in`` (never seen in training). The participants are noisy: blocks closer together
than Tower's ``closeness`` (a tenth of the table) are taken in random order, and participant
k slips from their rule with a probability of their own, drawn uniformly in [0, ``max_slip``]
(default 0.05): on a slip they build that one tower by a random other fill order.

Outputs: ``user-study.csv``, rows made by the app's own :func:`rili.app.store.export_row` (so
in the columns and number formats of ``rili app export``; ``mode`` is ``simulated``),
``user-study.png``/``.pdf`` (reward per interaction per group, SEM error bars) and ``stats.md``
(:func:`analyse`), which reads that CSV back exactly as it reads an app export.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import pandas as pd

from rili.app.store import EXPORT_COLUMNS, export_row
from rili.app.store import write_csv as write_export_csv
from rili.envs.tower import BLOCK_NAMES, DEFAULT_CLOSENESS, DEFAULT_TARGET, FILL_ORDERS, TowerEnv
from rili.experiments import stats
from rili.experiments.budgets import Budget
from rili.experiments.common import Context, footer, pyplot, save_figure
from rili.experiments.runs import TrainSpec, run_tasks, run_trainings, training_cpu_seconds
from rili.io import atomic_write_text, reuse_or_compute

NAME = "user-study"
GROUPS: dict[str, tuple[int, ...]] = {
    "top-down": FILL_ORDERS["top-down"],
    "middle-out": FILL_ORDERS["middle-out-a"],
    "ends-in": FILL_ORDERS["ends-in"],
}
CONDITIONS = ("sili", "transfer")
LABELS = {"sili": "SILI", "transfer": "RILI-Transfer", "rili": "RILI"}
BASE_ALGORITHM = {"sili": "sili", "transfer": "rili"}
TRAINED_PARTNERS = ("bottom-up", "top-down", "middle-out-a", "middle-out-b")
MAX_SLIP = 0.05
SWITCH_PROB = 0.01
LAST = 5  # the paper compares the last five interactions

STUDY_COLUMNS: tuple[str, ...] = EXPORT_COLUMNS
"""The CSV columns, those of the app's export (``rili app export``); ``dynamics`` is the group."""

REQUIRED_COLUMNS = ("participant", "condition", "interaction", "reward")
"""What :func:`analyse` needs, besides the group (``dynamics`` as the app writes it, or ``group``)."""


@dataclass(frozen=True)
class SimulatedParticipant:
    """A simulated person: builds by ``fill_order``, except with probability ``slip`` per tower,
    when they build that tower by a random other fill order. Picklable (a partner rule)."""

    fill_order: tuple[int, ...]
    slip: float = 0.0

    def __call__(self, order: Any, interaction: Any, rng: np.random.Generator) -> tuple[int, ...]:
        if order is None or self.slip <= 0 or rng.random() >= self.slip:
            return tuple(self.fill_order)
        while True:
            other = tuple(int(i) for i in rng.permutation(len(self.fill_order)))
            if other != tuple(self.fill_order):
                return other


def participants(per_group: int, max_slip: float = MAX_SLIP) -> list[dict[str, Any]]:
    """``per_group`` participants in each group: ``id`` (P01, ...), ``group``, ``slip``, ``seed``."""
    out = []
    for g, group in enumerate(GROUPS):
        for j in range(per_group):
            k = g * per_group + j + 1
            slip = float(np.random.default_rng(k).uniform(0.0, max_slip))
            out.append({"id": f"P{k:02d}", "group": group, "slip": round(slip, 4), "seed": 1000 + k})
    return out


class StudyTowerEnv(TowerEnv):
    """Tower that keeps a log of every tower built: ``(distances, tower, reward)``."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.log: list[tuple[list[float], tuple[int, ...], float]] = []

    def advance(self, action: np.ndarray) -> tuple[np.ndarray, float]:
        obs, reward = super().advance(action)
        self.log.append(([float(a) for a in action], tuple(self._tower), float(reward)))
        return obs, reward


@dataclass(frozen=True)
class SessionTask:
    """One participant's session in one condition; its CSV rows, kept in ``out_dir/sessions``."""

    condition: str
    run_dir: str  # the trained agent the condition starts from
    person: dict[str, Any]  # from participants()
    interactions: int
    out_dir: str
    transfer_options: dict[str, Any] = field(default_factory=dict)

    def describe(self) -> str:
        return f"session {self.person['id']} {self.condition}"

    def __call__(self) -> list[dict[str, Any]]:
        from rili.agents.transfer import TransferConfig

        path = Path(self.out_dir) / "sessions" / f"{self.person['id']}-{self.condition}.json"
        # The resolved options, defaults included: a session played under other defaults is played again.
        options = TransferConfig.make(**self.transfer_options).to_dict() if self.condition == "transfer" else {}
        match = {"settings": {"condition": self.condition, "run": self.run_dir, "person": self.person,
                              "interactions": self.interactions, "options": options},
                 "format": "export_row"}  # rows as rili.app.store.export_row writes them
        return reuse_or_compute(path, match, lambda: {"rows": self.play()})["rows"]

    def play(self) -> list[dict[str, Any]]:
        """Run the session: the rows of ``rili app export``, as if the person had played in the app."""
        from rili.agents import Agent
        from rili.agents.transfer import Transfer

        person = self.person
        rule = SimulatedParticipant(GROUPS[person["group"]], person["slip"])
        env = StudyTowerEnv(partners={person["id"]: rule}, switch_prob=0.0)
        agent = Agent.load(Path(self.run_dir) / "checkpoint.pt")
        seed = int(person["seed"])
        explored: list[bool | None] = []
        if self.condition == "transfer":
            transfer = Transfer(agent, env, seed=seed, **self.transfer_options)
            for _ in range(self.interactions):
                explored.append(transfer.interact()["explored"])
        elif self.condition == "sili":
            agent.begin(env, seed)  # a new person: their own stream, no history yet, their own random streams
            agent.learn(self.interactions, progress=False)
            explored = [None] * self.interactions
        else:
            raise ValueError(f"unknown condition {self.condition!r}; accepted: {', '.join(CONDITIONS)}")
        session = f"{person['id']}-{self.condition}"
        return [export_row(participant=person["id"], condition=self.condition, dynamics=person["group"],
                           mode="simulated", session=session, interaction=i, reward=reward, tower=tower,
                           target=DEFAULT_TARGET, distances=distances, explored=was_explored)
                for i, ((distances, tower, reward), was_explored) in enumerate(zip(env.log, explored), 1)]


def train_specs(budget: Budget, seeds: int) -> list[TrainSpec]:
    """The robot's trainings: SILI and RILI on the four default Tower dynamics."""
    return [TrainSpec(env="tower", algorithm=algorithm, seed=seed, interactions=budget.train_interactions["tower"],
                      env_kwargs={"switch_prob": SWITCH_PROB}, config=dict(budget.agent),
                      checkpoint_every=budget.checkpoint_every, eval_partners=(*TRAINED_PARTNERS, "ends-in"),
                      eval_interactions=budget.eval_interactions.get("tower", 100))
            for algorithm in ("sili", "rili") for seed in range(budget.seeds_for("tower", seeds))]


def run(budget: Budget, seeds: int, ctx: Context, command: str = "", max_slip: float = MAX_SLIP) -> dict[str, Any]:
    """Train the robot, run every participant in both conditions, write CSV, figure, stats.md."""
    specs = train_specs(budget, seeds)
    seeds = budget.seeds_for("tower", seeds)
    trained, _ = run_trainings(specs, ctx.runs, ctx.jobs, ctx.address, ctx.population_size)
    run_dirs = {(r["algorithm"], r["seed"]): r["run_dir"] for r in trained}
    people = participants(budget.study_per_group, max_slip)
    tasks = [SessionTask(condition, run_dirs[(BASE_ALGORITHM[condition], k % seeds)], person,
                         budget.study_interactions, str(ctx.out), dict(budget.study_transfer))
             for k, person in enumerate(people) for condition in CONDITIONS]
    results = run_tasks(tasks, jobs=ctx.jobs, address=ctx.address)
    # Written as the app writes its export, and analysed from that file as an export is.
    write_export_csv([row for rows in results for row in rows], ctx.out / f"{NAME}.csv")
    frame = load(ctx.out / f"{NAME}.csv")
    plot(frame, ctx.out / NAME)
    training = _training_table(trained)
    text = (f"# User study in simulation (budget `{budget.name}`)\n\n"
            f"{len(people)} simulated participants ({budget.study_per_group} per group), "
            f"{budget.study_interactions} interactions in each condition; rule-slip probabilities uniform in "
            f"[0, {max_slip}], closeness noise {DEFAULT_CLOSENESS}; RILI-Transfer options "
            f"`{budget.study_transfer or 'the defaults of rili.agents.transfer.TransferConfig'}`. The robot trained "
            f"{budget.train_interactions['tower']} interactions on {', '.join(TRAINED_PARTNERS)} "
            f"({seeds} seed(s); participant k uses seed k mod {seeds}).\n\n"
            f"## The trained agents against each dynamics (cost per interaction, mean action, "
            f"{budget.eval_interactions.get('tower', 100)} interactions)\n\n"
            f"{training}\n\n{analyse(frame)}"
            + footer(ctx, command or f"rili experiment {NAME} --budget {budget.name} --seeds {seeds}",
                     {"training": training_cpu_seconds([r["run_dir"] for r in trained])}))
    atomic_write_text(ctx.out / "stats.md", text)
    return {"csv": ctx.out / f"{NAME}.csv", "stats": ctx.out / "stats.md"}


def _training_table(trained: Sequence[dict[str, Any]]) -> str:
    partners = list(trained[0]["costs"])
    lines = ["| agent | " + " | ".join(partners) + " |", "|---|" + "---:|" * len(partners)]
    for r in trained:
        lines.append(f"| {r['name']} | " + " | ".join(f"{np.mean(r['costs'][p]):.0f}" for p in partners) + " |")
    return "\n".join(lines)


# ------------------------------------------------------------------ analysis
def load(path: str | Path) -> pd.DataFrame:
    """A study CSV (simulated, or ``rili app export``) with the columns :func:`analyse` needs."""
    return normalise(pd.read_csv(path))


def normalise(frame: pd.DataFrame) -> pd.DataFrame:
    """Check the required columns; name the group column ``group`` (the app writes ``dynamics``)."""
    missing = [c for c in REQUIRED_COLUMNS if c not in frame.columns]
    if "group" not in frame.columns and "dynamics" not in frame.columns:
        missing.append("dynamics (or group)")
    if missing:
        raise ValueError(f"the study CSV lacks column(s) {', '.join(missing)}; it needs "
                         f"{', '.join(REQUIRED_COLUMNS)} and dynamics (or group)")
    frame = frame.copy()
    if "group" not in frame.columns:
        frame["group"] = frame["dynamics"]
    frame["group"] = frame["group"].fillna("").astype(str).replace("", "unspecified")
    frame["participant"] = frame["participant"].astype(str)
    frame["condition"] = frame["condition"].astype(str)
    if "mode" in frame.columns:  # play sessions of the app are not part of a study
        frame = frame[frame["mode"].astype(str) != "play"]
    return frame


def last_interactions(frame: pd.DataFrame, last: int = LAST) -> pd.DataFrame:
    """The last ``last`` interactions of every (participant, condition) session."""
    end = frame.groupby(["participant", "condition"])["interaction"].transform("max")
    return frame[frame["interaction"] > end - last]


def analyse(frame: pd.DataFrame, last: int = LAST) -> str:
    """The study's statistics as markdown, on the last ``last`` interactions of every session.

    - mean reward per group and condition;
    - if every participant met every condition: a mixed ANOVA on participant means (group
      between, condition within) and paired t-tests between conditions per group (Holm);
      otherwise (a between-subjects study, as the paper's): a two-way between-subjects ANOVA
      (condition x group) on participant means;
    - the paper's test: a one-way ANOVA across conditions on the last-five observations
      (its F(1, 88) has the degrees of freedom of this test).
    """
    frame = normalise(frame)
    tail = last_interactions(frame, last)
    means = tail.groupby(["participant", "group", "condition"], as_index=False)["reward"].mean()
    conditions = [c for c in ("sili", "rili", "transfer") if c in set(means["condition"])]
    conditions += sorted(set(means["condition"]) - set(conditions))
    groups = [g for g in GROUPS if g in set(means["group"])] + sorted(set(means["group"]) - set(GROUPS))
    label = lambda c: LABELS.get(c, c)  # noqa: E731
    out = [f"## Reward over the last {last} interactions (mean ± SEM over participants)\n"]
    out.append("| group | " + " | ".join(label(c) for c in conditions) + " |")
    out.append("|---|" + "---:|" * len(conditions))
    for group in groups + ["all"]:
        cells = []
        for c in conditions:
            v = means[(means["condition"] == c) & ((means["group"] == group) | (group == "all"))]["reward"]
            cells.append(f"{v.mean():.1f} ± {v.std(ddof=1) / math.sqrt(len(v)):.1f} (n={len(v)})" if len(v) > 1
                         else (f"{v.mean():.1f} (n={len(v)})" if len(v) else "—"))
        out.append(f"| {group} | " + " | ".join(cells) + " |")
    out.append("")
    anovas: dict[str, stats.AnovaResult] = {}
    per_person = means.groupby("participant")["condition"].nunique()
    within = len(conditions) >= 2 and bool((per_person == len(conditions)).all())
    if within and len(groups) >= 2:
        anovas[f"mixed, participant means of the last {last}"] = stats.mixed_anova(
            means, "reward", "participant", "condition", "group")
    elif within and len(conditions) >= 2:
        anovas[f"repeated measures, participant means of the last {last}"] = stats.rm_anova(
            means, "reward", "participant", "condition")
    elif len(conditions) >= 2:
        anovas[f"two-way between subjects, participant means of the last {last}"] = _between_two_way(means)
    if len(conditions) >= 2:
        anovas[f"one-way on the last-{last} observations (the paper's df)"] = stats.oneway_anova(
            tail, "reward", "condition")
    if anovas:
        out.append("## ANOVA\n")
        out.append(stats.anova_markdown(anovas) + "\n")
    spacing = _spacing(tail, conditions)
    if spacing:
        out.append(spacing)
    if within and len(conditions) == 2:
        out.append(f"## {label(conditions[1])} against {label(conditions[0])} per group "
                   "(paired t-test on participant means, Holm across groups)\n")
        rows = []
        for group in groups:
            sub = means[means["group"] == group]
            if sub["participant"].nunique() >= 2:
                rows.append((group, stats.pairwise_paired(sub, "reward", "participant", "condition",
                                                          order=conditions)[0]))
        for (group, c), adj in zip(rows, stats.holm([c.p for _, c in rows])):
            c.p_holm = adj
        out.append("| group | " + " | ".join(f"mean {label(c)}" for c in conditions) + " | t | df | p | p (Holm) |")
        out.append("|---|---:|---:|---:|---:|---:|---:|")
        for group, c in rows:
            out.append(f"| {group} | {c.mean_a:.1f} | {c.mean_b:.1f} | {c.t:.2f} | {c.df} | {stats.format_p(c.p)} | "
                       f"{stats.format_p(c.p_holm)} |")
        out.append("")
    return "\n".join(out)


def _spacing(tail: pd.DataFrame, conditions: Sequence[str], closeness: float = DEFAULT_CLOSENESS) -> str:
    """How far apart the robot put the blocks (the paper: SILI put them at similar distances).

    Per condition over the given interactions: the mean smallest gap between two blocks'
    distances, and the share of arrangements with a gap under ``closeness`` (Tower's default),
    where a simulated person picks at random. Empty if the CSV has no distance columns.
    """
    columns = [f"distance_{name}" for name in BLOCK_NAMES]
    if not set(columns) <= set(tail.columns):
        return ""
    d = np.sort(tail[columns].to_numpy(dtype=float), axis=1)
    gap = np.diff(d, axis=1).min(axis=1)
    lines = ["## How the robot spaced the blocks (same interactions)\n",
             f"| condition | mean smallest gap | arrangements with a gap < {closeness} |", "|---|---:|---:|"]
    for c in conditions:
        mask = (tail["condition"] == c).to_numpy()
        if mask.any():
            lines.append(f"| {LABELS.get(c, c)} | {gap[mask].mean():.3f} | {np.mean(gap[mask] < closeness):.0%} |")
    return "\n".join(lines) + "\n"


def _between_two_way(means: pd.DataFrame) -> stats.AnovaResult:
    """Two-way between-subjects ANOVA (type II) of participant means: condition x group."""
    import statsmodels.api as sm
    from statsmodels.formula.api import ols

    groups = means["group"].nunique()
    formula = "reward ~ C(condition) * C(group)" if groups >= 2 else "reward ~ C(condition)"
    table = sm.stats.anova_lm(ols(formula, data=means).fit(), typ=2)
    ss_error, df_error = float(table.loc["Residual", "sum_sq"]), float(table.loc["Residual", "df"])
    effects = []
    for term in table.index.drop("Residual"):
        name = term.replace("C(", "").replace(")", "")
        effects.append(stats.f_test(name, float(table.loc[term, "sum_sq"]), float(table.loc[term, "df"]),
                                     ss_error, df_error))
    return stats.AnovaResult("two-way between subjects (type II)", effects, len(means),
                             sorted(means["condition"].unique()), engine="statsmodels anova_lm")


def analyse_csv(path: str | Path, last: int = LAST) -> str:
    """:func:`analyse` on a study CSV (simulated or exported by the app)."""
    return analyse(load(path), last)


# -------------------------------------------------------------------- figure
def plot(frame: pd.DataFrame, stem: str | Path) -> list[Path]:
    """Reward per interaction, one panel per group, a line per condition; SEM error bars over participants."""
    plt = pyplot()
    frame = normalise(frame)
    groups = [g for g in GROUPS if g in set(frame["group"])] + sorted(set(frame["group"]) - set(GROUPS))
    conditions = [c for c in ("sili", "rili", "transfer") if c in set(frame["condition"])]
    fig, axes = plt.subplots(1, len(groups), figsize=(4.4 * len(groups), 3.4), dpi=120, squeeze=False, sharey=True)
    for ax, group in zip(axes[0], groups):
        sub = frame[frame["group"] == group]
        for j, condition in enumerate(conditions):
            per = sub[sub["condition"] == condition].groupby("interaction")["reward"]
            mean, sem = per.mean(), per.sem().fillna(0.0)
            ax.errorbar(mean.index, mean.to_numpy(), yerr=sem.to_numpy(), color=f"C{j + 3}", lw=1.4, capsize=2,
                        elinewidth=0.8, label=LABELS.get(condition, condition))
        trained = "trained dynamics" if group in ("top-down", "middle-out") else "new dynamics"
        ax.set_title(f"{group} ({trained})")
        ax.set_xlabel("interaction")
        ax.set_ylim(-820, 20)
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("reward (0 = the robot's tower)")
    axes[0][0].legend(frameon=False, fontsize=8, loc="lower right")
    fig.tight_layout()
    paths = save_figure(fig, stem)
    plt.close(fig)
    return paths
