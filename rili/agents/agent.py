"""The ego agent: one SAC core whose policy may be conditioned on a latent strategy.

Reading order: ``__init__`` builds the networks for the configured latent; the interaction
cycle is public — :meth:`Agent.begin` starts a stream of interactions (a new partner, a new
person), :meth:`Agent.reset` starts the next interaction, :meth:`Agent.next_latent` predicts z,
:meth:`Agent.act` chooses each action (:meth:`Agent.run_interaction` plays a whole interaction
with it) and :meth:`Agent.observe` stores the finished interaction and takes the scheduled
updates; :meth:`Agent.learn` is that cycle in a loop, with logging and checkpoints.
:meth:`Agent.update` is the paper's method in one place — the encoder/decoder step on Equation 1, then
SAC on Equation 2, whose critic bootstraps across the boundary of an interaction into the next
interaction's first state and latent strategy (with the recipe's options, such as the previous step's
reward as an input); ``evaluate`` measures cost per partner;
``save``/``load`` hold everything needed to resume.
"""

from __future__ import annotations

import functools
import math
import os
import pickle
import time
from collections import deque
from pathlib import Path
from typing import Any, Callable

import gymnasium as gym
import numpy as np
import torch
import torch.nn.functional as F

import rili.envs
from rili.agents.buffer import InteractionBuffer, Windows
from rili.agents.config import AgentConfig, make_config, saved_config
from rili.agents.diagnostics import buffer_latent_r2
from rili.agents.networks import Actor, Decoder, Encoder, TwinCritic, TypeBelief
from rili.agents.precision import autocast, resolve_precision
from rili.envs.core import InteractionRecord, PartnerEnv
from rili.io import atomic_torch_save

CHECKPOINT_FORMAT = "rili-checkpoint-v1"
PROBE_EVERY = 100  # interactions between measurements of the latent probe while training
# reward_scale=None: the scale until the warm-up's rewards tell it (warm-up acts at random, and the buffer's features
# are recomputed with the derived scale, so nothing learned depends on it)
PROVISIONAL_REWARD_SCALE = 1.0
# ... told after the warm-up, or after this many interactions where the warm-up is longer (or never ends)
SCALE_INTERACTIONS = 20


def derived_reward_scale(rewards: np.ndarray) -> float:
    """``reward_scale=None``'s scale from the rewards seen in warm-up: the power of 100 that brings their mean
    absolute value into [0.1, 10) (1 where every reward is 0).

    Powers of 100, not the exact inverse of the mean: the built-in tasks (mean |r| per step from 12 on Driving to
    520 on Tower under random actions) all keep the 0.01 the recipe was tuned at, and a task whose rewards are
    100 times larger or smaller gets exactly a 100 times smaller or larger scale, so it learns the same."""
    mean = float(np.mean(np.abs(np.asarray(rewards, dtype=np.float64))))
    if not np.isfinite(mean):
        raise ValueError(f"the rewards seen in warm-up are not finite (mean |r| = {mean})")
    if mean == 0.0:
        return 1.0
    j = math.floor((math.log10(mean) + 1.0) / 2.0)
    return 1.0 / 100.0 ** j if j >= 0 else 100.0 ** -j




def in_precision(loss: Callable[..., Any]) -> Callable[..., Any]:
    """A loss method of :class:`Agent` run under the agent's :meth:`~Agent.mixed_precision` (its forward passes in
    bfloat16 where the agent's precision is; float32: exactly the method)."""

    @functools.wraps(loss)
    def run(self: "Agent", *args: Any, **kwargs: Any) -> Any:
        with self.mixed_precision():
            return loss(self, *args, **kwargs)

    return run


