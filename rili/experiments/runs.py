"""The experiments' trainings and evaluations as tasks, run in-process or in parallel through Ray.

Every training lives in its own run directory (``RUNS/<env>-<algorithm>-<recipe>-s<seed>``, see
:mod:`rili.runs`: ``run.json``, ``checkpoint.pt``, ``progress.csv``); its evaluation is written
atomically to ``evaluation.json``. The seeds of one training train together as a population
(:class:`~rili.agents.population.Population`, one batched update; its manifest in
``RUNS/populations/``), in blocks of at most ``population_size`` (:func:`training_tasks`); each
member's run directory is the one it would have alone. Running the same task again continues a killed training from
its last checkpoint and skips whatever is finished, so a rerun of an experiment only does what
is missing.

A task is a small frozen dataclass: calling it does the work, :meth:`describe` names it.
:func:`run_tasks` runs a list of them: in this process for ``jobs=1``, otherwise as Ray tasks
(``ray.init(num_cpus=jobs)`` locally, or a cluster at ``address``). On a cluster every node
needs rili installed and the run folders on a filesystem all nodes share (tasks read and write
them directly; only results travel through Ray).
"""

from __future__ import annotations

import json
import os
import sys
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any, Protocol, Sequence

from rili.io import atomic_write_json, plain, read_if_matching
from rili.logs import elapsed_seconds
from rili.runs import RunSpec, is_trained, train, train_population

EVAL_FILE = "evaluation.json"


class Task(Protocol):
    """What :func:`run_tasks` runs: a picklable callable that can say what it is."""

    def __call__(self) -> Any: ...

    def describe(self) -> str: ...


@dataclass(frozen=True)
class TrainSpec(RunSpec):
    """One training (:class:`rili.runs.RunSpec`) and how it is evaluated afterwards.

    Attributes:
        eval_partners: partners evaluated after training (mean action, no switching).
        eval_interactions: evaluation interactions per partner.
        eval_seed: the evaluation stream's seed (the same for every agent, so interaction i of
            every agent starts from the same partner state).
    """

    eval_partners: tuple[str, ...] = ()
    eval_interactions: int = 100
    eval_seed: int = 12345


def evaluation_settings(spec: TrainSpec) -> dict[str, Any]:
    """What ``evaluation.json`` records its evaluation was made with; one made otherwise is made again."""
    return {"settings": {"interactions": spec.eval_interactions, "seed": spec.eval_seed, "policy": "mean",
                         "trained_interactions": spec.interactions}}


def is_evaluated(spec: TrainSpec, run_dir: str | os.PathLike) -> bool:
    """Whether ``run_dir/evaluation.json`` holds every partner of ``spec``'s evaluation, made with its settings."""
    stored = read_if_matching(Path(run_dir) / EVAL_FILE, evaluation_settings(spec))
    return stored is not None and all(p in stored["costs"] for p in spec.eval_partners)


def evaluate_run(spec: TrainSpec, run_dir: str | os.PathLike, agent: Any | None = None) -> dict[str, list[float]]:
    """Per-interaction evaluation costs of the trained run, ``{partner: [cost, ...]}``.

    Read from ``evaluation.json`` if it was made with the same settings; else computed (and
    the agent loaded from the checkpoint if not given) and written atomically, a partner at a time.
    """
    path = Path(run_dir) / EVAL_FILE
    match = evaluation_settings(spec)
    stored = read_if_matching(path, match) or {**match, "costs": {}}
    missing = [p for p in spec.eval_partners if p not in stored["costs"]]
    if missing:
        if agent is None:
            from rili.agents import Agent

            agent = Agent.load(Path(run_dir) / "checkpoint.pt")
        for partner in missing:
            result = agent.evaluate([partner], interactions=spec.eval_interactions, seed=spec.eval_seed)
            stored["costs"][partner] = [float(c) for c in result[partner]["costs"]]
            atomic_write_json(path, stored)  # after each partner: a kill loses at most one
    return {p: stored["costs"][p] for p in spec.eval_partners}


@dataclass(frozen=True)
class TrainTask:
    """Train (or continue) ``spec`` in ``runs_dir/spec.name``, then evaluate it.

    Returns ``name, env, algorithm, seed, run_dir, costs`` (per partner), ``seconds`` and
    ``skipped`` (nothing was left to do).
    """

    spec: TrainSpec
    runs_dir: str

    def describe(self) -> str:
        return f"train+evaluate {self.spec.name}"

    def __call__(self) -> dict[str, Any]:
        spec = self.spec
        run_dir = Path(self.runs_dir) / spec.name
        started = time.perf_counter()
        done_before = (run_dir / EVAL_FILE).exists()
        trained = is_trained(spec, run_dir)
        agent = None if trained else train(spec, run_dir)
        costs = evaluate_run(spec, run_dir, agent)
        return {"name": spec.name, "env": spec.env, "algorithm": spec.algorithm, "seed": spec.seed,
                "run_dir": str(run_dir), "costs": costs, "seconds": time.perf_counter() - started,
                "skipped": done_before and trained}


