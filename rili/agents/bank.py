"""RILI-Transfer's bank: ``d`` diverse trajectories picked by k-means from a replay buffer.

The bank is what RILI-Transfer executes with a new partner (a trajectory's actions, open
loop) and what its decoder ranks under the predicted z (:meth:`rili.agents.transfer.Transfer.scores`).
The buffer is the training's, as in the paper.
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


def agent_bank(agent: Agent, size: int, seed: int = 0) -> TrajectoryBank:
    """``agent``'s bank of ``size``: k-means over its training buffer, seeded with ``seed``."""
    return build_bank(agent.buffer, size, seed=seed)
