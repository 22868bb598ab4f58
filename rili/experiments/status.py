"""How far an experiment has got, read from its folders; nothing is run (``rili experiment NAME --status``).

An experiment at the ``standard`` or ``paper`` budget spans many hours and is rerun until it is done (each rerun
continues every training from its last checkpoint). This says, per training (one environment, algorithm and recipe,
all its seeds), how many of its interactions are logged, how many seeds have finished and been evaluated, and for
experiment 2 how many adaptation runs are done.
"""

from __future__ import annotations

import collections
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

from rili.experiments.runs import TrainSpec, is_evaluated, training_cpu_seconds
from rili.runs import is_trained


@dataclass(frozen=True)
class TrainingStatus:
    """One training's seeds, as found in the runs folder.

    Attributes:
        name: ``env algorithm recipe``.
        seeds: its seeds.
        interactions: the interactions it trains, per seed.
        logged: interactions logged so far, all seeds together (``progress.csv``; a killed run redoes those after
            its last checkpoint).
        trained: seeds whose training is finished.
        evaluated: seeds evaluated after training (None: a training without that evaluation, as the learning
            curves', which evaluate along the way).
        cpu_seconds: what its logged interactions took on one thread each (:func:`training_cpu_seconds`).
        problem: why the runs folder does not hold this training (another one in its directory), or None.
    """

    name: str
    seeds: int
    interactions: int
    logged: int
    trained: int
    evaluated: int | None
    cpu_seconds: float = 0.0
    problem: str | None = None


def logged_interactions(run_dir: str | os.PathLike) -> int:
    """The last interaction in ``run_dir/progress.csv`` (0: none)."""
    path = Path(run_dir) / "progress.csv"
    if not path.exists():
        return 0
    with open(path) as f:
        last = collections.deque((line for line in f if line.strip()), maxlen=1)
    first = last[0].split(",", 1)[0] if last else ""
    return int(first) if first.isdigit() else 0


def training_status(specs: Sequence[TrainSpec], runs_dir: str | os.PathLike) -> list[TrainingStatus]:
    """``specs`` grouped by training (every seed of one environment, algorithm and recipe), in order, each with what
    ``runs_dir`` holds of it."""
    groups: dict[str, list[TrainSpec]] = {}
    for spec in specs:
        groups.setdefault(f"{spec.env} {spec.algorithm} {spec.config.get('recipe', 'default')}", []).append(spec)
    out = []
    for name, members in groups.items():
        logged = trained = evaluated = 0
        problem = None
        for spec in members:
            run_dir = Path(runs_dir) / spec.name
            try:
                done = is_trained(spec, run_dir)
            except ValueError as error:  # the directory holds another training
                problem, done = str(error), False
            logged += min(logged_interactions(run_dir), spec.interactions)
            trained += done
            evaluated += done and bool(spec.eval_partners) and is_evaluated(spec, run_dir)
        cpu = training_cpu_seconds([Path(runs_dir) / spec.name for spec in members])
        out.append(TrainingStatus(name, len(members), members[0].interactions, logged, trained,
                                  evaluated if members[0].eval_partners else None, cpu, problem))
    return out


def status_text(title: str, trainings: Sequence[TrainingStatus], runs_dir: str | os.PathLike,
                adaptations: tuple[int, int] | None = None) -> str:
    """Plain text: a line per training, the totals, and ``adaptations`` (done, all) where given."""
    lines = [f"{title}; trainings in {runs_dir}"]
    width = max((len(t.name) for t in trainings), default=0)
    for t in trainings:
        evaluated = "" if t.evaluated is None else f", {t.evaluated} evaluated"
        line = (f"  {t.name:<{width}}  {t.seeds:>2} seed(s)  {t.logged:>7,} of {t.seeds * t.interactions:>7,} "
                f"interactions  {t.trained} trained{evaluated}  {t.cpu_seconds / 3600:.1f} CPU h")
        lines.append(line + (f"  ({t.problem})" if t.problem else ""))
    total = sum(t.seeds * t.interactions for t in trainings)
    logged = sum(t.logged for t in trainings)
    finished = sum(t.trained for t in trainings)
    seeds = sum(t.seeds for t in trainings)
    lines.append(f"  all: {logged:,} of {total:,} training interactions ({logged / max(total, 1):.0%}), "
                 f"{finished} of {seeds} trainings finished, {sum(t.cpu_seconds for t in trainings) / 3600:.1f} "
                 "CPU h so far")
    if adaptations is not None:
        lines.append(f"  adaptation runs: {adaptations[0]} of {adaptations[1]} done")
    return "\n".join(lines)
