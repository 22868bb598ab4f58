"""Pretrained agents shipped in the package: ``pretrained:NAME`` wherever a run is asked for.

``rili evaluate pretrained:circle``, ``rili render circle --model pretrained:circle`` and
``rili adapt pretrained:circle --partner new`` work on a fresh install with no training, and so
does ``Agent.load("pretrained:circle")``. Each model lives in ``rili/models/<folder>/`` as
``checkpoint.pt`` (slimmed by :func:`slim_checkpoint`), ``run.json`` (how it was made and its
evaluation per partner) and, for Tower, ``bank.pt`` (RILI-Transfer's bank, as the app loads it);
``rili/models/README.md`` lists them. Where the names lead is :mod:`rili.model_paths`, which
imports nothing of the agents (this module imports them, so the dependency runs one way).

Every shipped model has a fixed specification here (:data:`SPECS`: environment, algorithm, the
``default`` recipe, 3 000 interactions, seed, the environment's training partners), and one
command remakes them all under today's code::

    python -m rili.pretrained train --all                  # or --only circle tower-sili ...
    python -m rili.pretrained ship RUN NAME                # ship a run of your own as NAME
    python -m rili.pretrained RUN NAME                     # the same (the older form)

``train`` trains each model by the ordinary training path (:func:`rili.runs.train`: a run
directory under ``--work`` that checkpoints every 100 interactions, so rerunning the command
continues a killed training and skips finished ones), ships it with :func:`ship` (skipped where
the folder already holds that very run), evaluates it as ``rili evaluate --interactions 190``
does and rewrites the table of ``rili/models/README.md`` from what it measured.
"""

from __future__ import annotations

import argparse
import datetime
import hashlib
import json
import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

import torch

from rili.agents.agent import Agent, read_checkpoint
from rili.model_paths import MODELS, MODELS_DIR, PREFIX, available, models_folder, resolve
from rili.io import atomic_torch_save, atomic_write_json, atomic_write_text
from rili.logs import elapsed_seconds

# The SAC optimisers' moment estimates are dropped from a shipped model (an agent that trains on
# starts them afresh); the encoder/decoder optimiser, which RILI-Transfer continues, keeps its own.
OPTIMISERS_DROPPED = ("actor_opt", "critic_opt", "alpha_opt")
EVAL_SEED = 12345  # rili evaluate's
EVAL_INTERACTIONS = 190  # per partner, as the learning curves' evaluation
RECIPE = "default"
README = "README.md"
TABLE_BEGIN = "<!-- models table: written by `python -m rili.pretrained train`; edits in here are overwritten -->"
TABLE_END = "<!-- end of models table -->"


@dataclass(frozen=True)
class ModelSpec:
    """How one shipped model is made.

    Attributes:
        name: its ``pretrained:NAME``.
        env, algorithm, seed, interactions: the training (under the ``default`` recipe, the
            environment's training partners switching as ``rili train`` has them, p = 0.01).
        keep: replay-buffer interactions kept in the shipped model (Tower's bank is drawn from them).
        extra_partners: evaluated besides the training partners (never trained with).
    """

    name: str
    env: str
    algorithm: str
    seed: int = 0
    interactions: int = 3000
    keep: int = 1000
    extra_partners: tuple[str, ...] = ()

    def run_spec(self, interactions: int | None = None, checkpoint_every: int = 100) -> Any:
        """The :class:`rili.runs.RunSpec` of its training (``interactions`` instead of the spec's, for a try)."""
        from rili.runs import RunSpec

        return RunSpec(env=self.env, algorithm=self.algorithm, seed=self.seed,
                       interactions=self.interactions if interactions is None else interactions,
                       env_kwargs={}, config={"recipe": RECIPE}, checkpoint_every=checkpoint_every)


# The seeds are those of the models shipped before this command existed (Circle's 1 was the best of
# three screens; the others 0).
SPECS: dict[str, ModelSpec] = {
    "circle": ModelSpec("circle", "circle", "rili", seed=1),
    "driving": ModelSpec("driving", "driving", "rili"),
    "robot": ModelSpec("robot", "robot", "rili"),
    "tower": ModelSpec("tower", "tower", "rili", keep=3000, extra_partners=("ends-in",)),
    "tower-sili": ModelSpec("tower-sili", "tower", "sili", keep=3000, extra_partners=("ends-in",)),
}
assert set(SPECS) == set(MODELS)


# ------------------------------------------------------------------ slimming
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
    state = dict(state, modules=dict(state["modules"]))
    fresh = Agent(state["env"], state["algorithm"], env_kwargs=state["env_kwargs"], **state["config"]).modules()
    for name in OPTIMISERS_DROPPED:
        state["modules"][name] = fresh[name].state_dict()
    state["buffer"] = trim_buffer(state["buffer"], keep)
    state["config"] = dict(state["config"], buffer_size=state["buffer"]["capacity"])
    return state


