"""RILI-Transfer's bank: ``d`` diverse trajectories picked by k-means from a replay buffer.

The bank is what RILI-Transfer executes with a new partner (a trajectory's actions, open
loop) and what its decoder ranks under the predicted z (:meth:`rili.agents.transfer.Transfer.scores`).
The buffer is the training's (the paper's) or the trained policy's :func:`repertoire`.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any

import numpy as np
import torch

from rili.agents.agent import Agent
from rili.agents.buffer import InteractionBuffer


@dataclass
class TrajectoryBank:
    """``d`` trajectories taken from a buffer; row j is buffer slot ``index[j]``."""

    index: np.ndarray  # (d,) buffer slots, all distinct
    obs: torch.Tensor  # (d, H, obs_dim)
    next_obs: torch.Tensor  # (d, H, obs_dim)
    actions: torch.Tensor  # (d, H, act_dim): what RILI-Transfer executes, open loop
    rewards: torch.Tensor  # (d, H): what they earned with the original partners
    inputs: torch.Tensor  # (d, H * (obs_dim + act_dim)): the decoder's trajectory xi

    def __len__(self) -> int:
        return len(self.index)

    def state_dict(self) -> dict[str, Any]:
        """The bank's arrays by field name (:meth:`from_state_dict` rebuilds it)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @classmethod
    def from_state_dict(cls, state: dict[str, Any]) -> "TrajectoryBank":
        return cls(**state)


REPERTOIRE_STREAM = 20  # interactions from each fresh start: enough for the policy to settle with its partner


def repertoire(agent: Agent, interactions: int, seed: int = 0) -> InteractionBuffer:
    """The trained policy's own interactions with each partner it was trained with, as a buffer.

    ``interactions`` per partner (rounded up to whole streams), with its mean action, no switching, in streams of
    ``REPERTOIRE_STREAM`` interactions from fresh starts (stream s of a partner seeded with ``seed * 1000 + s``).
    Nothing is learned. The training buffer also holds the early, random and exploring interactions; this holds
    what the finished policy does, for every partner, from many starting strategies.
    """
    if interactions < 1:
        raise ValueError(f"repertoire interactions must be at least 1, got {interactions}")
    streams = -(-interactions // REPERTOIRE_STREAM)
    partners = list(agent.env.partners)
    played = InteractionBuffer(len(partners) * streams * REPERTOIRE_STREAM, agent.horizon, agent.obs_dim,
                               agent.act_dim, agent.env.strategy_dim, agent.reward_scale)
    for partner in partners:
        env = agent.make_env(partner=partner, switch_prob=0.0)
        for s in range(streams):
            played.start_stream()
            for record in agent.rollout(env, REPERTOIRE_STREAM, seed=seed * 1000 + s, policy="mean")["records"]:
                played.add(record)
        env.close()
    return played


def build_bank(buffer: InteractionBuffer, size: int, seed: int = 0) -> TrajectoryBank:
    """Pick ``size`` diverse trajectories from ``buffer`` by k-means (the paper uses 10-80).

    k-means runs on the flattened trajectories (states after each step and actions, the
    decoder's input); the bank holds, for each centroid, the nearest buffer trajectory not
    already taken, so every entry is a real, distinct trajectory of the buffer. A buffer with
    fewer than ``size`` interactions gives them all.
    """
    from sklearn.cluster import KMeans  # lazy: scikit-learn is slow to import

    if size < 1:
        raise ValueError(f"bank size must be at least 1, got {size}")
    n = len(buffer)
    if n == 0:
        raise ValueError("the agent's buffer is empty: train it before transferring")
    slots = np.arange(n)  # the filled slots (the ring fills from 0)
    points = Agent.decoder_input(buffer.next_obs[:n], buffer.actions[:n]).double().numpy()
    if n <= size:
        chosen = slots
    else:
        kmeans = KMeans(n_clusters=size, n_init=3, random_state=seed).fit(points)
        distances = kmeans.transform(points)  # (n, size)
        taken: set[int] = set()
        chosen_list = []
        # Centroids whose nearest point is closest choose first; a later one takes its nearest free point.
        for c in np.argsort(distances.min(axis=0)):
            for i in np.argsort(distances[:, c]):
                if int(i) not in taken:
                    taken.add(int(i))
                    chosen_list.append(int(i))
                    break
        chosen = np.array(chosen_list)
    idx = torch.from_numpy(chosen)
    return TrajectoryBank(index=chosen, obs=buffer.obs[idx].clone(), next_obs=buffer.next_obs[idx].clone(),
                          actions=buffer.actions[idx].clone(), rewards=buffer.rewards[idx].clone(),
                          inputs=torch.from_numpy(points[chosen]).float())


def agent_bank(agent: Agent, size: int, seed: int = 0, repertoire_interactions: int = 0) -> TrajectoryBank:
    """``agent``'s bank of ``size``: k-means over its training buffer (``repertoire_interactions`` 0, the paper's)
    or over its :func:`repertoire` of that many interactions per partner, both seeded with ``seed``."""
    source = repertoire(agent, repertoire_interactions, seed) if repertoire_interactions else agent.buffer
    return build_bank(source, size, seed=seed)
