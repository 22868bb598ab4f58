"""Checkpointed trainings and evaluations, run in-process or in parallel through Ray.

Every training lives in its own run directory (``RUNS/<env>-<algorithm>-s<seed>``) holding
``run.json`` (what it is), the Agent's ``checkpoint.pt`` (written every few interactions) and
``progress.csv``; its evaluation is written atomically to ``evaluation.json``. Running the
same task again continues a killed training from its last checkpoint and skips whatever is
finished, so a rerun of an experiment only does what is missing.

:func:`run_tasks` maps a function over independent tasks: in this process for ``jobs=1``,
otherwise as Ray tasks (``ray.init(num_cpus=jobs)`` locally, or a cluster at ``address``).
On a cluster every node needs rili installed and the run folders on a filesystem all nodes
share (tasks read and write them directly; only results travel through Ray).
"""

from __future__ import annotations

import json
import os
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

from rili.io import atomic_write_json

RUN_FILE = "run.json"
EVAL_FILE = "evaluation.json"
TRAINED_FILE = "trained.json"  # written once training reached its interactions


@dataclass(frozen=True)
class TrainSpec:
    """One training: what :func:`train_and_evaluate` needs, and what ``run.json`` records.

    Attributes:
        env, algorithm, seed: the Agent's.
        interactions: total training interactions.
        env_kwargs: the training environment's arguments (e.g. ``switch_prob``).
        config: AgentConfig overrides.
        checkpoint_every: interactions between checkpoints.
        eval_partners: partners evaluated after training (mean action, no switching).
        eval_interactions: evaluation interactions per partner.
        eval_seed: the evaluation stream's seed (the same for every agent, so interaction i of
            every agent starts from the same partner state).
    """

    env: str
    algorithm: str
    seed: int
    interactions: int
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    config: dict[str, Any] = field(default_factory=dict)
    checkpoint_every: int = 100
    eval_partners: tuple[str, ...] = ()
    eval_interactions: int = 100
    eval_seed: int = 12345

    @property
    def name(self) -> str:
        from rili.agents.config import DEFAULT_RECIPE

        return f"{self.env}-{self.algorithm}-{self.config.get('recipe', DEFAULT_RECIPE)}-s{self.seed}"

    def training_part(self) -> dict[str, Any]:
        """What must match for a run directory to continue this training."""
        return {k: v for k, v in asdict(self).items() if k not in ("eval_partners", "eval_interactions", "eval_seed")}


def _plain(obj: Any) -> Any:
    """JSON round trip, so tuples and lists compare equal."""
    return json.loads(json.dumps(obj, default=str))


def train_run(spec: TrainSpec, run_dir: str | os.PathLike) -> "Any":
    """Train ``spec`` into ``run_dir`` (continuing a checkpoint there); return the trained Agent.

    Raises ValueError if ``run_dir`` holds a different training (another budget, say).
    """
    from rili.agents import Agent

    run_dir = Path(run_dir)
    if (run_dir / RUN_FILE).exists():
        check_run_dir(spec, run_dir)
    else:
        atomic_write_json(run_dir / RUN_FILE, _plain(spec.training_part()))
    checkpoint = run_dir / "checkpoint.pt"
    if checkpoint.exists():
        agent = Agent.load(checkpoint)
    else:
        agent = Agent(spec.env, spec.algorithm, seed=spec.seed, env_kwargs=dict(spec.env_kwargs), **spec.config)
    remaining = spec.interactions - agent.interactions_done
    started = time.perf_counter()
    if remaining > 0:
        agent.learn(remaining, progress=False, log_dir=run_dir, checkpoint_every=spec.checkpoint_every)
    atomic_write_json(run_dir / TRAINED_FILE, {"interactions": agent.interactions_done,
                                               "seconds_last_session": time.perf_counter() - started})
    return agent


def evaluate_run(spec: TrainSpec, run_dir: str | os.PathLike, agent: Any | None = None) -> dict[str, list[float]]:
    """Per-interaction evaluation costs of the trained run, ``{partner: [cost, ...]}``.

    Read from ``evaluation.json`` if it was made with the same settings; else computed (and
    the agent loaded from the checkpoint if not given) and written atomically.
    """
    run_dir = Path(run_dir)
    path = run_dir / EVAL_FILE
    settings = {"interactions": spec.eval_interactions, "seed": spec.eval_seed, "policy": "mean",
                "trained_interactions": spec.interactions}
    stored: dict[str, Any] = {"settings": settings, "costs": {}}
    if path.exists():
        previous = json.loads(path.read_text())
        if previous.get("settings") == settings:
            stored = previous
    missing = [p for p in spec.eval_partners if p not in stored["costs"]]
    if missing:
        if agent is None:
            from rili.agents import Agent

            agent = Agent.load(run_dir / "checkpoint.pt")
        for partner in missing:
            result = agent.evaluate([partner], interactions=spec.eval_interactions, seed=spec.eval_seed)
            stored["costs"][partner] = [float(c) for c in result[partner]["costs"]]
            atomic_write_json(path, stored)  # after each partner: a kill loses at most one
    return {p: stored["costs"][p] for p in spec.eval_partners}


