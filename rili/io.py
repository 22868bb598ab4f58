"""Writing files atomically: a crash or a kill mid-write never leaves a half-written file."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any, Callable


def atomic_write(path: str | os.PathLike, write: Callable[[Any], None], mode: str = "wb") -> Path:
    """Call ``write(file)`` on a temporary file beside ``path``, then rename it over ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, mode) as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes files private; give them the usual mode
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_torch_save(obj: Any, path: str | os.PathLike) -> Path:
    import torch

    return atomic_write(path, lambda f: torch.save(obj, f))


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    return atomic_write(path, lambda f: f.write(text), mode="w")


def atomic_write_json(path: str | os.PathLike, obj: Any) -> Path:
    return atomic_write_text(path, json.dumps(obj, indent=2, default=str) + "\n")


# ------------------------------------------------------ results kept on disk
def plain(obj: Any) -> Any:
    """``obj`` as it reads back from JSON (tuples become lists), so that settings compare equal."""
    return json.loads(json.dumps(obj, default=str))


def read_if_matching(path: str | os.PathLike, match: dict[str, Any]) -> dict[str, Any] | None:
    """The JSON object stored at ``path`` if it holds every entry of ``match`` with equal values, else None."""
    path = Path(path)
    if not path.exists():
        return None
    stored = json.loads(path.read_text())
    wanted = plain(match)
    return stored if all(stored.get(key) == value for key, value in wanted.items()) else None


def reuse_or_compute(path: str | os.PathLike, match: dict[str, Any],
                     compute: Callable[[], dict[str, Any]]) -> dict[str, Any]:
    """A result kept on disk: what ``path`` holds if it was made with ``match`` (see
    :func:`read_if_matching`); otherwise ``compute()``, written atomically with ``match`` beside it.

    An experiment's finished pieces survive a kill and are skipped by a rerun, and a change of
    settings (another budget, another seed) recomputes them instead of reusing stale ones.
    """
    stored = read_if_matching(path, match)
    if stored is None:
        stored = {**plain(match), **compute()}
        atomic_write_json(path, stored)
    return stored
