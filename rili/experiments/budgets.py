"""How much compute each experiment gets: ``smoke`` (tests), ``quick`` (minutes), ``standard`` (3 000 interactions
per agent under ``default``, Tower 5 000, enough seeds for the statistics), ``paper`` (the paper's scale).

A budget fixes everything that trades time for fidelity: training interactions per
environment, the agents' network sizes and update rate, evaluation interactions, the
upper-bound planner's search, and the lengths of the adaptation runs. The numbers of
``quick`` were measured to fit in 30 minutes on a shared 2-core machine (see docs/results.md).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

from rili.agents.config import enforce_field_types


@dataclass(frozen=True)
class PlannerSettings:
    """The planner that knows the partner (see :mod:`rili.experiments.planner`).

    Attributes:
        grid: grid points per action dimension tried at each step by coordinate ascent.
        sweeps: at most this many passes of coordinate ascent over the steps.
        blocks: lengths of the runs of steps (from each step on) that a grid action is tried over.
        population, iterations, elites: the CEM refinement afterwards (``iterations=0``: none).
        lookahead: interactions planned ahead (the first one is executed, then it replans);
            the later ones are valued per partner strategy and cached.
        interactions: interactions played per dynamics (the upper bound is their mean cost).
        segments: piecewise-constant pieces of an interaction's actions searched over
            (``None``: one per step).
    """

    grid: int = 5
    sweeps: int = 2
    blocks: tuple[int, ...] = (1, 4)
    population: int = 16
    iterations: int = 2
    elites: int = 4
    lookahead: int = 2
    interactions: int = 50
    segments: int | None = None

    def __post_init__(self) -> None:
        enforce_field_types(self)


@dataclass(frozen=True)
class Budget:
    """Every size of the three experiments.

    Attributes:
        name: ``smoke``, ``quick``, ``standard`` or ``paper``.
        train_interactions: training interactions per environment short name.
        agent: :class:`~rili.agents.config.AgentConfig` overrides shared by every algorithm.
        checkpoint_every: interactions between checkpoints of a training.
        eval_interactions: evaluation interactions per dynamics, per environment.
        seeds: training seeds per (environment, algorithm) unless ``--seeds`` says otherwise.
        env_seeds: per environment short name, its seeds where they differ from ``seeds``
            (:meth:`seeds_for`); ``--seeds N`` sets N on every environment.
        planner: per environment, the upper-bound planner's settings.
        adapt_interactions: experiment 2's interactions with the new partner (the paper: 500).
        adapt_runs: experiment 2's runs per method (the paper: 5).
        transfer: options of RILI-Transfer (fields of :class:`~rili.agents.transfer.TransferConfig`).
        study_per_group: simulated participants per group (the paper: 6).
        study_interactions: interactions per participant and condition (the paper: 35).
        study_transfer: RILI-Transfer's options in the user study (default: those of
            :class:`rili.agents.transfer.TransferConfig`, which the app uses with real people too).
        curve_interactions: the learning curves' training interactions per environment.
        curve_agent: their AgentConfig overrides (the paper's network sizes unless smoke).
        curve_marks: evaluation points along each curve.
        curve_eval_interactions: evaluation interactions per partner at each point.
    """

    name: str
    train_interactions: dict[str, int]
    agent: dict[str, Any]
    checkpoint_every: int
    eval_interactions: dict[str, int]
    seeds: int
    planner: dict[str, PlannerSettings]
    adapt_interactions: int
    adapt_runs: int
    transfer: dict[str, Any] = field(default_factory=dict)
    study_per_group: int = 6
    study_interactions: int = 35
    study_transfer: dict[str, Any] = field(default_factory=dict)
    curve_interactions: dict[str, int] = field(default_factory=lambda: dict.fromkeys(
        ("circle", "driving", "robot", "tower"), 3000))
    curve_agent: dict[str, Any] = field(default_factory=lambda: {"threads": 1})
    curve_marks: int = 6
    curve_eval_interactions: int = 190
    env_seeds: dict[str, int] = field(default_factory=dict)

    def seeds_for(self, env: str, seeds: int | None = None) -> int:
        """Training seeds on ``env``: its ``env_seeds`` entry, else ``seeds`` (default: the budget's)."""
        return self.env_seeds.get(env, self.seeds if seeds is None else seeds)

    def seeds_text(self, envs: tuple[str, ...], seeds: int | None = None) -> str:
        """``"3 seed(s)"``, or ``"seeds: circle 10, robot 5"`` where the environments differ."""
        counts = {env: self.seeds_for(env, seeds) for env in envs}
        if len(set(counts.values())) == 1:
            return f"{next(iter(counts.values()))} seed(s)"
        return "seeds: " + ", ".join(f"{env} {n}" for env, n in counts.items())

    def __post_init__(self) -> None:
        enforce_field_types(self)


def _planners(circle: int, driving: int, robot: int) -> dict[str, PlannerSettings]:
    """Planner settings per environment, measured to come within a few percent of hand-made
    policies (greedy chase on Circle, dodge-when-needed on Driving); ``interactions`` each."""
    return {
        # Steps one at a time on a 5 x 5 grid of displacements: the first sweep is a greedy chase.
        "circle": PlannerSettings(grid=5, sweeps=2, blocks=(1,), iterations=2, lookahead=2, interactions=circle),
        # A lane change takes 4 steps of full steering: blocks of 4 steps make it one move.
        "driving": PlannerSettings(grid=9, sweeps=2, blocks=(1, 4), iterations=1, lookahead=3, interactions=driving),
        # 3-D, and each step runs inverse kinematics: 5 pieces of 2 steps, 3 x 3 x 3 grid.
        "robot": PlannerSettings(grid=3, sweeps=2, blocks=(1, 3), iterations=1, lookahead=2, segments=5,
                                 interactions=robot),
    }


_SMALL_NETS = {"hidden": 64, "encoder_hidden": 64, "decoder_hidden": 64}

BUDGETS: dict[str, Budget] = {
    "smoke": Budget(
        name="smoke",
        train_interactions={"circle": 16, "driving": 16, "robot": 16, "tower": 30},
        agent={"hidden": 16, "encoder_hidden": 16, "decoder_hidden": 16, "batch_size": 4, "warmup": 6,
               "updates_per_step": 0.1, "buffer_size": 1000, "threads": 1},
        checkpoint_every=8,
        eval_interactions={"circle": 4, "driving": 4, "robot": 3},
        seeds=1,
        planner={env: PlannerSettings(grid=3, sweeps=1, blocks=(1,), iterations=0, lookahead=1, interactions=2,
                                      segments=2) for env in ("circle", "driving", "robot")},
        adapt_interactions=8,
        adapt_runs=2,
        transfer={"bank_size": 5, "explore_interactions": 4},
        study_per_group=2,
        study_interactions=6,
        study_transfer={"bank_size": 5, "explore_interactions": 4},
        curve_interactions=dict.fromkeys(("circle", "driving", "robot", "tower"), 12),
        curve_agent={"hidden": 16, "encoder_hidden": 16, "decoder_hidden": 16, "batch_size": 4, "warmup": 6,
                     "updates_per_step": 0.1, "buffer_size": 1000, "threads": 1},
        curve_marks=2,
        curve_eval_interactions=3,
    ),
    "quick": Budget(
        name="quick",
        train_interactions={"circle": 1500, "driving": 1500, "robot": 800, "tower": 5000},
        agent={**_SMALL_NETS, "batch_size": 32, "warmup": 20, "updates_per_step": 0.5, "threads": 1},
        checkpoint_every=100,
        eval_interactions={"circle": 300, "driving": 300, "robot": 100},
        seeds=1,
        planner=_planners(30, 30, 10),
        adapt_interactions=250,
        adapt_runs=5,
        transfer={"bank_size": 40, "explore_interactions": 30},
        study_per_group=6,
        study_interactions=35,
    ),
    # 3 000 training interactions per agent on Circle, Driving and Robot, as the shipped models, and 5 000 on Tower
    # (the user study's): its interactions are one step each, and it learns its builders one after another, so that
    # at 3 000 one seed in six still failed one (seed 4, bottom-up 160.0; 4.2 at 5 000, docs/results.md). The paper's
    # networks (no width overrides: the recipe's), the `default` recipe (rili experiment's unless --recipe), the seeds
    # of one training as one population, evaluation as `rili evaluate --interactions 190`. Experiment 1: 10 seeds on
    # Circle and Driving, 5 on Robot; experiment 2: 10 runs of 500 interactions per method, run r from the RILI agent
    # of seed r mod seeds (10 agents on Circle and Driving, 5 on Robot); the user study: 3 trained agents per
    # condition (participant k meets seed k mod 3).
    "standard": Budget(
        name="standard",
        train_interactions={"circle": 3000, "driving": 3000, "robot": 3000, "tower": 5000},
        agent={"threads": 1},
        checkpoint_every=100,
        eval_interactions=dict.fromkeys(("circle", "driving", "robot", "tower"), 190),
        seeds=10,
        env_seeds={"robot": 5, "tower": 3},
        planner=_planners(190, 190, 34),
        adapt_interactions=500,
        adapt_runs=10,
        transfer={"bank_size": 40, "explore_interactions": 50},
        study_per_group=6,
        study_interactions=35,
    ),
    "paper": Budget(
        name="paper",
        train_interactions={"circle": 30_000, "driving": 30_000, "robot": 10_000, "tower": 20_000},
        agent={"threads": 1},  # the paper's networks and one update per step
        checkpoint_every=500,
        # The paper's degrees of freedom imply 10 000, 1 000 and 100 evaluation interactions per method.
        eval_interactions={"circle": 3334, "driving": 334, "robot": 34},
        seeds=3,
        planner=_planners(200, 200, 34),
        adapt_interactions=500,
        adapt_runs=5,
        transfer={"bank_size": 40, "explore_interactions": 50},
        study_per_group=6,
        study_interactions=35,
        curve_interactions={"circle": 30_000, "driving": 30_000, "robot": 10_000, "tower": 20_000},
        curve_marks=10,
    ),
}


def with_precision(budget: Budget, precision: str) -> Budget:
    """``budget`` with every training (the experiments' and the learning curves') under ``precision``
    (``float32``, ``bfloat16`` or ``auto``; ValueError for another)."""
    from rili.agents.precision import check_precision

    precision = check_precision(precision)
    return dataclasses.replace(budget, agent={**budget.agent, "precision": precision},
                               curve_agent={**budget.curve_agent, "precision": precision})


def get_budget(name: str) -> Budget:
    """The budget called ``name``; ValueError naming the accepted ones otherwise."""
    if name not in BUDGETS:
        raise ValueError(f"unknown budget {name!r}; accepted: {', '.join(BUDGETS)}")
    return BUDGETS[name]