# ------------------------------------------------------------------ shipping
def git_commit() -> str:
    """``git rev-parse --short HEAD`` of the checkout this rili runs from ("unknown" outside one)."""
    try:
        out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=Path(__file__).resolve().parent,
                             capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return out.stdout.strip() if out.returncode == 0 and out.stdout.strip() else "unknown"


def today() -> str:
    return datetime.datetime.now(datetime.timezone.utc).date().isoformat()


def sha256(path: str | os.PathLike) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def training_seconds(run_dir: str | os.PathLike) -> float | None:
    """The training's own time, summed over ``progress.csv`` (every session of a resumed run alike)."""
    elapsed = elapsed_seconds(run_dir)
    return round(elapsed[max(elapsed)], 1) if elapsed else None


def ship(run_dir: str | os.PathLike, name: str, keep: int = 1000, evaluate: int = EVAL_INTERACTIONS,
         models_dir: str | os.PathLike | None = None, extra_partners: Sequence[str] = (),
         made_by: str | None = None) -> dict[str, Any]:
    """Ship the training in ``run_dir`` as ``pretrained:NAME`` into ``models_dir`` (default the
    package's ``rili/models``): its slimmed checkpoint, for Tower RILI-Transfer's bank (``bank.pt``,
    k-means run once here, as the app loads it), and a ``run.json`` with how it was trained and its
    evaluation per partner (mean action, no switching, seed 12345, ``evaluate`` interactions each:
    the training partners and ``extra_partners``). ``run.json`` is written last, with the
    checkpoint's SHA-256: a folder whose ``run.json`` does not match its checkpoint is unfinished."""
    if name not in MODELS:
        raise ValueError(f"unknown pretrained model name {name!r}; accepted: {', '.join(MODELS)}")
    if keep < 2:
        raise ValueError(f"--keep must be at least 2 interactions, got {keep}")
    run_dir, out_dir = Path(run_dir), models_folder(models_dir) / MODELS[name]
    state = slim_checkpoint(read_checkpoint(run_dir), keep)
    path = atomic_torch_save(state, out_dir / "checkpoint.pt")
    import rili.envs

    if state["env"] == rili.envs.env_id("tower"):
        from rili.app.models import BANK_FILE, load_agent, make_bank, save_bank

        agent = load_agent(path)  # it must load as the app loads it
        save_bank(make_bank(agent), out_dir / BANK_FILE)
    else:
        agent = Agent.load(path)  # it must load as users load it
    trained_partners = list(agent.env.partners)
    partners = trained_partners + [p for p in extra_partners if p not in trained_partners]
    results = agent.evaluate(partners=partners, interactions=evaluate, seed=EVAL_SEED)
    run = json.loads((run_dir / "run.json").read_text()) if (run_dir / "run.json").exists() else {}
    info = {"made_by": made_by or f"python -m rili.pretrained ship RUN {name} --keep {keep}", "run": run_dir.name,
            "train": run, "interactions_trained": agent.interactions_done, "buffer_kept": agent.buffer.capacity,
            "dropped_optimiser_moments": list(OPTIMISERS_DROPPED),
            "training_seconds": training_seconds(run_dir),
            "shipped": {"date": today(), "commit": git_commit()},
            "evaluation": {"interactions_per_partner": evaluate, "seed": EVAL_SEED,
                           "policy": "mean action, no switching", "trained_partners": trained_partners,
                           "mean_cost": {p: r["mean_cost"] for p, r in results.items()},
                           "sem": {p: r["sem"] for p, r in results.items()}},
            "bytes": path.stat().st_size, "checkpoint_sha256": sha256(path)}
    atomic_write_json(out_dir / "run.json", info)
    return info


def shipped_info(name: str, models_dir: str | os.PathLike | None = None) -> dict[str, Any] | None:
    """The ``run.json`` of the model ``name`` in a models folder, or None where it has none."""
    path = models_folder(models_dir) / MODELS[name] / "run.json"
    return json.loads(path.read_text()) if path.exists() else None


def is_shipped(run_dir: str | os.PathLike, name: str, evaluate: int,
               models_dir: str | os.PathLike | None = None) -> bool:
    """Whether the models folder holds exactly the training in ``run_dir`` as ``name``, whole: its
    ``run.json`` records that run at its interactions, this evaluation, and the checkpoint beside it."""
    info = shipped_info(name, models_dir)
    run_json = Path(run_dir) / "run.json"
    folder = models_folder(models_dir) / MODELS[name]
    if info is None or not run_json.exists() or not (folder / "checkpoint.pt").exists():
        return False
    run = json.loads(run_json.read_text())
    return (info.get("train") == run and info.get("interactions_trained") == run.get("interactions")
            and info.get("evaluation", {}).get("interactions_per_partner") == evaluate
            and info.get("evaluation", {}).get("seed") == EVAL_SEED
            and info.get("checkpoint_sha256") == sha256(folder / "checkpoint.pt"))


