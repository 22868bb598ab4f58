"""Make the pretrained Tower models that ``rili app`` ships with (``rili/models/tower``).

Usage::

    python -m rili.app.pretrain                      # train both, then ship them into rili/models/tower
    python -m rili.app.pretrain --interactions 2000 --out /tmp/tower-models   # a quick try
    python -m rili.app.pretrain --recipe paper       # how the shipped models were made (before recipes existed)

For each algorithm (RILI, which the ``transfer`` and ``rili`` conditions start from, and SILI)
this runs exactly ::

    rili train tower ALGO --interactions N --seed 0 --recipe RECIPE --set threads=1 buffer_size=N --out WORK/ALGO

— the Tower task with its four default partners (bottom-up, top-down, middle-out-a,
middle-out-b, switching with probability 0.01) under ``--recipe`` (``default`` unless told; the
shipped models predate recipes and are ``paper``'s: one update per interaction, H = 1, where
``default`` takes 10) — so a killed run continues where it stopped when the command is rerun.
Then it *ships* each run: the checkpoint without the SAC optimisers' moment estimates (an
online learner in the app starts them afresh; the encoder/decoder optimiser, which RILI-Transfer
continues, keeps its moments) and with only the last ``--keep`` interactions of the replay
buffer (the bank RILI-Transfer picks by k-means comes from these), so that the package stays a
few MB. ``OUT/ALGO/checkpoint.pt`` loads with ``rili.app.models.load_agent`` (and ``Agent.load``
with the code that shipped it); ``OUT/ALGO/bank.pt`` is
RILI-Transfer's bank (k-means run once here); ``OUT/ALGO/run.json`` records how it was made and
its evaluation against every simulated partner.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any, Sequence

import torch

from rili.agents.config import DEFAULT_RECIPE, RECIPES
from rili.app.models import BANK_FILE, DEFAULT_MODEL_DIR, load_agent, make_bank, portable_critic, save_bank
from rili.pretrained import OPTIMISERS_DROPPED, slim_checkpoint

ALGORITHMS = ("rili", "sili")


def train(algorithm: str, run_dir: Path, interactions: int, seed: int = 0, progress: bool = True,
          recipe: str = DEFAULT_RECIPE) -> None:
    """``rili train tower ALGO`` into ``run_dir`` (resumed if it holds a run already)."""
    from rili.cli import main

    if (run_dir / "checkpoint.pt").exists():
        argv = ["train", "--resume", str(run_dir), "--interactions", str(interactions)]
    else:
        argv = ["train", "tower", algorithm, "--interactions", str(interactions), "--seed", str(seed),
                "--recipe", recipe, "--set", "threads=1", f"buffer_size={interactions}", "--out", str(run_dir)]
    if not progress:
        argv.append("--no-progress")
    if main(argv) != 0:
        raise SystemExit(f"training {algorithm} failed")


def ship(run_dir: Path, out_dir: Path, keep: int, evaluate: int = 100) -> dict[str, Any]:
    """Slim the run's checkpoint into ``out_dir/checkpoint.pt`` (+ ``run.json``); returns run.json's content."""
    from rili.agents import Agent
    from rili.agents.agent import read_checkpoint
    from rili.io import atomic_torch_save, atomic_write_json

    state = slim_checkpoint(read_checkpoint(run_dir), keep)
    fresh = Agent(state["env"], state["algorithm"], env_kwargs=state["env_kwargs"], **state["config"]).modules()
    for name in ("critic", "critic_target"):
        state["modules"][name] = portable_critic(state["modules"][name], fresh["critic"].state_dict())
    path = atomic_torch_save(state, out_dir / "checkpoint.pt")
    agent = load_agent(path)  # it must load as the app loads it
    save_bank(make_bank(agent), out_dir / BANK_FILE)  # k-means once here, not in every server
    from rili.envs.tower import FILL_ORDERS

    results = agent.evaluate(partners=list(FILL_ORDERS), interactions=evaluate)
    run = json.loads((run_dir / "run.json").read_text()) if (run_dir / "run.json").exists() else {}
    info = {
        "made_by": "python -m rili.app.pretrain (see rili/app/pretrain.py)",
        "train": run,
        "interactions_trained": agent.interactions_done,
        "buffer_kept": state["buffer"]["capacity"],
        "dropped_optimiser_moments": list(OPTIMISERS_DROPPED),
        "evaluation": {"interactions_per_partner": evaluate, "policy": "mean action, no switching",
                       "mean_cost": {name: r["mean_cost"] for name, r in results.items()}},
        "bytes": path.stat().st_size,
    }
    atomic_write_json(out_dir / "run.json", info)
    return info


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m rili.app.pretrain``."""
    parser = argparse.ArgumentParser(prog="python -m rili.app.pretrain", description=__doc__.split("\n\n")[0])
    parser.add_argument("--interactions", type=int, default=20000, help="training interactions per algorithm")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--recipe", default=DEFAULT_RECIPE, choices=sorted(RECIPES),
                        help="the training recipe (a resumed run keeps its own)")
    parser.add_argument("--algorithms", nargs="+", default=list(ALGORITHMS), choices=ALGORITHMS)
    parser.add_argument("--work", default="runs/app-pretrain", help="where the full training runs go")
    parser.add_argument("--out", default=str(DEFAULT_MODEL_DIR), help="where the shipped models go")
    parser.add_argument("--keep", type=int, default=4000, help="replay-buffer interactions kept in the shipped model")
    parser.add_argument("--ship-only", action="store_true", help="ship the runs in --work without training")
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    for algorithm in args.algorithms:
        run_dir = Path(args.work) / algorithm
        if not args.ship_only:
            train(algorithm, run_dir, args.interactions, args.seed, progress=not args.no_progress, recipe=args.recipe)
        info = ship(run_dir, Path(args.out) / algorithm, args.keep)
        costs = ", ".join(f"{k} {v:.0f}" for k, v in info["evaluation"]["mean_cost"].items())
        print(f"{algorithm}: {Path(args.out) / algorithm / 'checkpoint.pt'} ({info['bytes'] / 1e6:.1f} MB); "
              f"cost {costs}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
