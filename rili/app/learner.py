"""The robot's side of the app: online learners that arrange blocks for a person and adapt.

With a simulated partner one interaction is a single call (``Agent.learn``,
``Transfer.interact``). With a person it has to be split in two, because the person builds
the tower between the robot arranging the blocks and the robot seeing the reward:

1. :meth:`Learner.propose` — predict the person's latent strategy from the last k
   interactions and choose this interaction's block distances;
2. :meth:`Learner.observe` — take the tower the person built, score it with
   :func:`rili.envs.tower.tower_reward` and update online.

The conditions (``CONDITIONS``):

- ``transfer`` — RILI-Transfer on the shipped RILI model (:class:`rili.agents.transfer.Transfer`
  itself): a k-means bank of trajectories from the training buffer, the decoder's predicted
  reward under the predicted z picks one (epsilon greedy early on), the policy stays frozen,
  and the encoder and decoder take Equation 1 steps on the person's interactions only.
- ``sili`` / ``rili`` — the trained SILI / RILI agent keeps learning as it trained: it acts by
  sampling its policy under the predicted z and takes its usual update (encoder, decoder and
  SAC) after every interaction, on its training buffer plus the person's interactions.

A learner's whole state (networks, optimiser moments, buffers, random generators and the
arrangement it is waiting on) is :meth:`Learner.to_bytes`; :meth:`rili.app.models.Models.restore`
rebuilds it exactly, so a server restart continues a person's session as if nothing had happened.
"""

from __future__ import annotations

import io
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np
import torch

from rili.agents.agent import Agent
from rili.agents.bank import TrajectoryBank
from rili.agents.transfer import Transfer, TransferConfig
from rili.envs.core import InteractionRecord
from rili.envs.tower import BLOCK_NAMES, DEFAULT_CLOSENESS, DEFAULT_TARGET, N_BLOCKS, TowerEnv, check_permutation

# v2: a transfer learner's state is Transfer.state_dict() (v1 restated it field by field).
STATE_FORMAT = "rili-app-learner-v2"
PERSON_BUFFER = 1000  # interactions of one person kept by RILI-Transfer (a study has 35)


# ----------------------------------------------------------------- the person
class PersonTowerEnv(TowerEnv):
    """Tower in which a person, not a simulated human, builds the tower.

    Whatever tower the person built from the blocks, there is a fill order that builds exactly
    that tower from these distances (the closest block went to some position, the second
    closest to another, ...). ``build_person`` sets it as the partner's rule for one
    interaction, with ``closeness=0`` so that :class:`TowerEnv` itself rebuilds the person's
    tower — observations, reward and ``info`` come out exactly as with a simulated human.
    """

    def __init__(self, target: Sequence[Any] = DEFAULT_TARGET, observe_tower: bool = False) -> None:
        self.person_fill: tuple[int, ...] = tuple(range(N_BLOCKS))
        super().__init__(partners={"person": self._person_rule}, switch_prob=0.0, target=target,
                         closeness=0.0, observe_tower=observe_tower)

    def _person_rule(self, order: Any, interaction: Any, rng: np.random.Generator) -> tuple[int, ...]:
        return self.person_fill

    def build_person(self, distances: Sequence[float], tower: Sequence[int]) -> tuple[np.ndarray, dict]:
        """Start an interaction in which the person will build ``tower`` from ``distances``."""
        self.person_fill = fill_order_of(distances, tower)
        return self.reset(seed=0)  # nothing carries over: the person's rule is set afresh


def fill_order_of(distances: Sequence[float], tower: Sequence[int]) -> tuple[int, ...]:
    """The fill order with which :func:`~rili.envs.tower.build_tower` (``closeness=0``) builds ``tower``.

    Ranks the blocks as ``build_tower`` does (closest first, exact ties to the lower index) and
    gives, for each rank, the tower position where the person put that block.
    """
    d = [float(x) for x in distances]
    ranked = sorted(range(len(d)), key=d.__getitem__, reverse=True)
    position = {block: p for p, block in enumerate(tower)}
    return tuple(position[block] for block in ranked)