class Agent:
    """An ego agent for one environment and one algorithm (``sac``, ``oracle``, ``lili``, ``sili``, ``rili``).

    Args:
        env: a partner environment: an instance of a :class:`~rili.envs.core.PartnerEnv` subclass, or any
            name :func:`rili.envs.env_id` takes (a built-in's short name ``"circle"`` or id, the Gymnasium id of
            a registered PartnerEnv, an entry point ``"package.module:Class"``).
        algorithm: a name in :data:`rili.agents.config.ALGORITHMS`.
        seed: seeds the environment's stream, the network initialisation and all sampling.
        env_kwargs: keyword arguments of the environment named (``partners``, ``switch_prob``, ...).
        recipe: a name in :data:`rili.agents.config.RECIPES`: ``"default"`` (if not given) or
            ``"paper"``, the paper's training recipe exactly.
        **overrides: fields of :class:`~rili.agents.config.AgentConfig`.

    Example::

        agent = Agent("circle", "rili", seed=0)
        agent.learn(2000)
        print(agent.evaluate(interactions=100))
        agent.save("runs/circle-rili/checkpoint.pt")
    """

    def __init__(self, env: str | PartnerEnv = "circle", algorithm: str = "rili", *, seed: int = 0,
                 env_kwargs: dict[str, Any] | None = None, recipe: str | None = None, **overrides: Any) -> None:
        self.algorithm = algorithm
        self.env_name = rili.envs.env_id(env)
        self.config: AgentConfig = make_config(algorithm, recipe, self.env_name, **overrides)
        if isinstance(env, gym.Env):  # an instance: trained as it is, remade from the arguments it was made with
            if env_kwargs:
                raise ValueError("give env_kwargs with an environment's name, not with an instance (it has its own)")
            self.env = env.unwrapped
            if not isinstance(self.env, PartnerEnv):
                raise ValueError(f"{type(self.env).__name__} is not a PartnerEnv; accepted: {rili.envs.ACCEPTED}")
            self.env_kwargs = self.env.init_kwargs()
        else:
            self.env_kwargs = dict(env_kwargs or {})
            self.env = rili.envs.make(self.env_name, **self.env_kwargs)
        self.seed = int(seed)
        cfg = self.config
        if cfg.device.startswith("cuda") and not torch.cuda.is_available():
            raise ValueError(f"device {cfg.device!r} asked for, but torch sees no CUDA device; use device='cpu'")
        if cfg.threads is not None:
            torch.set_num_threads(cfg.threads)
        self.device = torch.device(cfg.device)
        # The update's arithmetic: the precision option, "auto" resolved for this device once, here
        self.precision = resolve_precision(cfg.precision, self.device)
        self.rng = np.random.default_rng(self.seed)  # batches and random actions
        # The policy's noise, drawn on the CPU whatever the device: the same draws on every device,
        # and a checkpoint's generator state that loads on any of them.
        self.torch_rng = torch.Generator().manual_seed(self.seed)

        env = self.env
        self.horizon = env.horizon
        # The discount per step: gamma, or the H-th root of the discount per interaction.
        self.gamma = cfg.gamma if cfg.interaction_discount is None else cfg.interaction_discount ** (1.0 / self.horizon)
        self.obs_dim = env.observation_space.shape[0]
        self.act_dim = env.action_space.shape[0]
        self.action_low = env.action_space.low.astype(np.float64)
        self.action_high = env.action_space.high.astype(np.float64)
        # latent_types: z is a belief over the partner types, where the partners keep their strategies
        self.types = cfg.latent_types if cfg.latent == "learned" and env.fixed_strategies else 0
        self.latent_size = {"none": 0, "oracle": env.strategy_dim,
                            "learned": self.types or cfg.latent_dim}[cfg.latent]
        # state, time within the interaction, latent (and the previous step's reward)
        policy_in = self.obs_dim + 1 + self.latent_size + int(cfg.reward_feedback)
        # z refined within the interaction (refine_latent), where it has steps after its first (a belief over types
        # is not refined)
        self.refines = cfg.latent == "learned" and cfg.refine_latent and self.horizon > 1 and not self.types

        dev = self.device
        with torch.random.fork_rng(devices=[]):  # seeded initialisation, global RNG untouched
            torch.manual_seed(self.seed)
            self.actor, self.critic = (net.to(dev) for net in self._sac_networks(policy_in))
            self.critic_target = self._sac_networks(policy_in, actor=False)[0].to(dev)
            self.buffer = InteractionBuffer(cfg.buffer_size, self.horizon, self.obs_dim, self.act_dim,
                                            env.strategy_dim,
                                            PROVISIONAL_REWARD_SCALE if cfg.reward_scale is None else cfg.reward_scale)
            self.encoder: Encoder | None = None
            self.decoder: Decoder | None = None
            if self.types:  # the decoder of types predicts rewards only (no partner entries)
                self.decoder = Decoder(self.horizon * (self.obs_dim + self.act_dim), 0, self.horizon,
                                       cfg.decoder_hidden, per_step=cfg.per_step_decoder and self.horizon > 1,
                                       obs_dim=self.obs_dim,
                                       hidden_obs=() if cfg.decoder_sees_partner else env.partner_obs,
                                       types=self.types).to(dev)
                self.encoder = TypeBelief(self.decoder, self.obs_dim, self.act_dim, cfg.latent_type_noise).to(dev)
            elif cfg.latent == "learned":
                # An interaction of one step (Tower) is its own step: the step-wise forms would only add a layer.
                stepwise = self.horizon > 1
                self.encoder = Encoder(self.buffer.feature_dim, cfg.latent_dim, cfg.encoder_hidden,
                                       refine=self.refines,
                                       steps=(self.horizon, self.obs_dim, self.act_dim)
                                       if cfg.encoder_per_step and stepwise else None).to(dev)
                self.decoder = Decoder(self.horizon * (self.obs_dim + self.act_dim), cfg.latent_dim, self.horizon,
                                       cfg.decoder_hidden, per_step=cfg.per_step_decoder and stepwise,
                                       obs_dim=self.obs_dim,
                                       hidden_obs=() if cfg.decoder_sees_partner else env.partner_obs,
                                       predicted_obs=env.partner_obs if cfg.partner_prediction_weight > 0 else (),
                                       dynamics_in=self.buffer.feature_dim if cfg.latent_dynamics_weight > 0 else 0
                                       ).to(dev)
        self.critic_target.load_state_dict(self.critic.state_dict())
        self.critic_target.requires_grad_(False)
        self.log_alpha = torch.tensor(math.log(cfg.alpha), device=dev, requires_grad=True)
        # -dim(A), either against the log-probability in the action box (the paper's) or in [-1, 1]^d.
        self.target_entropy = -float(self.act_dim)
        if cfg.entropy_target == "normalized":
            self.target_entropy += float(np.log((self.action_high - self.action_low) / 2).sum())
        # fused: one kernel updates all of an optimiser's tensors (the same Adam, not one loop per tensor).
        adam = dict(fused=True)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=cfg.lr, **adam)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=cfg.lr, **adam)
        self.alpha_opt = torch.optim.Adam([self.log_alpha], lr=cfg.lr, **adam)

        if cfg.latent == "learned":
            latent_params = [*self.encoder.parameters(), *self.decoder.parameters()]
            self.latent_opt = torch.optim.Adam(latent_params, lr=cfg.latent_lr, **adam)

        h = self.horizon
        self._time = (torch.arange(h, device=dev, dtype=torch.float32) / h).view(1, h, 1)
        # After step t the next state is s_{t+1}; after the last step it is s_0 of the next interaction.
        self._next_time = torch.cat([torch.arange(1, h, device=dev), torch.zeros(1, device=dev)]).view(1, h, 1) / h
        # refine_latent: row t of _prefix_mask keeps the features of an interaction's steps before t (the
        # layout of InteractionBuffer.interaction_features: H states, H actions, H rewards); row t of
        # _future_mask marks the rewards z_t must predict, those of steps t .. H - 1.
        steps = torch.arange(h, device=dev)
        step_of_feature = torch.cat([steps.repeat_interleave(self.obs_dim), steps.repeat_interleave(self.act_dim),
                                     steps])
        self._prefix_mask = (step_of_feature.view(1, -1) < steps.view(-1, 1)).float()  # (H, F)
        if not cfg.decoder_sees_partner:  # nor does U: what the partner does must come from z, not its state
            partner = [t * self.obs_dim + i for t in range(h) for i in env.partner_obs]
            self._prefix_mask[:, partner] = 0.0
        self._future_mask = (steps.view(1, -1) >= steps.view(-1, 1)).float()  # (H, H): [t, j] = j >= t
        # partner_prediction_weight: the state entries the decoder also predicts (the partner's), as targets
        # scaled from their observation box to [-1, 1] (Driving's partner y spans 7 .. 17: unscaled, its error
        # would outweigh the rest)
        self._predicted_obs = torch.tensor(env.partner_obs, dtype=torch.long, device=dev)
        box = env.observation_space
        low, high = (torch.as_tensor(np.asarray(x, dtype=np.float32)[list(env.partner_obs)], device=dev)
                     for x in (box.low, box.high))
        self._predicted_center, self._predicted_scale = (high + low) / 2, (high - low).clamp_min(1e-6) / 2
        self.interactions_done = 0
        self.updates_done = 0
        self._update_credit = 0.0
        self._started = False  # whether the current stream has begun (env reset with the stream's seed)
        self._random_interaction = False  # random_interactions: the interaction under way is played at random
        self._stream_seed = self.seed  # the seed the current stream's first reset uses

    # ----------------------------------------------------------------- acting
    def _policy_input(self, obs: torch.Tensor, t: int, z: torch.Tensor, prev_reward: float) -> torch.Tensor:
        features = [obs, torch.full((1,), t / self.horizon, device=self.device), z]
        if self.config.reward_feedback:
            features.append(torch.full((1,), prev_reward * self.reward_scale, device=self.device))
        return torch.cat(features).unsqueeze(0)

    @torch.no_grad()
    def decoder_latent(self, history: torch.Tensor) -> torch.Tensor:
        """z of the encoder that the decoder is trained with, from a k-history (k, F): what scores
        trajectories by the rewards the decoder predicts (RILI-Transfer)."""
        return self.encoder(history.to(self.device).unsqueeze(0))[0]

    @torch.no_grad()
    def latent(self, history: torch.Tensor, info: dict) -> torch.Tensor:
        """z for the interaction about to start: from the k-history (k, F) or the true strategy."""
        if self.config.latent == "learned":
            return self.encoder(history.to(self.device).unsqueeze(0))[0]
        if self.config.latent == "oracle":
            return torch.as_tensor(info["strategy"], dtype=torch.float32, device=self.device)
        return torch.zeros(0, device=self.device)

    @torch.no_grad()
    def predict(self, obs: np.ndarray, t: int, z: torch.Tensor, deterministic: bool = True,
                prev_reward: float = 0.0) -> np.ndarray:
        """The policy's action for observation ``obs`` at step ``t`` of an interaction with latent
        ``z``; ``prev_reward`` is the reward of step t - 1 (0 at t = 0), seen if ``reward_feedback``."""
        x = self._policy_input(torch.as_tensor(obs, dtype=torch.float32, device=self.device), t, z, prev_reward)
        a = self.actor.mean_action(x) if deterministic else self.actor.sample(x, self.torch_rng)[0]
        return a[0].cpu().numpy().astype(np.float64)

    @torch.no_grad()
    def action_values(self, obs: np.ndarray, t: int, z: torch.Tensor, actions: torch.Tensor,
                      prev_reward: float = 0.0) -> torch.Tensor:
        """The critics' value (the smaller of the two) of each of ``actions`` (N, A) at step ``t`` of an
        interaction with latent ``z``, from observation ``obs``: (N,)."""
        x = self._policy_input(torch.as_tensor(obs, dtype=torch.float32, device=self.device), t, z, prev_reward)
        actions = torch.as_tensor(actions, dtype=torch.float32, device=self.device)
        return self.critic(x.expand(len(actions), -1), actions).amin(0)

    @property
    def updates_per_interaction(self) -> float:
        """Gradient updates per interaction once training has begun: ``updates_per_step`` x H, at least
        ``min_updates_per_interaction`` (a fraction is carried over to the next interaction)."""
        cfg = self.config
        return max(cfg.updates_per_step * self.horizon, cfg.min_updates_per_interaction)

    def training_policy(self) -> str:
        """How the agent acts while it learns: ``"random"`` during warmup (and in the interactions that
        ``random_interactions`` draws), ``"sample"`` otherwise."""
        return "random" if self.interactions_done < self.config.warmup or self._random_interaction else "sample"

    def act(self, obs: np.ndarray, t: int, z: torch.Tensor, policy: str | None = None,
            prev_reward: float = 0.0) -> np.ndarray:
        """The action at step ``t`` of an interaction with latent ``z``: every action the agent takes comes from here.

        ``policy`` is ``"sample"`` (the stochastic policy), ``"mean"`` (its mean action),
        ``"random"`` (uniform over the action box) or ``None`` (:meth:`training_policy`);
        ``prev_reward``: the reward of step t - 1 of this interaction (0 at t = 0).
        """
        policy = self.training_policy() if policy is None else policy
        if policy == "random":
            return self.rng.uniform(self.action_low, self.action_high)
        if policy not in ("sample", "mean"):
            raise ValueError(f"unknown policy {policy!r}; accepted: sample, mean, random (or a callable)")
        return self.predict(obs, t, z, deterministic=(policy == "mean"), prev_reward=prev_reward)

    def run_interaction(self, env: PartnerEnv, obs: np.ndarray, info: dict, z: torch.Tensor,
                        policy: str | Callable[[np.ndarray, int], np.ndarray] | None = None,
                        frames: list | None = None) -> InteractionRecord:
        """Step ``env`` through one interaction from ``obs`` (and the ``info`` it began with).

        ``policy`` is one of :meth:`act`'s, or a callable ``(obs, t) -> action`` (a plan
        executed open loop). Appends a rendered frame after every step to ``frames`` if given.
        """
        h = self.horizon
        observations, next_obs = np.zeros((h, self.obs_dim)), np.zeros((h, self.obs_dim))
        actions, rewards = np.zeros((h, self.act_dim)), np.zeros(h)
        last_info = info
        reward = 0.0
        refine = self.encoder is not None and self.encoder.refine is not None and not callable(policy)
        for t in range(h):
            z_t = self.refined_latent(z, t, next_obs, actions, rewards) if refine and t else z
            action = policy(obs, t) if callable(policy) else self.act(obs, t, z_t, policy, prev_reward=reward)
            next_o, reward, _, _, last_info = env.step(action)
            observations[t], actions[t], rewards[t] = obs, np.clip(action, self.action_low, self.action_high), reward
            next_obs[t] = next_o
            obs = next_o
            if frames is not None:
                frames.append(env.render())
        return InteractionRecord(obs=observations, next_obs=next_obs, actions=actions, rewards=rewards,
                                 strategy=info["strategy"], partner=info["partner"], info=last_info)

    @torch.no_grad()
    def refined_latent(self, z: torch.Tensor, t: int, next_obs: np.ndarray, actions: np.ndarray,
                       rewards: np.ndarray) -> torch.Tensor:
        """z_t (``refine_latent``): the interaction's z refined from its steps before t, whose states
        after them, actions and rewards are the first t rows of the (H, .) arrays (the rest unread)."""
        prefix = self.buffer.interaction_features(next_obs, actions, rewards).to(self.device) * self._prefix_mask[t]
        return self.encoder.refined(z, prefix, self._time[0, t])

    # --------------------------------------------------------------- learning
    def begin(self, env: PartnerEnv | None = None, seed: int | None = None) -> None:
        """Start a new stream of interactions, e.g. with a new partner or a new person.

        The agent plays ``env`` from now on (default: its own), its buffer starts a fresh
        history (what came before never enters the encoder's window), and the next
        :meth:`reset` resets ``env`` with ``seed``. A ``seed`` also reseeds the agent's own
        random streams (random actions, batches, the policy's noise), so that streams with
        different seeds explore differently; without one they continue, and the stream is
        seeded with the agent's seed. Networks, buffer contents and counters are kept.
        """
        if env is not None:
            self.env = env
        if seed is not None:
            self.rng = np.random.default_rng(seed)
            self.torch_rng.manual_seed(seed)
        self._stream_seed = self.seed if seed is None else int(seed)
        self._started = False
        self.buffer.start_stream()

    def reset(self) -> tuple[np.ndarray, dict]:
        """Start the agent's next interaction: ``env.reset()``, seeded at the first of a stream
        (and, with ``random_interactions``, draw whether it is played at random; with ``fresh_history``,
        whether the buffer's history starts afresh here, and with ``fresh_partner`` the partner too)."""
        cfg = self.config
        p = cfg.random_interactions
        draw = bool(p) and self.interactions_done >= cfg.warmup
        self._random_interaction = draw and self.rng.random() < p
        if cfg.fresh_history and self._started and self.interactions_done >= cfg.warmup \
                and self.rng.random() < cfg.fresh_history:
            self.buffer.start_stream()  # the encoder's history restarts from zeros
            if cfg.fresh_partner:  # and meets a partner drawn afresh, as an evaluation does (else it carries on)
                return self.env.reset(seed=int(self.rng.integers(2**31 - 1)))
        if not self._started:
            self.buffer.start_stream()
            self._started = True
            return self.env.reset(seed=self._stream_seed)
        return self.env.reset()

    def next_latent(self, info: dict) -> torch.Tensor:
        """z for the interaction about to start, from the current stream's last k interactions."""
        return self.latent(self.buffer.recent_history(self.config.history), info)

    def observe(self, record: InteractionRecord) -> dict[str, float]:
        """Learn from a finished interaction: store it, count it, and take the updates now due.

        Updates begin after warmup, once the buffer holds a window, at ``updates_per_step``
        per environment step but at least ``min_updates_per_interaction`` per interaction (the
        fraction carried over to the next interaction). Returns the
        mean of each loss over the updates taken (empty if none).
        """
        n = self.store(record)
        sums: dict[str, torch.Tensor] = {}
        for _ in range(n):
            for key, value in self.update().items():
                sums[key] = sums.get(key, 0.0) + value
        return {key: float(value) / n for key, value in sums.items()} if n else {}

    def store(self, record: InteractionRecord) -> int:
        """Add a finished interaction to the buffer and count it; return the number of updates
        now due (:meth:`observe` takes them; a :class:`~rili.agents.population.Population` takes
        its members' together)."""
        cfg = self.config
        self.buffer.add(record)
        self.interactions_done += 1
        if cfg.reward_scale is None and self.interactions_done == min(max(cfg.warmup, 1), SCALE_INTERACTIONS):
            self.set_reward_scale(derived_reward_scale(self.buffer.rewards[:len(self.buffer)].numpy()))
        if self.interactions_done <= cfg.warmup or not self.buffer.can_sample():
            return 0
        self._update_credit += self.updates_per_interaction
        n = int(self._update_credit)
        self._update_credit -= n
        return n

    @property
    def reward_scale(self) -> float:
        """What rewards are multiplied by before they enter the losses and the networks' inputs: the config's
        ``reward_scale``, or where it is None the one derived from the warm-up's rewards (recorded in checkpoints)."""
        return self.buffer.reward_scale

    def set_reward_scale(self, scale: float) -> None:
        """Use ``scale`` from now on; the buffer's stored features are recomputed with it."""
        buffer = self.buffer
        buffer.reward_scale = float(scale)
        n = len(buffer)
        buffer.features[:n] = buffer.interaction_features(buffer.next_obs[:n], buffer.actions[:n], buffer.rewards[:n])

    def _sac_networks(self, policy_in: int, actor: bool = True) -> list[torch.nn.Module]:
        """A new actor (if ``actor``) and twin critic on the CPU, drawn from torch's global generator in that order."""
        cfg = self.config
        nets: list[torch.nn.Module] = []
        if actor:
            nets.append(Actor(policy_in, self.act_dim, cfg.hidden, self.action_low, self.action_high))
        return nets + [TwinCritic(policy_in, self.act_dim, cfg.hidden, cfg.critic_layer_norm)]

    def learn(self, interactions: int, progress: bool = True, log_dir: str | os.PathLike | None = None,
              checkpoint_every: int | None = None, callback: Callable[["Agent", dict], None] | None = None) -> "Agent":
        """Train for ``interactions`` more interactions: :meth:`reset`, :meth:`next_latent`,
        :meth:`run_interaction`, :meth:`observe`, in a loop.

        Args:
            progress: show a progress bar with the running cost.
            log_dir: write ``progress.csv`` and TensorBoard events there (the losses, and every
                ``PROBE_EVERY`` interactions the latent probe's R^2), and checkpoints
                (``checkpoint.pt``) every ``checkpoint_every`` interactions and at the end.
            callback: called after every interaction with ``(agent, row)``.
        """
        from rili.logs import RunLog  # lazy: TensorBoard's import is slow

        if interactions < 0:
            raise ValueError(f"interactions must be >= 0, got {interactions}")
        if checkpoint_every is not None and checkpoint_every < 1:
            raise ValueError(f"checkpoint_every must be >= 1, got {checkpoint_every}")
        log = RunLog(log_dir, resume_at=self.interactions_done) if log_dir is not None else None
        bar = None
        if progress:
            from tqdm.auto import tqdm
            bar = tqdm(total=interactions, desc=f"{self.algorithm} on {self.env_name}", unit="int")
        recent_costs: deque[float] = deque(maxlen=50)
        try:
            for _ in range(interactions):
                started = time.perf_counter()
                obs, info = self.reset()
                record = self.run_interaction(self.env, obs, info, self.next_latent(info))
                losses = self.observe(record)
                recent_costs.append(record.cost)
                row = self.progress_row(record, losses, time.perf_counter() - started)
                if log is not None:
                    log.write(row)
                if callback is not None:
                    callback(self, row)
                if bar is not None:
                    bar.update(1)
                    bar.set_postfix(cost=f"{np.mean(recent_costs):.1f}")
                if log is not None and checkpoint_every and self.interactions_done % checkpoint_every == 0:
                    log.flush()
                    self.save(Path(log_dir) / "checkpoint.pt")
        finally:
            if bar is not None:
                bar.close()
            if log is not None:
                log.close()
        if log_dir is not None:
            self.save(Path(log_dir) / "checkpoint.pt")
        return self

    def progress_row(self, record: InteractionRecord, losses: dict[str, float], seconds: float) -> dict[str, Any]:
        """The training log's row for the interaction just observed (every ``PROBE_EVERY``
        interactions with the latent probe's R^2: how well z knows the partner's true strategy)."""
        row = {"interaction": self.interactions_done, "partner": record.partner, "cost": record.cost,
               "seconds": seconds, **losses}
        if self.encoder is not None and self.interactions_done % PROBE_EVERY == 0:
            row["latent_r2"] = buffer_latent_r2(self)
        return row

    @staticmethod
    def decoder_input(next_obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """The decoder's trajectory xi: (B, H, obs) states and (B, H, act) actions flattened to (B, H * (obs + act))."""
        b = next_obs.shape[0]
        return torch.cat([next_obs.reshape(b, -1), actions.reshape(b, -1)], dim=-1)

    @in_precision
    def latent_loss(self, window: torch.Tensor, next_obs: torch.Tensor, actions: torch.Tensor, rewards: torch.Tensor,
                    refine_at: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Equation 1: the decoder's squared error on an interaction's (scaled) rewards under z^n.

        Returns the loss, z^n and z^{n+1} (the latter without a graph: a bootstrap target). With
        ``refine_latent``, z^n is per step, (B, H, latent): z_t refined from the interaction's first t
        steps, and z_t's error counts on the rewards of steps t .. H - 1. The loss then scores z_0 and,
        of each window b, one refined z_t with t = ``refine_at[b]`` (in 1 .. H - 1, drawn uniformly by the
        caller), weighted by H - 1: its mean over the draws is the error of every z_t on every reward
        still to come, at 2 of the H decoder passes that takes. With ``partner_prediction_weight``, each
        step's error also counts, at that weight, the decoder's on the partner's entries of its next state.
        With ``latent_types`` the loss is instead the windows' negative log marginal likelihood under the
        types (:meth:`~rili.agents.networks.TypeBelief.window_nll`), and z^n, z^{n+1} are beliefs."""
        if self.types:  # the partner types' mixture likelihood of the whole window, not Equation 1
            return self.encoder.nll_and_pair(window)
        z, z_next = (v.float() for v in self.encoder.pair(window))  # z^n, z^{n+1} (no gradient: a target)
        xi = self.decoder_input(next_obs, actions)
        dynamics = (self.config.latent_dynamics_weight * self.latent_dynamics_error(z, window[:, -1], z_next)
                    if self.decoder.dynamics is not None else 0.0)
        if not self.refines:
            if not self.decoder.predicted:
                return F.mse_loss(self.decoder(xi, z).float(), rewards) + dynamics, z, z_next
            return self.step_errors(xi, z, rewards, next_obs).mean() + dynamics, z, z_next
        if refine_at is None:
            raise ValueError("refine_latent's loss needs refine_at, the refined step scored in each window")
        b, h = xi.shape[0], self.horizon
        prefixes = window[:, -1].unsqueeze(1) * self._prefix_mask[1:]  # interaction n's first 1 .. H - 1 steps
        later = self.encoder.refined(z.unsqueeze(1).expand(b, h - 1, z.shape[-1]), prefixes,
                                     self._time[:, 1:].expand(b, h - 1, 1)).float()
        zs = torch.cat([z.unsqueeze(1), later], dim=1)  # (B, H, latent): z_0 = z
        z_t = zs.take_along_dim(refine_at.view(b, 1, 1), dim=1)  # (B, 1, latent)
        scored = torch.cat([z.unsqueeze(1), z_t], dim=1)  # (B, 2, latent): z_0 and the drawn z_t
        errors = self.step_errors(xi.unsqueeze(1).expand(b, 2, xi.shape[-1]), scored, rewards.unsqueeze(1),
                                  next_obs.unsqueeze(1))  # (B, 2, H)
        weights = torch.stack([torch.ones_like(errors[:, 0]), self._future_mask[refine_at] * (h - 1)], dim=1)
        return (errors * weights).sum() / (b * self._future_mask.sum()) + dynamics, zs, z_next

    def latent_dynamics_error(self, z: torch.Tensor, features: torch.Tensor, z_next: torch.Tensor) -> torch.Tensor:
        """``latent_dynamics_weight``'s term: the squared error of the decoder's prediction of z^{n+1} (``z_next``, a
        target without a graph) from z^n and interaction n's ``features``, over the variance of z^{n+1} in the batch
        (one minus an R^2), so that no scale of z makes it small: only a z^n that knows how the partner responds to
        the interaction does. The variance has a floor of 0.1 (a trained Circle z varies by about 2): a new encoder's z
        barely varies (1e-4), and the term must not outweigh the rewards' before z says anything."""
        error = (self.decoder.next_latent(z, features).float() - z_next).square().sum(-1).mean()
        return error / z_next.var(0).sum().clamp_min(0.1)

    def step_errors(self, xi: torch.Tensor, z: torch.Tensor, rewards: torch.Tensor,
                    next_obs: torch.Tensor) -> torch.Tensor:
        """The decoder's squared error at each step (..., H) under z: its reward's, plus, with
        ``partner_prediction_weight``, that weight times the mean error on the partner's entries of the
        next state (``next_obs`` (..., H, obs); scaled from the observation box to [-1, 1])."""
        predicted_rewards, predicted_obs = (v.float() for v in self.decoder.predict(xi, z))
        errors = (predicted_rewards - rewards).square()
        if self.decoder.predicted:
            partner = (next_obs.index_select(-1, self._predicted_obs) - self._predicted_center) / self._predicted_scale
            errors = errors + self.config.partner_prediction_weight * (predicted_obs - partner).square().mean(-1)
        return errors

    def refine_steps(self, windows: int) -> torch.Tensor | None:
        """The refined step that :meth:`latent_loss` scores in each of ``windows`` windows, uniform in
        1 .. H - 1 (from the agent's torch stream); None where z is not refined."""
        if not self.refines:
            return None
        return torch.randint(1, self.horizon, (windows,), generator=self.torch_rng).to(self.device)

    def latent_update(self, w: Windows) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """One Adam step of Equation 1 on the encoder and decoder from windows ``w``.

        Returns z of interactions n and n + 1 (detached) and the loss; RILI-Transfer calls this alone.
        """
        dev = self.device
        latent_loss, z, z_next = self.latent_loss(w.window.to(dev), w.next_obs.to(dev), w.actions.to(dev),
                                                  w.rewards.to(dev) * self.reward_scale,
                                                  self.refine_steps(len(w.window)))
        self.latent_opt.zero_grad(set_to_none=True)
        latent_loss.backward()
        self.latent_opt.step()
        return z.detach(), z_next.detach(), latent_loss.detach()

    @in_precision
    def critic_loss(self, x: torch.Tensor, a: torch.Tensor, x_next: torch.Tensor, rewards: torch.Tensor,
                    noise_next: torch.Tensor, alpha: torch.Tensor) -> torch.Tensor:
        """Equation 2's critic loss over transitions (x, a, r, x'): the squared soft Bellman error of
        both Q-networks, whose target takes the target critics' minimum at a' ~ pi(x') (drawn with
        ``noise_next``)."""
        with torch.no_grad():
            a_next, logp_next = self.actor.sample(x_next, noise=noise_next)
            q_next = self.critic_target(x_next, a_next).float().amin(0)  # the twin critics' minimum
            target = rewards + self.gamma * (q_next - alpha * logp_next)
        q = self.critic(x, a).float()  # (2, B * H): both critics in one batched pass
        return (q - target).square().mean(-1).sum()  # MSE of Q1 plus MSE of Q2

    @in_precision
    def actor_loss(self, x: torch.Tensor, noise: torch.Tensor, alpha: torch.Tensor,
                   log_alpha: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """SAC's actor loss at a ~ pi(x) (drawn with ``noise``) and the loss of the temperature
        ``log_alpha`` (whose value, detached, is ``alpha``).

        The critic's weights get no gradient here (only the actions do), and the two losses touch
        disjoint parameters, so one backward pass of their sum serves both."""
        a_new, logp = self.actor.sample(x, noise=noise)
        actor_loss = (alpha * logp - self.critic(x, a_new, grad_weights=False).float().amin(0)).mean()
        alpha_loss = -(log_alpha * (logp.detach() + self.target_entropy)).mean()
        return actor_loss, alpha_loss

    def transition_inputs(self, w: Windows, z: torch.Tensor, z_next: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The policy's and critics' inputs x_t and x_{t+1} for every step of the B interactions in
        ``w``, (B * H, in) each: x_t = (s_t, t / H, z^n[, r_{t-1}]); after an interaction's last step
        the next input is the next interaction's (s_0, 0, z^{n+1}[, 0]), so the critic bootstraps
        across the boundary. ``z`` is (B, latent), or (B, H, latent) per step (``refine_latent``)."""
        b, h, dev = w.obs.shape[0], self.horizon, self.device
        zs = z if z.dim() == 3 else z.unsqueeze(1).expand(b, h, z.shape[-1])  # per step (refine_latent) or not
        x = [w.obs.to(dev), self._time.expand(b, h, 1), zs]
        x_next = [
            torch.cat([w.next_obs[:, :-1].to(dev), w.next_first_obs.to(dev).unsqueeze(1)], dim=1),
            self._next_time.expand(b, h, 1),
            torch.cat([zs[:, 1:], z_next.unsqueeze(1)], dim=1),  # z_{t+1}; after the last step z^{n+1}
        ]
        if self.config.reward_feedback:  # the reward of the step before (0 at an interaction's first step)
            seen = w.rewards.to(dev) * self.reward_scale
            x.append(F.pad(seen[:, :-1], (1, 0)).unsqueeze(-1))
            x_next.append(torch.cat([seen[:, :-1], torch.zeros(b, 1, device=dev)], dim=1).unsqueeze(-1))
        return torch.cat(x, dim=-1).reshape(b * h, -1), torch.cat(x_next, dim=-1).reshape(b * h, -1)

    def sample_windows(self) -> Windows:
        """An update's batch of windows, drawn uniformly from the buffer."""
        return self.buffer.sample(self.config.batch_size, self.config.history, self.rng)

    def mixed_precision(self) -> Any:
        """The context of the update's forward passes: bfloat16 autocast where :attr:`precision` is ``bfloat16``,
        nothing for ``float32`` (:func:`rili.agents.precision.autocast`). :meth:`latent_loss`, :meth:`critic_loss`
        and :meth:`actor_loss` run in it (alone, or vmapped by a population), cast the networks' outputs to float32
        before they reduce them, and return float32 losses; the backward passes and optimiser steps run outside."""
        return autocast(self.precision, self.device)

    def update(self) -> dict[str, torch.Tensor]:
        """One gradient update on a batch of windows of k + 1 consecutive interactions."""
        cfg, h, dev = self.config, self.horizon, self.device
        w = self.sample_windows()
        b = cfg.batch_size
        actions, rewards = w.actions.to(dev), w.rewards.to(dev) * self.reward_scale
        stats: dict[str, torch.Tensor] = {}

        # 1. The latent strategy of interaction n and of n + 1 (Equation 1 trains E and D).
        if cfg.latent == "learned":
            z, z_next, stats["decoder_loss"] = self.latent_update(w)
        elif cfg.latent == "oracle":
            z, z_next = w.strategy.to(dev), w.next_strategy.to(dev)
        else:
            z = z_next = torch.zeros(b, 0, device=dev)
        if cfg.stability_weight > 0:  # SILI: reward a latent strategy that stays put
            rewards = rewards.clone()
            z_start = z[:, 0] if z.dim() == 3 else z  # the interaction's own z, before refining
            rewards[:, -1] -= cfg.stability_weight * (z_next - z_start).pow(2).sum(-1)

        # 2. SAC on every step of interaction n (Equation 2).
        x, x_next = self.transition_inputs(w, z, z_next)
        a = actions.reshape(b * h, -1)
        alpha = self.log_alpha.exp().detach()
        noise_next = torch.randn((b * h, self.act_dim), generator=self.torch_rng).to(dev)
        critic_loss = self.critic_loss(x, a, x_next, rewards.reshape(-1), noise_next, alpha)
        self.critic_opt.zero_grad(set_to_none=True)
        critic_loss.backward()
        self.critic_opt.step()

        noise = torch.randn((b * h, self.act_dim), generator=self.torch_rng).to(dev)
        actor_loss, alpha_loss = self.actor_loss(x, noise, alpha, self.log_alpha)
        self.actor_opt.zero_grad(set_to_none=True)
        self.alpha_opt.zero_grad(set_to_none=True)
        (actor_loss + alpha_loss if cfg.autotune_alpha else actor_loss).backward()
        self.actor_opt.step()
        if cfg.autotune_alpha:
            self.alpha_opt.step()

        with torch.no_grad():
            torch._foreach_lerp_(list(self.critic_target.parameters()), list(self.critic.parameters()), cfg.tau)
        self.updates_done += 1
        stats.update(critic_loss=critic_loss.detach(), actor_loss=actor_loss.detach(), alpha=alpha)
        return stats

    # ------------------------------------------------------------- evaluation
    def evaluate(self, partners: list[str] | None = None, interactions: int = 100, seed: int = 12345,
                 deterministic: bool = True) -> dict[str, dict[str, Any]]:
        """Mean cost per interaction against each partner, with no switching and a fresh history.

        Returns ``{partner: {"mean_cost", "sem", "n", "costs", "latents", "strategies"}}``; the cost
        is the negative reward of a whole interaction, as in the paper; ``latents`` and
        ``strategies`` (one row per interaction) feed :func:`rili.agents.diagnostics.probe_r2`.
        Nothing is learned.
        """
        if interactions < 1:
            raise ValueError(f"interactions must be >= 1, got {interactions}")
        results = {}
        for name in partners or list(self.env.partners):
            env = self.make_env(partner=name, switch_prob=0.0)
            played = self.rollout(env, interactions, seed=seed, policy="mean" if deterministic else "sample")
            env.close()
            costs = played["costs"]
            results[name] = {"mean_cost": float(np.mean(costs)),
                             "sem": float(np.std(costs, ddof=1) / math.sqrt(len(costs))) if len(costs) > 1 else 0.0,
                             "n": len(costs), "costs": costs,
                             "latents": np.stack(played["latents"]).tolist(),
                             "strategies": np.stack(played["strategies"]).tolist()}
        return results

    def make_env(self, partner: str | None = None, **overrides: Any) -> PartnerEnv:
        """A new environment like the training one; ``partner`` alone in its pool if given."""
        kwargs = {**self.env_kwargs, **overrides}
        if partner is not None:
            pool = self.env.partners
            if partner in pool:
                kwargs["partners"] = {partner: pool[partner]}
            elif partner in self.env.builtin_partners():
                kwargs["partners"] = [partner]
            else:
                raise ValueError(f"unknown partner {partner!r}; accepted: "
                                 f"{', '.join(dict.fromkeys([*pool, *self.env.builtin_partners()]))}")
        return rili.envs.make(self.env_name, **kwargs)

    def rollout(self, env: PartnerEnv, interactions: int, seed: int | None = None,
                policy: str = "mean", render: bool = False) -> dict[str, list]:
        """Play ``interactions`` interactions in ``env`` from a fresh history, learning nothing.

        Returns ``{"costs", "partners", "latents", "strategies", "actions", "records"}`` per interaction (z, the
        true strategy it should know, the (H, act) actions played, the whole
        :class:`~rili.envs.core.InteractionRecord`), and ``"frames"`` if ``render``."""
        history: deque[torch.Tensor] = deque(maxlen=self.config.history)
        costs, partners, latents, strategies, actions, records = [], [], [], [], [], []
        frames: list | None = [] if render else None
        obs, info = env.reset(seed=seed)
        for i in range(interactions):
            if i:
                obs, info = env.reset()
            hist = torch.zeros(self.config.history, self.buffer.feature_dim)
            for j, feats in enumerate(reversed(history)):
                hist[-1 - j] = feats
            z = self.latent(hist, info)
            if frames is not None:
                frames.append(env.render())
            record = self.run_interaction(env, obs, info, z, policy, frames)
            history.append(self.buffer.interaction_features(record.next_obs, record.actions, record.rewards))
            costs.append(record.cost)
            partners.append(record.partner)
            latents.append(z.cpu().numpy())
            strategies.append(np.asarray(record.strategy, dtype=np.float64))
            actions.append(record.actions)
            records.append(record)
        result = {"costs": costs, "partners": partners, "latents": latents, "strategies": strategies,
                  "actions": actions, "records": records}
        if frames is not None:
            result["frames"] = frames
        return result

    # ------------------------------------------------------------ checkpoints
    def modules(self) -> dict[str, Any]:
        """The networks and optimisers a checkpoint holds, by name."""
        mods = {"actor": self.actor, "critic": self.critic, "critic_target": self.critic_target,
                "actor_opt": self.actor_opt, "critic_opt": self.critic_opt, "alpha_opt": self.alpha_opt}
        if self.encoder is not None:
            mods.update(encoder=self.encoder, decoder=self.decoder, latent_opt=self.latent_opt)
        return mods

    def state_dict(self) -> dict[str, Any]:
        """Everything needed to continue training exactly where it stopped."""
        return {
            "format": CHECKPOINT_FORMAT,
            "algorithm": self.algorithm,
            "config": self.config.to_dict(),
            "precision": self.precision,  # the one the config's resolved to here ("auto" made float32 or bfloat16)
            "env": self.env_name,
            "env_kwargs": portable_env_kwargs(self.env_kwargs),
            "seed": self.seed,
            "modules": {name: m.state_dict() for name, m in self.modules().items()},
            "log_alpha": self.log_alpha.detach().cpu(),
            "buffer": self.buffer.state_dict(),
            "counters": {"interactions": self.interactions_done, "updates": self.updates_done,
                         "update_credit": self._update_credit, "started": self._started,
                         "stream_seed": self._stream_seed},
            "rng": {"numpy": self.rng.bit_generator.state, "torch": self.torch_rng.get_state()},
            "env_state": self.env.get_partner_state() if self._started else None,
        }

    def save(self, path: str | os.PathLike) -> Path:
        """Write a checkpoint atomically (a crash mid-write leaves the previous one intact)."""
        return atomic_torch_save(self.state_dict(), path)

    @classmethod
    def load(cls, path: str | os.PathLike, device: str | None = None, precision: str | None = None,
             **env_kwargs: Any) -> "Agent":
        """Rebuild an agent from :meth:`save`; ``env_kwargs`` override the saved ones (for
        partners of your own, which are saved by name only when they cannot be pickled); ``device`` and
        ``precision`` the saved config's (the weights and optimiser state are float32 under either precision)."""
        state = read_checkpoint(path)
        config = dict(state["config"])
        if device is not None:
            config["device"] = device
        if precision is not None:
            config["precision"] = precision
        algorithm = state["algorithm"]
        agent = cls(state["env"], algorithm, seed=state["seed"], env_kwargs={**state["env_kwargs"], **env_kwargs},
                    **{k: v for k, v in config.items()})
        agent.load_state_dict(state)
        return agent

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if state.get("env") != self.env_name:
            raise ValueError(f"checkpoint is for {state.get('env')!r}, this agent for {self.env_name!r}")
        if state.get("algorithm") != self.algorithm:
            raise ValueError(f"checkpoint is from another algorithm ({state.get('algorithm')}), "
                             f"this agent is {self.algorithm}")
        for name, module in self.modules().items():
            if name not in state["modules"]:
                raise ValueError(f"checkpoint has no {name!r}: it does not fit this agent")
            try:
                module.load_state_dict(state["modules"][name])
            except (RuntimeError, ValueError, KeyError) as exc:
                raise ValueError(f"checkpoint's {name!r} does not fit this agent's networks: {exc}") from None
        with torch.no_grad():
            self.log_alpha.copy_(state["log_alpha"])
        self.buffer.load_state_dict(state["buffer"])
        counters = state["counters"]
        self.interactions_done, self.updates_done = counters["interactions"], counters["updates"]
        self._update_credit, self._started = counters["update_credit"], counters["started"]
        self._stream_seed = counters.get("stream_seed", self.seed)  # older checkpoints: the agent's seed
        self.rng.bit_generator.state = state["rng"]["numpy"]
        self.torch_rng.set_state(state["rng"]["torch"])
        if state["env_state"] is not None:
            self.env.set_partner_state(state["env_state"])


def portable_env_kwargs(env_kwargs: dict[str, Any]) -> dict[str, Any]:
    """``env_kwargs`` as saved: partners of your own that cannot be pickled are saved by name."""
    try:
        pickle.dumps(env_kwargs)
        return env_kwargs
    except Exception:
        partners = env_kwargs.get("partners")
        names = list(partners) if isinstance(partners, dict) else partners
        return {**env_kwargs, "partners": names}


def read_checkpoint(path: str | os.PathLike) -> dict[str, Any]:
    """Load a checkpoint file (or a run directory's, or ``pretrained:NAME``, a model shipped in the
    package: :mod:`rili.model_paths`), with a clear error if it is missing, corrupt or not rili's."""
    from rili.model_paths import resolve

    path = resolve(path)
    if path.is_dir():
        path = path / "checkpoint.pt"
    if not path.exists():
        raise FileNotFoundError(f"no checkpoint at {path}")
    try:
        # Our own checkpoints hold numpy RNG states and partner rules: only load files you trust.
        state = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as exc:  # torch raises many kinds for a damaged file
        raise ValueError(f"{path} is not a readable rili checkpoint (corrupt or truncated?): {exc}") from None
    if not isinstance(state, dict) or state.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"{path} is not a rili checkpoint (expected format {CHECKPOINT_FORMAT})")
    state["config"] = saved_config(state["config"])  # keys added since it was saved: as the code was then
    return state
