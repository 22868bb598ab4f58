"""The statistics of the paper's experiments: repeated-measures and mixed ANOVAs, post-hoc tests.

All functions take tidy data (one row per observation, as a ``pandas.DataFrame``) and return
plain dataclasses that :func:`anova_markdown` and :func:`posthoc_markdown` turn into tables.

- :func:`rm_anova` — one-way repeated-measures ANOVA (sphericity assumed, as in the paper).
  Sums of squares are computed in closed form; the F test is checked against statsmodels'
  ``AnovaRM`` whenever the data are small enough for its dense design matrix.
- :func:`oneway_anova` — one-way between-subjects ANOVA. The paper's degrees of freedom
  (e.g. ``F(4, 49995)`` for Circle) are those of this test on evaluation interactions
  (N - k), so we report it beside the repeated-measures one.
- :func:`mixed_anova` — one between factor (the user study's group) and one within factor
  (the robot's algorithm).
- :func:`pairwise_paired` — paired t-tests between every pair of levels, Holm-corrected.

Effect sizes are partial eta squared, ``SS_effect / (SS_effect + SS_error)``.
"""

from __future__ import annotations

import itertools
import math
import warnings
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np
import pandas as pd
from scipy import stats

ANOVARM_MAX_SUBJECTS = 1500
"""Above this many subjects AnovaRM's dense design matrix is too large; the closed form alone is used."""


@dataclass
class AnovaEffect:
    """One F test of an ANOVA table."""

    effect: str
    F: float
    df1: float
    df2: float
    p: float
    partial_eta_sq: float
    ss_effect: float
    ss_error: float


@dataclass
class AnovaResult:
    """An ANOVA: its effects, the design it was run on and how."""

    design: str
    effects: list[AnovaEffect]
    n_subjects: int
    levels: list[str]
    engine: str = "closed form"
    notes: list[str] = field(default_factory=list)

    def effect(self, name: str) -> AnovaEffect:
        for e in self.effects:
            if e.effect == name:
                return e
        raise KeyError(f"no effect {name!r}; have {', '.join(e.effect for e in self.effects)}")


@dataclass
class Comparison:
    """A paired t-test between two levels, with its Holm-adjusted p."""

    a: str
    b: str
    mean_a: float
    mean_b: float
    t: float
    df: int
    p: float
    p_holm: float
    cohens_dz: float


def f_test(name: str, ss_effect: float, df1: float, ss_error: float, df2: float) -> AnovaEffect:
    ms_error = ss_error / df2 if df2 > 0 else float("nan")
    if df2 > 0 and ms_error > 0:
        F = (ss_effect / df1) / ms_error
        p = float(stats.f.sf(F, df1, df2))
    elif df2 > 0 and ss_effect > 0:  # no error variance at all: a perfect effect
        F, p = float("inf"), 0.0
    else:
        F, p = float("nan"), float("nan")
    total = ss_effect + ss_error
    eta = ss_effect / total if total > 0 else float("nan")
    return AnovaEffect(name, float(F), float(df1), float(df2), p, float(eta), float(ss_effect), float(ss_error))


def _wide(data: pd.DataFrame, dv: str, subject: str, within: str) -> pd.DataFrame:
    """subjects x levels; raises ValueError if a subject misses a level or has two values for one."""
    counts = data.groupby([subject, within]).size()
    if (counts > 1).any():
        raise ValueError(f"each {subject} must have one {dv} per {within}; aggregate first "
                         f"(e.g. {counts[counts > 1].index[0]} has {int(counts.max())})")
    wide = data.pivot(index=subject, columns=within, values=dv)
    if wide.isna().any().any():
        missing = wide[wide.isna().any(axis=1)].index[0]
        raise ValueError(f"unbalanced data: {subject} {missing!r} lacks some {within} level(s); "
                         "a repeated-measures ANOVA needs every subject in every condition")
    return wide