@dataclass(frozen=True)
class PopulationTask:
    """Train (or continue) ``specs`` — one training at several seeds — as one population, then
    evaluate each member. Member runs live in ``runs_dir/spec.name`` (as :class:`TrainTask`'s);
    the population's manifest in ``runs_dir/populations/``. Returns :class:`TrainTask`'s result
    for each member."""

    specs: tuple[TrainSpec, ...]
    runs_dir: str

    @property
    def directory(self) -> Path:
        first, last = self.specs[0], self.specs[-1]
        return Path(self.runs_dir) / "populations" / f"{first.name}-{last.seed}"

    def describe(self) -> str:
        return f"train+evaluate {self.directory.name} ({len(self.specs)} seeds, one population)"

    def __call__(self) -> list[dict[str, Any]]:
        started = time.perf_counter()
        run_dirs = [Path(self.runs_dir) / spec.name for spec in self.specs]
        done_before = [(d / EVAL_FILE).exists() for d in run_dirs]
        trained = all(is_trained(spec, d) for spec, d in zip(self.specs, run_dirs))
        population = None if trained else train_population(self.specs, self.directory, run_dirs=run_dirs)
        results = []
        for k, (spec, run_dir) in enumerate(zip(self.specs, run_dirs)):
            costs = evaluate_run(spec, run_dir, population.members[k] if population is not None else None)
            results.append({"name": spec.name, "env": spec.env, "algorithm": spec.algorithm, "seed": spec.seed,
                            "run_dir": str(run_dir), "costs": costs, "seconds": time.perf_counter() - started,
                            "skipped": done_before[k] and trained})
        return results


def seed_blocks(specs: Sequence[TrainSpec], population_size: int | None = None) -> list[tuple[TrainSpec, ...]]:
    """``specs`` grouped by everything but the seed (one training at several seeds), each group cut
    into blocks of at most ``population_size`` seeds (None: the whole group), in order."""
    if population_size is not None and population_size < 1:
        raise ValueError(f"--population-size must be at least 1, got {population_size}")
    groups: dict[str, list[TrainSpec]] = {}
    for spec in specs:  # keyed by everything but the seed
        groups.setdefault(json.dumps(plain(asdict(replace(spec, seed=0))), sort_keys=True), []).append(spec)
    blocks = []
    for group in groups.values():
        size = population_size or len(group)
        blocks += [tuple(group[i:i + size]) for i in range(0, len(group), size)]
    return blocks


def training_tasks(specs: Sequence[TrainSpec], runs_dir: str | os.PathLike,
                   population_size: int | None = None) -> list[TrainTask | PopulationTask]:
    """Tasks that train and evaluate ``specs``: the seeds of each training (same environment,
    algorithm, configuration, budget) as populations of at most ``population_size`` (None: all
    of them in one; 1: each alone, a :class:`TrainTask`)."""
    return [PopulationTask(block, str(runs_dir)) if len(block) > 1 else TrainTask(block[0], str(runs_dir))
            for block in seed_blocks(specs, population_size)]


def run_trainings(specs: Sequence[TrainSpec], runs_dir: str | os.PathLike, jobs: int = 1,
                  address: str | None = None, population_size: int | None = None,
                  extra: Sequence[Task] = ()) -> tuple[list[dict[str, Any]], list[Any]]:
    """Train and evaluate ``specs`` (:func:`training_tasks`), with ``extra`` tasks in the same
    :func:`run_tasks`; returns one :class:`TrainTask` result per spec, in order, and the extras' results."""
    tasks = training_tasks(specs, runs_dir, population_size)
    results = run_tasks([*tasks, *extra], jobs=jobs, address=address)
    by_name = {}
    for result in results[:len(tasks)]:
        for one in result if isinstance(result, list) else [result]:
            by_name[one["name"]] = one
    return [by_name[spec.name] for spec in specs], results[len(tasks):]


def training_cpu_seconds(run_dirs: Sequence[str | os.PathLike]) -> float:
    """What the trainings in ``run_dirs`` took on one thread each, every session of a resumed one included: each
    run's logged seconds (:func:`rili.logs.elapsed_seconds`), a population member's divided by its population's size,
    since the members all log their population's wall time (the manifests in ``populations/`` beside the runs say
    who trained together)."""
    dirs = [Path(d).resolve() for d in run_dirs]
    population_size: dict[Path, int] = {}
    for folder in {d.parent for d in dirs}:
        for manifest in sorted((folder / "populations").glob("*/population.json")):
            members = json.loads(manifest.read_text()).get("members", [])
            for member in members:
                population_size[(manifest.parent / member).resolve()] = len(members)
    total = 0.0
    for d in dirs:
        elapsed = elapsed_seconds(d)
        if elapsed:
            total += elapsed[max(elapsed)] / population_size.get(d, 1)
    return total


# ------------------------------------------------------------------ running tasks
def _log(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


def run_tasks(tasks: Sequence[Task], jobs: int = 1, address: str | None = None) -> list[Any]:
    """``[task() for task in tasks]``, in order; in parallel through Ray when ``jobs > 1`` or ``address``.

    Each Ray task gets one CPU and one torch thread. A task that fails raises here after the
    others finished, so completed work is on disk (and skipped by a rerun).
    """
    if jobs < 1:
        raise ValueError(f"--jobs must be at least 1, got {jobs}")
    if not tasks:
        return []
    if jobs == 1 and address is None:
        results = []
        for i, task in enumerate(tasks, 1):
            started = time.perf_counter()
            results.append(task())
            _log(f"[{i}/{len(tasks)}] {task.describe()} ({time.perf_counter() - started:.0f} s)")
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
        refs = [remote.remote(task) for task in tasks]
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
                _log(f"[{done_count}/{len(refs)}] {tasks[i].describe()}")
            except Exception as exc:  # keep collecting the others
                errors.append((tasks[i], exc))
                _log(f"[{done_count}/{len(refs)}] {tasks[i].describe()} FAILED: {exc}")
        if errors:
            task, exc = errors[0]
            raise RuntimeError(f"{len(errors)} task(s) failed; first: {task.describe()}: {exc}") from exc
        return results
    finally:
        if own:
            ray.shutdown()


def _in_worker(task: Task) -> Any:
    """``task()`` in a Ray worker, with one torch thread."""
    import torch

    torch.set_num_threads(1)
    return task()