@dataclass
class Proposal:
    """The robot's arrangement for one interaction.

    Attributes:
        distances: how far each block was pushed towards the person (``BLOCK_NAMES`` order;
            fraction of the table depth, 1 = right at the person).
        choice: RILI-Transfer's bank row (``None`` for the other agents).
        explored: whether RILI-Transfer drew that row at random (among its ``TransferConfig.explore_top``
            best-scored) instead of taking the best (``None`` for the other agents).
    """

    distances: list[float]
    choice: int | None = None
    explored: bool | None = None


# ---------------------------------------------------------------- learners
class Learner:
    """An online learner facing one person; see the module docstring.

    Subclasses implement ``_latent``, ``_propose``, ``_learn`` and the state hooks. ``propose`` and
    ``observe`` alternate, starting with ``propose``.
    """

    condition: str

    def __init__(self, agent: Agent) -> None:
        if agent.horizon != 1 or agent.env_name != "rili/Tower-v0":
            raise ValueError(f"the app plays Tower (H = 1); this model is for {agent.env_name}")
        self.agent = agent
        self.env = PersonTowerEnv(target=agent.env.target, observe_tower=agent.env.observe_tower)
        self.interactions_done = 0
        self.pending: dict[str, Any] | None = None  # what propose() chose, until observe()

    @property
    def target(self) -> tuple[int, ...]:
        """The robot's desired tower, block indices bottom to top (never shown to the person)."""
        return self.env.target

    def propose(self) -> Proposal:
        """Arrange the blocks for the next interaction (calling it again returns the same)."""
        if self.pending is None:
            obs, info = self.env.reset(seed=0)  # Tower starts every interaction with the blocks at the robot
            z = self._latent(info)
            plan, choice, explored = self._propose(obs, z)
            distances = np.clip(plan[0], 0.0, 1.0).astype(np.float64)
            self.pending = {"obs": obs, "z": z, "plan": distances[None, :], "choice": choice, "explored": explored}
        p = self.pending
        return Proposal([float(x) for x in p["plan"][0]], p["choice"], p["explored"])

    def observe(self, tower: Sequence[Any]) -> float:
        """The person built ``tower`` (block indices or names, bottom to top): score it, learn; the reward."""
        if self.pending is None:
            raise RuntimeError("observe() before propose(): there is no arrangement to build from")
        tower = check_permutation(tower, "tower")
        p = self.pending
        obs, info = self.env.build_person(p["plan"][0], tower)
        plan = p["plan"]
        record = self.agent.run_interaction(self.env, obs, info, p["z"], policy=lambda _obs, t: plan[t])
        assert record.info["tower"] == tower  # the env rebuilt exactly the person's tower
        self._learn(record)
        self.interactions_done += 1
        self.pending = None
        return record.total_reward

    # hooks
    def _latent(self, info: dict) -> torch.Tensor:
        raise NotImplementedError

    def _propose(self, obs: np.ndarray, z: torch.Tensor) -> tuple[np.ndarray, int | None, bool | None]:
        raise NotImplementedError

    def _learn(self, record: InteractionRecord) -> None:
        raise NotImplementedError

    def _state(self) -> dict[str, Any]:
        raise NotImplementedError

    def _load_state(self, state: dict[str, Any]) -> None:
        raise NotImplementedError

    # state
    def to_bytes(self) -> bytes:
        """Everything needed to continue this learner exactly (see :meth:`rili.app.models.Models.restore`)."""
        state = {"format": STATE_FORMAT, "condition": self.condition, "interactions": self.interactions_done,
                 "pending": self.pending, **self._state()}
        buffer = io.BytesIO()
        torch.save(state, buffer)
        return buffer.getvalue()

    def load_bytes(self, data: bytes) -> None:
        """Restore :meth:`to_bytes` into this learner, freshly made from the same model."""
        try:
            # Our own blobs (numpy generator states inside): the database is the server's own file.
            state = torch.load(io.BytesIO(data), map_location="cpu", weights_only=False)
        except Exception as exc:  # torch raises many kinds for damaged bytes
            raise ValueError(f"the stored learner state is unreadable: {exc}") from None
        if not isinstance(state, dict) or state.get("format") != STATE_FORMAT:
            raise ValueError(f"the stored learner state is not {STATE_FORMAT}")
        if state["condition"] != self.condition:
            raise ValueError(f"the stored learner state is for {state['condition']!r}, not {self.condition!r}")
        self._load_state(state)
        self.interactions_done = state["interactions"]
        self.pending = state["pending"]