def train_and_evaluate(spec: TrainSpec, runs_dir: str) -> dict[str, Any]:
    """A Ray-friendly task: train (or continue) ``spec`` in ``runs_dir/spec.name``, then evaluate it."""
    run_dir = Path(runs_dir) / spec.name
    started = time.perf_counter()
    done_before = (run_dir / EVAL_FILE).exists()
    agent = None
    checkpoint = run_dir / "checkpoint.pt"
    needs_training = True
    if checkpoint.exists() and (run_dir / RUN_FILE).exists():
        check_run_dir(spec, run_dir)
        marker = run_dir / TRAINED_FILE
        needs_training = not (marker.exists() and json.loads(marker.read_text())["interactions"] >= spec.interactions)
    if needs_training:
        agent = train_run(spec, run_dir)
    costs = evaluate_run(spec, run_dir, agent)
    return {"name": spec.name, "env": spec.env, "algorithm": spec.algorithm, "seed": spec.seed,
            "run_dir": str(run_dir), "costs": costs, "seconds": time.perf_counter() - started,
            "skipped": done_before and not needs_training}


def check_run_dir(spec: TrainSpec, run_dir: Path) -> None:
    """Raise ValueError if ``run_dir`` holds a training other than ``spec``'s.

    The same training asked for more interactions is the same training, continued: ``run.json``
    is updated and the checkpoint trains on. Fewer than it already has is an error.
    """
    have = json.loads((run_dir / RUN_FILE).read_text())
    wanted = _plain(spec.training_part())
    diff = sorted(k for k in set(have) | set(wanted) if have.get(k) != wanted.get(k))
    if diff == ["interactions"] and have["interactions"] < wanted["interactions"]:
        atomic_write_json(run_dir / RUN_FILE, wanted)
        return
    if diff:
        raise ValueError(f"{run_dir} holds another training (differs in {', '.join(diff)}); "
                         "use another --out (or delete it) to train this one")


# ------------------------------------------------------------------ running tasks
def _log(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


def run_tasks(fn: Callable[..., Any], tasks: Sequence[tuple], jobs: int = 1, address: str | None = None,
              describe: Callable[[tuple], str] | None = None) -> list[Any]:
    """``[fn(*task) for task in tasks]``, in order; in parallel through Ray when ``jobs > 1`` or ``address``.

    Each Ray task gets one CPU and one torch thread. A task that fails raises here after the
    others finished, so completed work is on disk (and skipped by a rerun).
    """
    if jobs < 1:
        raise ValueError(f"--jobs must be at least 1, got {jobs}")
    describe = describe or (lambda task: str(task[0]))
    if not tasks:
        return []
    if jobs == 1 and address is None:
        results = []
        for i, task in enumerate(tasks, 1):
            started = time.perf_counter()
            results.append(fn(*task))
            _log(f"[{i}/{len(tasks)}] {describe(task)} ({time.perf_counter() - started:.0f} s)")
        return results

    import ray

    own = not ray.is_initialized()
    if own:
        env_vars = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "TOKENIZERS_PARALLELISM": "false"}
        if address is not None:
            ray.init(address=address, runtime_env={"env_vars": env_vars}, log_to_driver=False)
        else:
            ray.init(num_cpus=jobs, include_dashboard=False, log_to_driver=False,
                     runtime_env={"env_vars": env_vars}, logging_level="ERROR")
    try:
        remote = ray.remote(num_cpus=1, max_retries=0)(_in_worker)
        refs = [remote.remote(fn, *task) for task in tasks]
        index = {ref: i for i, ref in enumerate(refs)}
        pending, results, errors = list(refs), [None] * len(refs), []
        done_count = 0
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            ref = ready[0]
            i = index[ref]
            done_count += 1
            try:
                results[i] = ray.get(ref)
                _log(f"[{done_count}/{len(refs)}] {describe(tasks[i])}")
            except Exception as exc:  # keep collecting the others
                errors.append((tasks[i], exc))
                _log(f"[{done_count}/{len(refs)}] {describe(tasks[i])} FAILED: {exc}")
        if errors:
            task, exc = errors[0]
            raise RuntimeError(f"{len(errors)} task(s) failed; first: {describe(task)}: {exc}") from exc
        return results
    finally:
        if own:
            ray.shutdown()


def _in_worker(fn: Callable[..., Any], *args: Any) -> Any:
    """``fn(*args)`` in a Ray worker, with one torch thread."""
    import torch

    torch.set_num_threads(1)
    return fn(*args)