# ------------------------------------------------------------------ the table
LABELS = {"sac": "SAC", "oracle": "Oracle", "lili": "LILI", "sili": "SILI", "rili": "RILI"}


def _number(n: Any) -> str:
    return f"{n:,}".replace(",", " ") if isinstance(n, int) else str(n)


def table_row(name: str, info: dict[str, Any]) -> str:
    """``| name | folder | what | evaluation |`` of one model, from its ``run.json``."""
    train, evaluation = info.get("train") or {}, info.get("evaluation") or {}
    config = train.get("config") or {}
    costs = evaluation.get("mean_cost") or {}
    trained = evaluation.get("trained_partners") or list(costs)
    switch = (train.get("env_kwargs") or {}).get("switch_prob", 0.01)
    what = (f"{LABELS.get(train.get('algorithm'), train.get('algorithm', '?'))}, recipe "
            f"`{config.get('recipe', 'paper')}`, {str(train.get('env', '?')).capitalize()} with "
            f"{', '.join(trained)} switching (p = {switch:g}), "
            f"{_number(info.get('interactions_trained', train.get('interactions', '?')))} interactions, "
            f"seed {train.get('seed', '?')}")
    shipped = info.get("shipped")
    if shipped:
        what += f"; made {shipped['date']} at commit `{shipped['commit']}` by `{info.get('made_by', '?')}`"
        if info.get("training_seconds"):
            what += f" (training {info['training_seconds']:.0f} s)"
    else:
        what += f"; shipped before `python -m rili.pretrained train` (`{info.get('made_by', '?')}`)"
    parts = [f"{p} {c:.1f}" for p, c in costs.items() if p in trained]
    mean = sum(costs[p] for p in trained if p in costs) / max(1, sum(p in costs for p in trained))
    text = " / ".join(parts) + f" (mean {mean:.1f})"
    untrained = [f"{p} {c:.1f}" for p, c in costs.items() if p not in trained]
    if untrained:
        text += f"; never trained with: {', '.join(untrained)}"
    text += (f"; {evaluation.get('interactions_per_partner', '?')} interactions per partner"
             + (f", seed {evaluation['seed']}" if "seed" in evaluation else ""))
    return f"| `{name}` | `{MODELS[name]}/` | {what} | {text} |"


def table(models_dir: str | os.PathLike | None = None) -> str:
    """The models table (between its markers) of the models a folder holds, from their ``run.json``."""
    rows = [table_row(name, info) for name in MODELS if (info := shipped_info(name, models_dir)) is not None]
    return "\n".join([
        TABLE_BEGIN,
        f"Written {today()} at commit `{git_commit()}` from each model's `run.json`. Evaluation: the cost (negative "
        "reward) per interaction, lower is better, mean action, no switching, a fresh history, per partner; "
        "the mean is over the partners the model trained with.",
        "",
        "| name | folder | what | evaluation |",
        "|---|---|---|---|",
        *rows,
        TABLE_END,
    ])


def write_table(models_dir: str | os.PathLike | None = None) -> Path:
    """Rewrite the table in the folder's README.md (between its markers; appended where it has none,
    and a README made where there is none)."""
    path = models_folder(models_dir) / README
    new = table(models_dir)
    if not path.exists():
        text = f"# Pretrained models\n\n{new}\n"
    else:
        old = path.read_text()
        start, end = old.find(TABLE_BEGIN), old.find(TABLE_END)
        if start >= 0 and end > start:
            text = old[:start] + new + old[end + len(TABLE_END):]
        else:
            text = old.rstrip("\n") + "\n\n" + new + "\n"
    return atomic_write_text(path, text)