def rm_anova(data: pd.DataFrame, dv: str, subject: str, within: str,
             check_with_statsmodels: bool = True) -> AnovaResult:
    """One-way repeated-measures ANOVA of ``dv`` over the levels of ``within`` (sphericity assumed).

    ``data`` has one row per subject and level. With n subjects and k levels:
    ``SS_cond = n * sum_j (mean_j - M)^2``, ``SS_subj = k * sum_i (mean_i - M)^2``,
    ``SS_error = SS_total - SS_cond - SS_subj``; ``F = (SS_cond/(k-1)) / (SS_error/((k-1)(n-1)))``.
    """
    wide = _wide(data, dv, subject, within)
    y = wide.to_numpy(dtype=float)
    n, k = y.shape
    if n < 2 or k < 2:
        raise ValueError(f"a repeated-measures ANOVA needs >= 2 subjects and >= 2 levels, got {n} and {k}")
    grand = y.mean()
    ss_total = float(((y - grand) ** 2).sum())
    ss_cond = float(n * ((y.mean(axis=0) - grand) ** 2).sum())
    ss_subj = float(k * ((y.mean(axis=1) - grand) ** 2).sum())
    ss_error = max(0.0, ss_total - ss_cond - ss_subj)
    effect = f_test(within, ss_cond, k - 1, ss_error, (k - 1) * (n - 1))
    result = AnovaResult(f"one-way repeated measures ({n} subjects x {k} levels of {within})", [effect], n,
                         [str(c) for c in wide.columns])
    if check_with_statsmodels and n <= ANOVARM_MAX_SUBJECTS and ss_error > 0:
        from statsmodels.stats.anova import AnovaRM

        table = AnovaRM(data[[dv, subject, within]], depvar=dv, subject=subject, within=[within]).fit().anova_table
        F_sm = float(table["F Value"].iloc[0])
        if not math.isclose(F_sm, effect.F, rel_tol=1e-6, abs_tol=1e-9):
            raise AssertionError(f"closed-form F {effect.F} disagrees with statsmodels AnovaRM {F_sm}")
        result.engine = "statsmodels AnovaRM (closed form agrees)"
    return result


def oneway_anova(data: pd.DataFrame, dv: str, between: str) -> AnovaResult:
    """One-way between-subjects ANOVA of ``dv`` over the levels of ``between``: ``F(k-1, N-k)``."""
    groups = [g[dv].to_numpy(dtype=float) for _, g in data.groupby(between, sort=True)]
    levels = [str(name) for name, _ in data.groupby(between, sort=True)]
    if len(groups) < 2:
        raise ValueError(f"need >= 2 levels of {between}, got {len(groups)}")
    y = np.concatenate(groups)
    grand = y.mean()
    ss_between = float(sum(len(g) * (g.mean() - grand) ** 2 for g in groups))
    ss_within = float(sum(((g - g.mean()) ** 2).sum() for g in groups))
    effect = f_test(between, ss_between, len(groups) - 1, ss_within, len(y) - len(groups))
    return AnovaResult(f"one-way between subjects ({len(y)} observations, {len(groups)} levels of {between})",
                       [effect], len(y), levels)


def mixed_anova(data: pd.DataFrame, dv: str, subject: str, within: str, between: str) -> AnovaResult:
    """Mixed ANOVA: ``between`` varies across subjects, ``within`` within each subject.

    ``data`` has one row per subject and ``within`` level (aggregate repeated trials first).
    Effects: ``between`` (tested against subjects within groups), ``within`` and
    ``between:within`` (tested against the within-subject error). Groups may differ in size
    (means are then weighted by group size).
    """
    wide = _wide(data, dv, subject, within)
    group_of = data.groupby(subject)[between].agg(lambda s: s.iloc[0])
    if (data.groupby(subject)[between].nunique() > 1).any():
        raise ValueError(f"each {subject} must belong to one {between}")
    y = wide.to_numpy(dtype=float)
    groups = group_of.loc[wide.index].to_numpy()
    n, c = y.shape
    names = sorted(set(groups), key=str)
    g = len(names)
    if g < 2 or c < 2:
        raise ValueError(f"a mixed ANOVA needs >= 2 groups and >= 2 within levels, got {g} and {c}")
    grand = y.mean()
    ss_total = float(((y - grand) ** 2).sum())
    ss_subjects = float(c * ((y.mean(axis=1) - grand) ** 2).sum())
    ss_group = 0.0
    ss_cells = 0.0
    for name in names:
        rows = y[groups == name]
        ss_group += c * len(rows) * (rows.mean() - grand) ** 2
        ss_cells += len(rows) * float(((rows.mean(axis=0) - grand) ** 2).sum())
    ss_within = float(n * ((y.mean(axis=0) - grand) ** 2).sum())
    ss_inter = ss_cells - ss_group - ss_within
    ss_err_between = ss_subjects - ss_group
    ss_err_within = max(0.0, ss_total - ss_subjects - ss_within - ss_inter)
    df_err_b, df_err_w = n - g, (n - g) * (c - 1)
    effects = [
        f_test(between, ss_group, g - 1, ss_err_between, df_err_b),
        f_test(within, ss_within, c - 1, ss_err_within, df_err_w),
        f_test(f"{between}:{within}", ss_inter, (g - 1) * (c - 1), ss_err_within, df_err_w),
    ]
    return AnovaResult(f"mixed ({n} subjects in {g} levels of {between}, x {c} levels of {within})",
                       effects, n, [str(column) for column in wide.columns])


