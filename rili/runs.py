"""A training in a run directory: what ``rili train`` and the experiments both use.

A run directory holds ``run.json`` (the training, :class:`RunSpec`: environment, algorithm,
seed, total interactions, environment arguments, the agent's whole configuration and the
checkpoint interval), the agent's ``checkpoint.pt`` (written every ``checkpoint_every``
interactions), ``progress.csv`` and TensorBoard events, and ``trained.json`` once the
training reached its interactions. :func:`train` trains a spec into a directory, continuing
the checkpoint there, so a killed training resumes where it stopped; :func:`train_population`
trains the same spec at several seeds as one population, each member into a run directory of
this kind.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any, Callable, Sequence

from rili.io import atomic_write_json, plain

RUN_FILE = "run.json"
TRAINED_FILE = "trained.json"  # written once training reached its interactions
CHECKPOINT_FILE = "checkpoint.pt"


@dataclass(frozen=True)
class RunSpec:
    """One training, as ``run.json`` records it.

    Attributes:
        env, algorithm, seed: the Agent's.
        interactions: total training interactions.
        env_kwargs: the training environment's arguments (e.g. ``switch_prob``).
        config: :class:`~rili.agents.config.AgentConfig` overrides (``run.json`` holds the
            whole configuration they resolve to).
        checkpoint_every: interactions between checkpoints.
    """

    env: str
    algorithm: str
    seed: int
    interactions: int
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    config: dict[str, Any] = field(default_factory=dict)
    checkpoint_every: int = 100

    def __post_init__(self) -> None:
        """Refuse, before anything is written, what no training can be (ValueError naming the field)."""
        from rili.agents.config import enforce_field_types

        enforce_field_types(self)
        if self.interactions < 1:
            raise ValueError(f"interactions must be at least 1, got {self.interactions}")
        if self.checkpoint_every < 1:
            raise ValueError(f"checkpoint_every must be at least 1 interaction, got {self.checkpoint_every}")

    @property
    def name(self) -> str:
        from rili.agents.config import DEFAULT_RECIPE

        return f"{env_slug(self.env)}-{self.algorithm}-{self.config.get('recipe', DEFAULT_RECIPE)}-s{self.seed}"

    def make_agent(self) -> Any:
        """A new, untrained Agent of this training (ValueError for anything invalid)."""
        from rili.agents import Agent

        return Agent(self.env, self.algorithm, seed=self.seed, env_kwargs=dict(self.env_kwargs), **self.config)

    def record(self) -> dict[str, Any]:
        """What ``run.json`` holds: these fields, with ``config`` resolved to the whole configuration, and
        ``precision``, the update's arithmetic its ``precision`` option resolves to on this machine (``auto``:
        float32 or bfloat16, as the agent resolves it)."""
        from rili.agents.precision import resolve_precision

        config = resolved_config(self.algorithm, self.config, self.env)
        return plain({**{f.name: getattr(self, f.name) for f in fields(RunSpec)}, "config": config,
                      "precision": resolve_precision(config["precision"], config["device"])})


def env_slug(env: str) -> str:
    """A file name for an environment's name: ``circle`` as it is, ``mypkg.tasks:HandoverEnv`` -> ``handoverenv``."""
    return env.split(":")[-1].split("/")[-1].lower().replace(".", "-")


def resolved_config(algorithm: str, config: dict[str, Any], env: str | None = None) -> dict[str, Any]:
    """The whole agent configuration that ``config`` (overrides, or a whole one) resolves to in ``env``."""
    from rili.agents.config import make_config

    return plain(make_config(algorithm, env=env, **config).to_dict())


def read_run(run_dir: str | os.PathLike) -> RunSpec:
    """The :class:`RunSpec` recorded in ``run_dir/run.json``."""
    path = Path(run_dir) / RUN_FILE
    if not path.exists():
        raise FileNotFoundError(f"{run_dir} holds no {RUN_FILE}: not a run directory")
    run = json.loads(path.read_text())
    if "config" in run:  # recorded whole; keys added since then: as the code was when it was recorded
        from rili.agents.config import saved_config

        run["config"] = saved_config(run["config"])
    known = {f.name for f in fields(RunSpec)}
    return RunSpec(**{k: v for k, v in run.items() if k in known})


def check_run_dir(spec: RunSpec, run_dir: str | os.PathLike,
                  remedy: str = "use another --out (or delete it) to train this one") -> None:
    """Raise ValueError if ``run_dir`` holds a training other than ``spec``'s (the message ends with ``remedy``).

    The same training is the same environment, algorithm, seed, environment arguments and
    resolved configuration (``checkpoint_every`` does not change what is learned). Asked for
    more interactions than recorded, it is the same training, continued; fewer is an error.
    """
    have, wanted = read_run(run_dir), spec
    diff = [k for k in ("env", "algorithm", "seed", "env_kwargs")
            if plain(getattr(have, k)) != plain(getattr(wanted, k))]
    if (resolved_config(have.algorithm, have.config, have.env)
            != resolved_config(wanted.algorithm, wanted.config, wanted.env)):
        diff.append("config")
    if have.interactions > wanted.interactions:
        diff.append("interactions")
    if diff:
        raise ValueError(f"{run_dir} holds another training (differs in {', '.join(diff)}); {remedy}")


