"""A replay buffer of whole interactions, sampled as windows of consecutive interactions.

Interactions are stored in preallocated tensors (a ring of ``capacity`` interactions). Each
belongs to a *stream* — a run of interactions with one environment, without a reseed — and
knows its position in that stream, so a window never mixes streams: history that lies before
a stream's start enters as zeros, exactly as it does when the agent acts.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from rili.envs.core import InteractionRecord


@dataclass
class Windows:
    """A batch of B sampled interactions ``n`` and what the update needs around them."""

    index: torch.Tensor  # (B,) global indices n
    obs: torch.Tensor  # (B, H, obs_dim): s_t, the observation before step t
    next_obs: torch.Tensor  # (B, H, obs_dim): the observation after step t
    actions: torch.Tensor  # (B, H, act_dim)
    rewards: torch.Tensor  # (B, H), unscaled
    features: torch.Tensor  # (B, F): the encoder's input vector of interaction n
    history: torch.Tensor  # (B, k, F): interactions n-k .. n-1 (zeros before the stream's start)
    next_history: torch.Tensor  # (B, k, F): interactions n-k+1 .. n
    window: torch.Tensor  # (B, k+1, F): interactions n-k .. n; history and next_history are its views
    next_first_obs: torch.Tensor  # (B, obs_dim): s_0 of interaction n+1
    strategy: torch.Tensor  # (B, S): true strategy of n (Oracle only)
    next_strategy: torch.Tensor  # (B, S): true strategy of n+1


class InteractionBuffer:
    """Whole interactions in preallocated tensors.

    Args:
        capacity: interactions kept (the oldest are overwritten).
        horizon, obs_dim, act_dim, strategy_dim: sizes of one interaction.
        reward_scale: multiplies rewards inside the encoder's features.
    """

    def __init__(self, capacity: int, horizon: int, obs_dim: int, act_dim: int, strategy_dim: int,
                 reward_scale: float = 1.0) -> None:
        if capacity < 2:
            raise ValueError(f"buffer capacity must be at least 2 interactions, got {capacity}")
        self.capacity, self.horizon = int(capacity), int(horizon)
        self.obs_dim, self.act_dim, self.strategy_dim = obs_dim, act_dim, strategy_dim
        self.reward_scale = float(reward_scale)
        self.feature_dim = horizon * (obs_dim + act_dim + 1)
        c, h = self.capacity, self.horizon
        self.obs = torch.zeros(c, h, obs_dim)
        self.next_obs = torch.zeros(c, h, obs_dim)
        self.actions = torch.zeros(c, h, act_dim)
        self.rewards = torch.zeros(c, h)
        self.features = torch.zeros(c, self.feature_dim)
        self.strategies = torch.zeros(c, strategy_dim)
        self.partners = torch.zeros(c, dtype=torch.int64)  # index into partner_names
        self.position = torch.zeros(c, dtype=torch.int64)  # position in its stream
        self.partner_names: list[str] = []
        self.total = 0  # interactions ever added; the newest has global index total - 1
        self._stream_length = 0

    def __len__(self) -> int:
        return min(self.total, self.capacity)

    def interaction_features(self, next_obs, actions, rewards) -> torch.Tensor:
        """The encoder's input vector of one interaction (or a batch): states, actions, rewards."""
        next_obs, actions, rewards = (torch.as_tensor(x, dtype=torch.float32) for x in (next_obs, actions, rewards))
        lead = next_obs.shape[:-2]
        return torch.cat([next_obs.reshape(*lead, -1), actions.reshape(*lead, -1),
                          rewards.reshape(*lead, -1) * self.reward_scale], dim=-1)

    def start_stream(self) -> None:
        """The next interaction added begins a new stream (a fresh history)."""
        self._stream_length = 0

    def add(self, record: InteractionRecord) -> None:
        """Append one finished interaction (:class:`~rili.envs.core.InteractionRecord`)."""
        obs, next_obs, actions, rewards = record.obs, record.next_obs, record.actions, record.rewards
        strategy, partner = record.strategy, record.partner
        slot = self.total % self.capacity
        self.obs[slot] = torch.as_tensor(obs, dtype=torch.float32)
        self.next_obs[slot] = torch.as_tensor(next_obs, dtype=torch.float32)
        self.actions[slot] = torch.as_tensor(actions, dtype=torch.float32)
        self.rewards[slot] = torch.as_tensor(rewards, dtype=torch.float32)
        self.features[slot] = self.interaction_features(next_obs, actions, rewards)
        self.strategies[slot] = torch.as_tensor(strategy, dtype=torch.float32)
        if partner not in self.partner_names:
            self.partner_names.append(partner)
        self.partners[slot] = self.partner_names.index(partner)
        self.position[slot] = self._stream_length
        self._stream_length += 1
        self.total += 1

    def recent_history(self, k: int) -> torch.Tensor:
        """Features of the current stream's last k interactions, (k, F), zeros where missing."""
        out = torch.zeros(k, self.feature_dim)
        have = min(k, self._stream_length, len(self))
        for j in range(have):
            out[k - 1 - j] = self.features[(self.total - 1 - j) % self.capacity]
        return out

    def can_sample(self) -> bool:
        return self._valid_starts() is not None

    def _valid_starts(self):
        # n needs n + 1 in the buffer too (the s_0 and latent the critic bootstraps into).
        oldest = max(0, self.total - self.capacity)
        if self.total - 1 - oldest < 1:
            return None
        return oldest, self.total - 2

    def sample(self, batch_size: int, k: int, rng: np.random.Generator) -> Windows:
        """B interactions n drawn uniformly, each with n + 1 in the same stream, and their k-histories."""
        bounds = self._valid_starts()
        if bounds is None:
            raise RuntimeError("the buffer needs at least two consecutive interactions to sample from")
        lo, hi = bounds
        n = rng.integers(lo, hi + 1, size=batch_size)
        slots = n % self.capacity
        nxt = (n + 1) % self.capacity
        bad = self.position[nxt].numpy() != self.position[slots].numpy() + 1
        for _ in range(100):  # n was the last of its stream: redraw (rare)
            if not bad.any():
                break
            n[bad] = rng.integers(lo, hi + 1, size=int(bad.sum()))
            slots, nxt = n % self.capacity, (n + 1) % self.capacity
            bad = self.position[nxt].numpy() != self.position[slots].numpy() + 1
        else:
            raise RuntimeError("no interaction in the buffer is followed by another of its stream")
        slots_t = torch.from_numpy(slots)
        nxt_t = torch.from_numpy(nxt)
        # History of n: n-k .. n-1; of n+1: n-k+1 .. n. Entries before the stream's start are masked.
        offsets = torch.arange(-k, 1)  # (k+1,)
        window = (torch.from_numpy(n)[:, None] + offsets) % self.capacity  # may hold newer data: masked
        feats = self.features[window]  # (B, k+1, F)
        n_t = torch.from_numpy(n)
        present = (self.position[slots_t][:, None] + offsets >= 0) & (n_t[:, None] + offsets >= lo)
        present = present.unsqueeze(-1)
        feats = feats * present
        return Windows(
            index=torch.from_numpy(n),
            obs=self.obs[slots_t],
            next_obs=self.next_obs[slots_t],
            actions=self.actions[slots_t],
            rewards=self.rewards[slots_t],
            features=self.features[slots_t],
            history=feats[:, :k],
            next_history=feats[:, 1:],
            window=feats,
            next_first_obs=self.obs[nxt_t, 0],
            strategy=self.strategies[slots_t],
            next_strategy=self.strategies[nxt_t],
        )

    STATE = ("capacity", "horizon", "obs_dim", "act_dim", "strategy_dim", "reward_scale", "obs", "next_obs", "actions",
             "rewards", "features", "strategies", "partners", "position", "partner_names", "total", "_stream_length")

    def state_dict(self) -> dict:
        return {name: getattr(self, name) for name in self.STATE}

    def load_state_dict(self, state: dict) -> None:
        for key in ("capacity", "horizon", "obs_dim", "act_dim", "strategy_dim"):
            if state[key] != getattr(self, key):
                raise ValueError(f"buffer {key} mismatch: checkpoint has {state[key]}, this agent {getattr(self, key)}")
        for name, value in state.items():
            if name in self.STATE:  # older checkpoints also hold a removed option's "priorities"
                setattr(self, name, value)
