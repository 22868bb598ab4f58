"""Where the pretrained models shipped in the package lie: ``pretrained:NAME`` to a folder.

This module imports nothing of :mod:`rili.agents`, so that the agents can resolve
``pretrained:NAME`` (``Agent.load("pretrained:circle")``) without importing :mod:`rili.pretrained`,
which makes and ships the models and imports the agents: the dependency runs one way only.
"""

from __future__ import annotations

import os
from pathlib import Path

PREFIX = "pretrained:"
MODELS_DIR = Path(__file__).resolve().parent / "models"
# name -> folder under rili/models (the Tower models are the app's, one folder per algorithm).
MODELS = {"circle": "circle", "driving": "driving", "robot": "robot", "tower": "tower/rili",
          "tower-sili": "tower/sili"}


def models_folder(directory: str | os.PathLike | None = None) -> Path:
    """``directory``, or the package's own models folder (:data:`MODELS_DIR`, read at call time)."""
    return Path(directory) if directory is not None else MODELS_DIR


def available(directory: str | os.PathLike | None = None) -> list[str]:
    """The pretrained models this installation (or the models folder ``directory``) holds."""
    root = models_folder(directory)
    return [name for name, folder in MODELS.items() if (root / folder / "checkpoint.pt").exists()]


def resolve(path: str | os.PathLike) -> Path:
    """``path`` itself, or for ``pretrained:NAME`` the shipped model's folder (ValueError naming the
    available ones for an unknown NAME)."""
    text = str(path)
    if not text.startswith(PREFIX):
        return Path(path)
    name = text[len(PREFIX):]
    if name not in available():
        raise ValueError(f"no pretrained model {name!r}; available: {', '.join(available()) or 'none'}")
    return models_folder() / MODELS[name]


__all__ = ["MODELS", "MODELS_DIR", "PREFIX", "available", "models_folder", "resolve"]