class TransferLearner(Learner):
    """RILI-Transfer facing a person: :class:`rili.agents.transfer.Transfer`, its
    :meth:`~rili.agents.transfer.Transfer.choose` before the person builds and its
    :meth:`~rili.agents.transfer.Transfer.observe` after (so with a simulated person it
    reproduces ``Transfer``'s rewards exactly; ``tests/test_app.py`` checks that). The policy is
    never used or changed. Options: :class:`~rili.agents.transfer.TransferConfig`'s defaults,
    as ``rili adapt`` uses them, with at most ``PERSON_BUFFER`` of the person's interactions kept.
    """

    condition = "transfer"

    def __init__(self, agent: Agent, bank: TrajectoryBank, seed: int = 0, config: TransferConfig | None = None) -> None:
        super().__init__(agent)
        config = TransferConfig.make(config, buffer_size=min(agent.config.buffer_size, PERSON_BUFFER))
        self.transfer = Transfer(agent, self.env, config, seed=seed, bank=bank)

    @property
    def bank(self) -> TrajectoryBank:
        return self.transfer.bank

    def _latent(self, info):
        return self.transfer.latent(info)

    def _propose(self, obs, z):
        choice, explored, _ = self.transfer.choose(z)
        return self.transfer.plan(choice), choice, explored

    def _learn(self, record):
        self.transfer.observe(record)

    def _state(self):
        return {"transfer": self.transfer.state_dict()}

    def _load_state(self, state):
        self.transfer.load_state_dict(state["transfer"])


class AgentLearner(Learner):
    """SILI or RILI facing a person: the trained agent goes on learning exactly as ``Agent.learn`` does.

    The person's interactions form a new stream of the agent (:meth:`Agent.begin`, with this
    person's seed: sessions with different seeds explore differently, and no history leaks in
    from training). It acts by its training policy (:meth:`Agent.act`, sampling) under the z
    its encoder predicts from the person's last k interactions, and :meth:`Agent.observe`
    stores each interaction in its buffer and takes its full updates (:attr:`Agent.updates_per_interaction`).
    """

    def __init__(self, agent: Agent, seed: int = 0) -> None:
        super().__init__(agent)
        self.condition = agent.algorithm
        agent.begin(self.env, seed)

    def _latent(self, info):
        return self.agent.next_latent(info)

    def _propose(self, obs, z):
        return self.agent.act(obs, 0, z)[None, :], None, None

    def _learn(self, record):
        self.agent.observe(record)

    def _state(self):
        return {"agent": self.agent.state_dict()}

    def _load_state(self, state):
        self.agent.load_state_dict(state["agent"])


def tower_names(tower: Sequence[int]) -> list[str]:
    """Block indices -> colour names."""
    return [BLOCK_NAMES[b] for b in tower]


def simulate_person(learner: Learner, rule: str = "ends-in", interactions: int = 35, seed: int = 0,
                    closeness: float = DEFAULT_CLOSENESS) -> list[float]:
    """Play ``learner`` against a scripted person who builds by ``rule`` (a name of ``FILL_ORDERS``).

    The person is Tower's simulated human (choosing at random among blocks closer together
    than ``closeness``), seeded by ``seed``; returns the reward of every interaction.
    """
    person = TowerEnv(partners=[rule], switch_prob=0.0, target=learner.target, closeness=closeness)
    person.reset(seed=seed)
    rewards = []
    for i in range(interactions):
        if i:
            person.reset()
        proposal = learner.propose()
        _, _, _, _, info = person.step(np.asarray(proposal.distances))
        rewards.append(learner.observe(info["tower"]))
    return rewards