def is_trained(spec: RunSpec, run_dir: str | os.PathLike) -> bool:
    """Whether ``run_dir`` holds ``spec``'s training, finished (ValueError if it holds another one)."""
    run_dir = Path(run_dir)
    if not ((run_dir / CHECKPOINT_FILE).exists() and (run_dir / RUN_FILE).exists()):
        return False
    check_run_dir(spec, run_dir)
    marker = run_dir / TRAINED_FILE
    return marker.exists() and json.loads(marker.read_text())["interactions"] >= spec.interactions


def train(spec: RunSpec, run_dir: str | os.PathLike, progress: bool = False,
          report: Callable[[str], None] | None = None) -> Any:
    """Train ``spec`` into ``run_dir``, continuing the checkpoint there; return the trained Agent.

    Raises ValueError if ``run_dir`` holds a different training (another budget, say).
    ``report``, if given, is told what is about to happen in one line.
    """
    from rili.agents import Agent

    run_dir = Path(run_dir)
    if (run_dir / RUN_FILE).exists():
        check_run_dir(spec, run_dir)
    checkpoint = run_dir / CHECKPOINT_FILE
    agent = Agent.load(checkpoint) if checkpoint.exists() else spec.make_agent()
    atomic_write_json(run_dir / RUN_FILE, spec.record())
    remaining = max(0, spec.interactions - agent.interactions_done)
    if report is not None:
        report(f"training {agent.algorithm} on {agent.env_name}: interactions {agent.interactions_done} -> "
               f"{spec.interactions}, into {run_dir}")
    started = time.perf_counter()
    if remaining > 0:
        agent.learn(remaining, progress=progress, log_dir=run_dir, checkpoint_every=spec.checkpoint_every)
    atomic_write_json(run_dir / TRAINED_FILE, {"interactions": agent.interactions_done,
                                               "seconds_last_session": time.perf_counter() - started})
    return agent


def train_population(specs: Sequence[RunSpec], directory: str | os.PathLike, progress: bool = False,
                     report: Callable[[str], None] | None = None,
                     run_dirs: Sequence[str | os.PathLike] | None = None) -> Any:
    """Train ``specs`` — one training at different seeds — as one
    :class:`~rili.agents.population.Population` into ``directory``, continuing it if it is there;
    return the trained population.

    Each member's training is an ordinary run directory (``run.json``, ``checkpoint.pt``,
    ``progress.csv``, ``trained.json``, as :func:`train` writes it): ``run_dirs`` (one per spec),
    by default ``directory/seed-K``; ``directory/population.json`` records them.
    """
    from rili.agents.population import POPULATION_FILE, Population, check_seeds, member_dir

    specs = list(specs)
    if not specs:
        raise ValueError("a population needs at least one training")
    check_seeds(s.seed for s in specs)
    lead = specs[0]
    for spec in specs[1:]:
        if replace(spec, seed=lead.seed) != lead:
            raise ValueError(f"a population's trainings differ only in their seeds; seed {spec.seed} differs "
                             f"from seed {lead.seed} in more")
    directory = Path(directory)
    dirs = [Path(d) for d in run_dirs] if run_dirs is not None else [member_dir(directory, s.seed) for s in specs]
    if len(dirs) != len(specs):
        raise ValueError(f"run_dirs: one per training ({len(specs)}), got {len(dirs)}")
    for spec, folder in zip(specs, dirs):
        if (folder / RUN_FILE).exists():
            check_run_dir(spec, folder)
    if (directory / POPULATION_FILE).exists():
        population = Population.load(directory)
        if population.seeds != [s.seed for s in specs]:
            raise ValueError(f"{directory} holds a population of seeds {population.seeds}, not "
                             f"{[s.seed for s in specs]}; use another directory")
    elif any((folder / CHECKPOINT_FILE).exists() for folder in dirs):
        # Members trained before (alone, or by a population whose manifest is elsewhere) continue,
        # provided all of them reached the same point.
        from rili.agents import Agent

        try:
            population = Population.from_members([Agent.load(folder / CHECKPOINT_FILE) for folder in dirs])
        except FileNotFoundError as exc:
            raise ValueError(f"some members of {directory} have a checkpoint and some do not ({exc}); "
                             "cannot train them as one population") from None
    else:
        population = Population(lead.env, lead.algorithm, seeds=[s.seed for s in specs],
                                env_kwargs=dict(lead.env_kwargs), **lead.config)
    for spec, folder in zip(specs, dirs):
        atomic_write_json(folder / RUN_FILE, spec.record())
    remaining = max(0, lead.interactions - population.interactions_done)
    if report is not None:
        report(f"training {lead.algorithm} on {lead.env}, seeds {population.seeds}: interactions "
               f"{population.interactions_done} -> {lead.interactions}, into {directory}")
    started = time.perf_counter()
    if remaining > 0:
        population.learn(remaining, progress=progress, log_dir=directory, checkpoint_every=lead.checkpoint_every,
                         member_dirs=dirs)
    for folder in dirs:
        atomic_write_json(folder / TRAINED_FILE, {
            "interactions": population.interactions_done, "seconds_last_session": time.perf_counter() - started,
            "population": population.seeds})
    return population


__all__ = ["RUN_FILE", "TRAINED_FILE", "RunSpec", "check_run_dir", "is_trained", "read_run", "resolved_config", "train",
           "train_population"]
