"""Figures: training curves from ``progress.csv`` files (more plots live with the experiments)."""

from __future__ import annotations

import csv
import os
from pathlib import Path
from typing import Mapping

import numpy as np

from rili.io import atomic_write


def read_costs(progress_csv: str | os.PathLike) -> np.ndarray:
    """The per-interaction cost column of a run's ``progress.csv``."""
    with open(progress_csv, newline="") as f:
        return np.array([float(row["cost"]) for row in csv.DictReader(f)])


def running_mean(x: np.ndarray, window: int) -> np.ndarray:
    window = max(1, min(window, len(x)))
    kernel = np.ones(window) / window
    head = np.cumsum(x[: window - 1]) / np.arange(1, window)  # shorter windows at the start
    return np.concatenate([head, np.convolve(x, kernel, mode="valid")])


def plot_training(curves: Mapping[str, np.ndarray], out: str | os.PathLike, title: str = "",
                  window: int = 50, reference: Mapping[str, float] | None = None,
                  xlabel: str = "interaction", ylabel: str = "cost per interaction") -> Path:
    """A value per interaction (faint) and its running mean over ``window`` for each named curve;
    PNG (and PDF beside it), written atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 3.8), dpi=120)
    for name, costs in curves.items():
        costs = np.asarray(costs, dtype=float)
        ax.plot(np.arange(1, len(costs) + 1), costs, alpha=0.15, lw=0.6)
        ax.plot(np.arange(1, len(costs) + 1), running_mean(costs, window), lw=1.8, label=name,
                color=ax.lines[-1].get_color())
    for name, value in (reference or {}).items():
        ax.axhline(value, ls="--", lw=1, color="gray")
        ax.annotate(name, (0, value), xytext=(4, 3), textcoords="offset points", fontsize=8, color="gray")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if title:
        ax.set_title(title)
    ax.legend(frameon=False)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    out = Path(out)
    fmt = out.suffix.lstrip(".") or "png"
    atomic_write(out, lambda f: fig.savefig(f, format=fmt))
    if fmt == "png":
        atomic_write(out.with_suffix(".pdf"), lambda f: fig.savefig(f, format="pdf"))
    plt.close(fig)
    return out
