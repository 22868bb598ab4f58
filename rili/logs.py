"""Per-interaction training logs: a CSV file and TensorBoard events in a run directory."""

from __future__ import annotations

import csv
import os
from pathlib import Path
from typing import Any

from rili.io import atomic_write_text

COLUMNS = ["interaction", "partner", "cost", "seconds", "decoder_loss", "critic_loss", "actor_loss", "alpha",
           "latent_r2"]


class RunLog:
    """Appends one row per interaction to ``progress.csv`` and to TensorBoard (``tb/``).

    ``resume_at``: the interaction count of the checkpoint being resumed; rows written after
    it (by the run that was killed) are dropped, since the resumed run writes them again.
    """

    def __init__(self, directory: str | os.PathLike, resume_at: int = 0, tensorboard: bool = True) -> None:
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        self.path = self.directory / "progress.csv"
        self._truncate(resume_at)
        new = not self.path.exists()
        self._file = open(self.path, "a", newline="")
        self._csv = csv.DictWriter(self._file, fieldnames=COLUMNS, extrasaction="ignore")
        if new:  # on disk at once: a run killed before its first flush still leaves a log with its columns
            self._csv.writeheader()
            self._file.flush()
        self._tb = None
        if tensorboard:
            from torch.utils.tensorboard import SummaryWriter

            self._tb = SummaryWriter(str(self.directory / "tb"), purge_step=resume_at + 1 if resume_at else None)

    def _truncate(self, resume_at: int) -> None:
        if not self.path.exists():
            return
        with open(self.path, newline="") as f:
            reader = csv.DictReader(f)
            rows = list(reader)
            columns = reader.fieldnames  # None for an empty file: a run killed before its first flush wrote nothing
        keep = [r for r in rows if r.get("interaction", "").isdigit() and int(r["interaction"]) <= resume_at]
        if len(keep) == len(rows) and columns == COLUMNS:
            return  # (a log from an older version, with fewer columns, is rewritten with these)
        lines = [",".join(COLUMNS)] + [",".join(str(r.get(c, "")) for c in COLUMNS) for r in keep]
        atomic_write_text(self.path, "\n".join(lines) + "\n")

    def write(self, row: dict[str, Any]) -> None:
        self._csv.writerow(row)
        if self._tb is not None:
            step = int(row["interaction"])
            for key, value in row.items():
                if key not in ("interaction", "partner") and isinstance(value, (int, float)):
                    self._tb.add_scalar(f"train/{key}", value, step)
            if "latent_r2" in row:
                self._tb.add_scalar("diagnostics/latent_r2", row["latent_r2"], step)

    def flush(self) -> None:
        self._file.flush()
        os.fsync(self._file.fileno())
        if self._tb is not None:
            self._tb.flush()

    def close(self) -> None:
        self.flush()
        self._file.close()
        if self._tb is not None:
            self._tb.close()


def elapsed_seconds(directory: str | os.PathLike) -> dict[int, float]:
    """Training wall time up to each interaction of the run in ``directory``, summed from ``progress.csv``'s
    per-interaction seconds (a resumed run's log keeps exactly the rows of the interactions kept, so every session
    counts once); empty for a run without a log or one killed before its first row was written."""
    path = Path(directory) / "progress.csv"
    if not path.exists():
        return {}
    elapsed, total = {}, 0.0
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            if row.get("interaction", "").isdigit() and row.get("seconds") not in (None, ""):
                total += float(row["seconds"])
                elapsed[int(row["interaction"])] = total
    return elapsed
