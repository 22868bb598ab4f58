"""What the three experiments share: output folders, CSV and figure writing, wall-clock notes."""

from __future__ import annotations

import io
import os
import platform
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

from rili.io import atomic_write, atomic_write_text


@dataclass
class Context:
    """Where and how an experiment runs (from the command line).

    Attributes:
        out: the experiment's folder (CSV, figure, stats.md).
        runs: where trainings live, shared between experiments (default ``out/../runs``),
            so experiment 2 and a rerun find the agents experiment 1 trained.
        jobs, address: parallelism (see :func:`rili.experiments.runs.run_tasks`).
        population_size: the most seeds of one training trained together as a population
            (None: all of them; see :func:`rili.experiments.runs.training_tasks`).
    """

    out: Path
    runs: Path
    jobs: int = 1
    address: str | None = None
    population_size: int | None = None
    started: float = field(default_factory=time.perf_counter)

    def elapsed(self) -> float:
        return time.perf_counter() - self.started


def folders(experiment: str, budget: str, out: str | os.PathLike | None = None,
            runs: str | os.PathLike | None = None) -> tuple[Path, Path]:
    """The experiment's folder and its runs folder: ``out`` defaults to ``results/<budget>/<experiment>``, ``runs`` to
    ``out/../runs``."""
    out_path = Path(out) if out is not None else Path("results") / budget / experiment
    return out_path, Path(runs) if runs is not None else out_path.parent / "runs"


def make_context(experiment: str, budget: str, out: str | os.PathLike | None = None,
                 runs: str | os.PathLike | None = None, jobs: int = 1, address: str | None = None,
                 population_size: int | None = None) -> Context:
    """Resolve the folders (:func:`folders`) and make them."""
    out_path, runs_path = folders(experiment, budget, out, runs)
    if int(jobs) != jobs or jobs < 1:  # refused before any folder is made
        raise ValueError(f"--jobs must be an integer >= 1, got {jobs}")
    for option, path in (("--out", out_path), ("--runs", runs_path)):
        if path.exists() and not path.is_dir():
            raise ValueError(f"{option} {path} is an existing file; accepted: a folder (new, or one an experiment "
                             "wrote)")
    out_path.mkdir(parents=True, exist_ok=True)
    runs_path.mkdir(parents=True, exist_ok=True)
    return Context(out_path, runs_path, int(jobs), address, population_size)


def write_csv(frame: pd.DataFrame, path: str | os.PathLike) -> Path:
    """Write ``frame`` to ``path`` atomically, without the index."""
    text = io.StringIO()
    frame.to_csv(text, index=False, lineterminator="\n")
    return atomic_write_text(path, text.getvalue())


def save_figure(fig: Any, stem: str | os.PathLike) -> list[Path]:
    """Save a matplotlib figure as ``stem.png`` and ``stem.pdf``, each atomically."""
    stem = Path(stem)
    paths = []
    for ext in ("png", "pdf"):
        paths.append(atomic_write(stem.with_suffix(f".{ext}"), lambda f, ext=ext: fig.savefig(f, format=ext)))
    return paths


def pyplot() -> Any:
    """matplotlib.pyplot on the Agg backend (no display needed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def machine() -> str:
    """A one-line description of this machine, for the record of wall times."""
    return f"{platform.node() or 'unknown host'}, {os.cpu_count()} CPUs, {platform.platform(terse=True)}"


def footer(ctx: Context, command: str, cpu_seconds: dict[str, float] | None = None) -> str:
    """The end of a stats.md: how to regenerate it, how long this invocation took and, where given, the CPU time of
    the work on disk (``{"training": s, ...}``: one thread per task, however many invocations it took)."""
    text = (f"\n## Provenance\n\n- command: `{command}`\n- wall time of this invocation: {ctx.elapsed():.0f} s "
            f"(work already on disk is skipped, so a rerun is faster)\n")
    if cpu_seconds:
        parts = ", ".join(f"{what} {seconds / 3600:.2f} h ({seconds:.0f} s)" for what, seconds in cpu_seconds.items())
        text += f"- CPU time of the results, one thread per task, every invocation that made them: {parts}\n"
    return text + f"- machine: {machine()}\n"