def holm(pvalues: Sequence[float]) -> list[float]:
    """Holm's step-down adjustment of ``pvalues`` (family-wise error), in the input order."""
    p = np.asarray(pvalues, dtype=float)
    m = len(p)
    order = np.argsort(p)
    adjusted = np.empty(m)
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (m - rank) * p[i]))
        adjusted[i] = running
    return adjusted.tolist()


def pairwise_paired(data: pd.DataFrame, dv: str, subject: str, within: str,
                    order: Sequence[str] | None = None) -> list[Comparison]:
    """Paired t-tests between every pair of levels of ``within``, Holm-corrected across pairs."""
    wide = _wide(data, dv, subject, within)
    levels = list(order) if order is not None else list(wide.columns)
    rows = []
    for a, b in itertools.combinations(levels, 2):
        x, y = wide[a].to_numpy(dtype=float), wide[b].to_numpy(dtype=float)
        d = x - y
        sd = d.std(ddof=1)
        if sd > 1e-12 * max(1.0, float(np.abs(d).max())):
            with warnings.catch_warnings():  # nearly identical samples: scipy warns, the answer stands
                warnings.simplefilter("ignore", RuntimeWarning)
                t, p = stats.ttest_rel(x, y)
        else:
            t, p = (0.0, 1.0) if d.mean() == 0 else (math.copysign(math.inf, d.mean()), 0.0)
        rows.append(Comparison(str(a), str(b), float(x.mean()), float(y.mean()), float(t), len(d) - 1, float(p),
                               float("nan"), float(d.mean() / sd) if sd > 0 else float("nan")))
    for row, adjusted in zip(rows, holm([r.p for r in rows])):
        row.p_holm = adjusted
    return rows


# ----------------------------------------------------------------- reporting
def format_p(p: float) -> str:
    if math.isnan(p):
        return "n/a"
    return "< .001" if p < 0.001 else f"{p:.3f}"


def anova_markdown(results: dict[str, AnovaResult]) -> str:
    """A markdown table, one row per (label, effect)."""
    lines = ["| test | effect | F | df | p | partial eta^2 |", "|---|---|---:|---:|---:|---:|"]
    for label, result in results.items():
        for e in result.effects:
            lines.append(f"| {label} | {e.effect} | {e.F:.2f} | ({e.df1:g}, {e.df2:g}) | {format_p(e.p)} | "
                         f"{e.partial_eta_sq:.3f} |")
    return "\n".join(lines)


def posthoc_markdown(comparisons: list[Comparison], unit: str = "mean") -> str:
    lines = [f"| a | b | {unit} a | {unit} b | t | df | p | p (Holm) | d_z |",
             "|---|---|---:|---:|---:|---:|---:|---:|---:|"]
    for c in comparisons:
        lines.append(f"| {c.a} | {c.b} | {c.mean_a:.1f} | {c.mean_b:.1f} | {c.t:.2f} | {c.df} | {format_p(c.p)} | "
                     f"{format_p(c.p_holm)} | {c.cohens_dz:.2f} |")
    return "\n".join(lines)