# ------------------------------------------------------------------ training
def train_models(names: Sequence[str], work: str | os.PathLike = "runs/pretrained-train",
                 models_dir: str | os.PathLike | None = None, interactions: int | None = None, threads: int = 1,
                 checkpoint_every: int = 100, evaluate: int = EVAL_INTERACTIONS, progress: bool = True,
                 report: Callable[[str], None] = print) -> dict[str, dict[str, Any]]:
    """Train (or continue, or skip where finished), ship and tabulate the models ``names``; returns
    each one's ``run.json``. Run directories: ``work/NAME``."""
    from rili.runs import RUN_FILE, check_run_dir, is_trained, train

    unknown = [n for n in names if n not in SPECS]
    if unknown:
        raise ValueError(f"unknown model(s) {', '.join(unknown)}; accepted: {', '.join(SPECS)}")
    for option, value, least in (("--interactions", interactions, 1), ("--threads", threads, 1),
                                 ("--checkpoint-every", checkpoint_every, 1), ("--eval-interactions", evaluate, 1)):
        if value is not None and value < least:
            raise ValueError(f"{option} must be at least {least}, got {value}")
    torch.set_num_threads(threads)
    shipped = {}
    for name in names:
        spec = SPECS[name]
        run_spec, run_dir = spec.run_spec(interactions, checkpoint_every), Path(work) / name
        if (run_dir / RUN_FILE).exists():
            check_run_dir(run_spec, run_dir, remedy=f"delete it, or give another --work, to train {name} afresh")
        if is_trained(run_spec, run_dir):
            report(f"{name}: trained already ({run_spec.interactions} interactions in {run_dir})")
        else:
            train(run_spec, run_dir, progress=progress, report=lambda line, n=name: report(f"{n}: {line}"))
        if is_shipped(run_dir, name, evaluate, models_dir):
            report(f"{name}: shipped already ({models_folder(models_dir) / MODELS[name]})")
            shipped[name] = shipped_info(name, models_dir)
            continue
        made_by = f"python -m rili.pretrained train --only {name}" + (
            f" --interactions {interactions}" if interactions is not None else "")
        info = ship(run_dir, name, spec.keep, evaluate, models_dir, spec.extra_partners, made_by)
        costs = ", ".join(f"{p} {c:.1f}" for p, c in info["evaluation"]["mean_cost"].items())
        report(f"{name}: shipped into {models_folder(models_dir) / MODELS[name]} ({info['bytes'] / 1e6:.1f} MB); "
               f"cost {costs}")
        shipped[name] = info
    path = write_table(models_dir)
    report(f"table: {path}")
    return shipped


# ------------------------------------------------------------------ command line
PROG = "python -m rili.pretrained"


def _ship_parser(prog: str) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog=prog, description="ship a trained run as pretrained:NAME "
                                     f"(also: {PROG} train --all, which remakes every shipped model)")
    parser.add_argument("run", help="the run directory to ship")
    parser.add_argument("name", choices=list(MODELS))
    parser.add_argument("--keep", type=int, default=1000, help="replay-buffer interactions kept")
    parser.add_argument("--models-dir", help="the models folder to ship into (default: the package's rili/models)")
    return parser


def _train_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog=f"{PROG} train", description=(
        "train, ship and tabulate the shipped models, each from its fixed specification (rili.pretrained.SPECS); "
        "rerun it to continue a killed training (finished ones are skipped)"))
    which = parser.add_mutually_exclusive_group(required=True)
    which.add_argument("--all", action="store_true", help=f"every model: {', '.join(SPECS)}")
    which.add_argument("--only", nargs="+", metavar="NAME", choices=list(SPECS), help="these models")
    parser.add_argument("--work", default="runs/pretrained-train",
                        help="where the training runs go, one run directory per model (default runs/pretrained-train)")
    parser.add_argument("--models-dir", help="the models folder to ship into (default: the package's rili/models)")
    parser.add_argument("--interactions", type=int,
                        help="training interactions instead of each model's own (3 000): for a try")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    parser.add_argument("--checkpoint-every", type=int, default=100, help="interactions between checkpoints (100)")
    parser.add_argument("--eval-interactions", type=int, default=EVAL_INTERACTIONS,
                        help=f"evaluation interactions per partner ({EVAL_INTERACTIONS})")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m rili.pretrained train ...``, ``... ship RUN NAME`` or ``... RUN NAME``."""
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        if argv[:1] == ["train"]:
            args = _train_parser().parse_args(argv[1:])
            train_models(list(SPECS) if args.all else list(dict.fromkeys(args.only)), args.work, args.models_dir,
                         args.interactions, args.threads, args.checkpoint_every, args.eval_interactions,
                         progress=not args.no_progress)
            return 0
        ship_argv = argv[1:] if argv[:1] == ["ship"] else argv
        args = _ship_parser(f"{PROG} ship" if argv[:1] == ["ship"] else PROG).parse_args(ship_argv)
        torch.set_num_threads(1)
        shipped = ship(args.run, args.name, args.keep, models_dir=args.models_dir)
        write_table(args.models_dir)
        print(f"pretrained:{args.name}: {shipped['bytes'] / 1e6:.1f} MB; cost {shipped['evaluation']['mean_cost']}")
        return 0
    except (ValueError, FileNotFoundError) as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted; the last checkpoint is kept: rerun the same command to continue",
              file=sys.stderr)
        return 130


__all__ = ["EVAL_INTERACTIONS", "MODELS", "MODELS_DIR", "OPTIMISERS_DROPPED", "PREFIX", "SPECS", "ModelSpec",
           "available", "is_shipped", "resolve", "ship", "slim_checkpoint", "table", "train_models", "trim_buffer",
           "write_table"]

if __name__ == "__main__":
    sys.exit(main())
