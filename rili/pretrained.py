"""Pretrained agents shipped in the package: ``pretrained:NAME`` wherever a run is asked for.

``rili evaluate pretrained:circle``, ``rili render circle --model pretrained:circle`` and
``rili adapt pretrained:circle --partner new`` work on a fresh install with no training, and so
does ``Agent.load("pretrained:circle")``. Each model lives in ``rili/models/<dir>/`` as
``checkpoint.pt`` (slimmed by :func:`slim_checkpoint`) and ``run.json`` (how it was made and its
evaluation per partner); ``rili/models/README.md`` lists them.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import torch

PREFIX = "pretrained:"
MODELS_DIR = Path(__file__).resolve().parent / "models"
# name -> folder under rili/models (the Tower models are the app's, one folder per algorithm).
MODELS = {"circle": "circle", "driving": "driving", "robot": "robot", "tower": "tower/rili"}
# The SAC optimisers' moment estimates are dropped from a shipped model (an agent that trains on
# starts them afresh); the encoder/decoder optimiser, which RILI-Transfer continues, keeps its own.
OPTIMISERS_DROPPED = ("actor_opt", "critic_opt", "alpha_opt")


def available() -> list[str]:
    """The pretrained models this installation holds."""
    return [name for name, folder in MODELS.items() if (MODELS_DIR / folder / "checkpoint.pt").exists()]


def resolve(path: str | os.PathLike) -> Path:
    """``path`` itself, or for ``pretrained:NAME`` the shipped model's folder (ValueError naming the
    available ones for an unknown NAME)."""
    text = str(path)
    if not text.startswith(PREFIX):
        return Path(path)
    name = text[len(PREFIX):]
    if name not in available():
        raise ValueError(f"no pretrained model {name!r}; available: {', '.join(available()) or 'none'}")
    return MODELS_DIR / MODELS[name]


def trim_buffer(state: dict[str, Any], keep: int) -> dict[str, Any]:
    """A buffer state holding only the newest ``keep`` interactions, each in its stream position.

    Interaction ``n`` (global index) lies in slot ``n % capacity``; with the new capacity
    ``keep`` it goes to ``n % keep``, and ``total`` stays, so sampling and histories behave as
    in a buffer that has been overwriting its oldest interactions all along.
    """
    total, capacity = state["total"], state["capacity"]
    n = min(total, capacity)
    if keep >= n and keep >= capacity:
        return state
    keep = max(2, min(keep, n))
    newest = torch.arange(total - keep, total)
    old_slots, new_slots = newest % capacity, newest % keep
    out = dict(state, capacity=keep)
    for name in ("obs", "next_obs", "actions", "rewards", "features", "strategies", "partners", "position"):
        tensor = state[name]
        trimmed = torch.zeros((keep, *tensor.shape[1:]), dtype=tensor.dtype)
        trimmed[new_slots] = tensor[old_slots]
        out[name] = trimmed
    return out


def slim_checkpoint(state: dict[str, Any], keep: int) -> dict[str, Any]:
    """A checkpoint state to ship: fresh SAC optimisers (no moment estimates) and only the newest
    ``keep`` interactions of the replay buffer, so that a model is a few MB."""
    from rili.agents import Agent

    state = dict(state, modules=dict(state["modules"]))
    fresh = Agent(state["env"], state["algorithm"], env_kwargs=state["env_kwargs"], **state["config"]).modules()
    for name in OPTIMISERS_DROPPED:
        state["modules"][name] = fresh[name].state_dict()
    state["buffer"] = trim_buffer(state["buffer"], keep)
    state["config"] = dict(state["config"], buffer_size=state["buffer"]["capacity"])
    return state


def ship(run_dir: str | os.PathLike, name: str, keep: int = 1000, evaluate: int = 190) -> dict[str, Any]:
    """Ship the training in ``run_dir`` as ``pretrained:NAME``: its slimmed checkpoint and a
    ``run.json`` with how it was trained and its evaluation per partner (mean action, no switching)."""
    import json

    from rili.agents import Agent
    from rili.agents.agent import read_checkpoint
    from rili.io import atomic_torch_save, atomic_write_json

    if name not in MODELS:
        raise ValueError(f"unknown pretrained model name {name!r}; accepted: {', '.join(MODELS)}")
    run_dir, out_dir = Path(run_dir), MODELS_DIR / MODELS[name]
    path = atomic_torch_save(slim_checkpoint(read_checkpoint(run_dir), keep), out_dir / "checkpoint.pt")
    agent = Agent.load(path)  # it must load as users load it
    results = agent.evaluate(interactions=evaluate)
    run = json.loads((run_dir / "run.json").read_text()) if (run_dir / "run.json").exists() else {}
    info = {"made_by": f"python -m rili.pretrained RUN {name} --keep {keep}", "run": run_dir.name, "train": run,
            "interactions_trained": agent.interactions_done, "buffer_kept": agent.buffer.capacity,
            "dropped_optimiser_moments": list(OPTIMISERS_DROPPED),
            "evaluation": {"interactions_per_partner": evaluate, "seed": 12345, "policy": "mean action, no switching",
                           "mean_cost": {p: r["mean_cost"] for p, r in results.items()}},
            "bytes": path.stat().st_size}
    atomic_write_json(out_dir / "run.json", info)
    return info


if __name__ == "__main__":
    import argparse

    parser = argparse.ArgumentParser(prog="python -m rili.pretrained",
                                     description="ship a trained run as pretrained:NAME")
    parser.add_argument("run", help="the run directory to ship")
    parser.add_argument("name", choices=list(MODELS))
    parser.add_argument("--keep", type=int, default=1000, help="replay-buffer interactions kept")
    args = parser.parse_args()
    shipped = ship(args.run, args.name, args.keep)
    print(f"pretrained:{args.name}: {shipped['bytes'] / 1e6:.1f} MB; cost {shipped['evaluation']['mean_cost']}")
