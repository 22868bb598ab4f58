"""RILI-Transfer (the paper's "Transferring to New Partners"): adapt to a new partner, policy frozen.

k-means picks ``d`` diverse trajectories from the buffer of experience with the original
partners (the *bank*, :mod:`rili.agents.bank`). Before each interaction the encoder predicts z
from the last k interactions with the new partner, the decoder predicts every bank
trajectory's total reward under z, and the best one is executed (its actions, open loop).
Once executed, a trajectory's states in the bank are the ones the new partner produced
(``refresh_bank``; the paper keeps those of the original partners, which on Driving show where
an original partner merged, so the decoder went on predicting a pass for a trajectory that
crashed every time).
After each interaction the encoder and decoder take Equation 1 steps on the new partner's
interactions; while exploration lasts, each step is followed by a pull of their weights back towards
the trained ones (``anchor``), since the first steps on a handful of the new partner's interactions
otherwise pull the decoder's ranking of the bank apart. :func:`rili.agents.adapt.adapt` runs it beside
RILI-Scratch and RILI-Resume.

Exploration is epsilon-greedy over the bank: with probability epsilon_i a trajectory drawn
uniformly from the decoder's ``explore_top`` best-scored ones is executed instead of its best, where
epsilon decays linearly from ``epsilon`` at the first interaction to 0 after ``explore_interactions``.
The decoder only learns the rewards of what is executed, so a few trajectories it would not pick keep
its ranking honest early on; afterwards the choice is purely greedy, as in the paper. The paper draws
from the whole bank; drawing near the top costs less while the new partner is unknown, and teaches
the decoder the order of the rows it is choosing between (docs/results.md, experiment 2).

Its options live in :class:`TransferConfig`, once: ``rili adapt``, the experiments and the app
take their defaults from there. The options that no default, budget or experiment used (replaying the
original partners, a bank from the trained policy's own play, a lookahead, the resumed policy as a second
arm) were removed after commit 7c8dfa9, which still has them and what each measured (docs/results.md).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, fields
from typing import Any, Callable

import numpy as np
import torch

from rili.agents.agent import Agent
from rili.agents.bank import TrajectoryBank, agent_bank
from rili.agents.buffer import InteractionBuffer
from rili.agents.config import drop_removed_options, enforce_field_types, removed_note
from rili.envs.core import InteractionRecord, PartnerEnv

STATE_FORMAT = "rili-transfer-v1"

# TransferConfig's options removed after commit 7c8dfa9 (rili.agents.config.REMOVED_AT): each one's old default (off,
# the paper's procedure) and the option it acted through alone (None: none). A saved state of then holds them all.
REMOVED_TRANSFER_OPTIONS: dict[str, tuple[Any, str | None]] = {
    "replay": (0.0, None),
    "repertoire": (0, None),
    "lookahead": (0.0, None),
    "policy_arm": (False, None),
    "arm_epsilon": (0.1, "policy_arm"),
    "arm_rate": (0.1, "policy_arm"),
}


@dataclass(frozen=True)
class TransferConfig:
    """RILI-Transfer's options and their defaults.

    Attributes:
        bank_size: d, trajectories in the bank (the paper: 10-80).
        epsilon: probability of a uniformly drawn bank trajectory at the first interaction.
        explore_interactions: epsilon decays linearly to 0 over this many interactions.
        latent_updates: Equation 1 steps after each interaction, how fast the latent adapts at what time (``None``:
            the agent's ``updates_per_step`` x H, without its ``min_updates_per_interaction`` floor, with which the
            user study lost on its trained builders; docs/results.md, experiment 2).
        buffer_size: interactions of the new partner kept (``None``: the agent's ``buffer_size``; the app keeps
            fewer for a person).
        explore_top: an exploring interaction draws among this many of the decoder's best-scored rows (None: the
            whole bank, the paper's draw).
        refresh_bank: an executed row's states in the bank become the ones just observed (False: the paper's, the
            original partners'), so where the state shows the partner (Driving) a row is not scored by how an
            original partner responded to it; where it does not (Circle, Robot, Tower) it changes nothing.
        remember_rows: a row already executed is scored by the mean total reward it earned with the new partner, not
            by the decoder (False: the paper's); None: where the partners keep their rule (``fixed_strategies``, Tower),
            where a row earns the same each time and the decoder kept ranking a failing one first (docs/results.md).
        anchor: after each Equation 1 step the encoder's and decoder's weights move this fraction of the way back to
            the trained ones, the fraction falling linearly to 0 over ``explore_interactions`` as epsilon does (0: the
            paper's, free fine-tuning). Fitting a handful of the new partner's interactions freely made the ranking
            worse before it got better (docs/results.md, experiment 2).
    """

    bank_size: int = 40
    epsilon: float = 0.3
    explore_interactions: int = 50
    explore_top: int | None = 5
    latent_updates: int | None = None
    buffer_size: int | None = None
    refresh_bank: bool = True
    remember_rows: bool | None = None
    anchor: float = 0.03

    def __post_init__(self) -> None:
        enforce_field_types(self)
        if self.bank_size < 1:
            raise ValueError(f"bank size must be at least 1, got {self.bank_size}")
        if not 0.0 <= self.epsilon <= 1.0:
            raise ValueError(f"epsilon must lie in [0, 1], got {self.epsilon}")
        if self.explore_interactions < 0:
            raise ValueError(f"explore_interactions must be >= 0, got {self.explore_interactions}")
        if self.explore_top is not None and self.explore_top < 1:
            raise ValueError(f"explore_top must be at least 1 row (or None: the whole bank), got {self.explore_top}")
        if self.latent_updates is not None and self.latent_updates < 0:
            raise ValueError(f"latent_updates must be >= 0, got {self.latent_updates}")
        if self.buffer_size is not None and self.buffer_size < 2:
            raise ValueError(f"buffer_size must be at least 2 interactions, got {self.buffer_size}")
        if not 0.0 <= self.anchor <= 1.0:
            raise ValueError(f"anchor must lie in [0, 1] (the fraction of the way back to the trained weights), "
                             f"got {self.anchor}")
        if self.remember_rows not in (None, True, False):
            raise ValueError(f"remember_rows must be true, false or None (where partners keep their rule), "
                             f"got {self.remember_rows!r}")

    @classmethod
    def make(cls, config: "TransferConfig | None" = None, **options: Any) -> "TransferConfig":
        """``config`` (default: the defaults) with ``options`` replaced; ValueError for an unknown option."""
        names = [f.name for f in fields(cls)]
        unknown = sorted(set(options) - set(names))
        if unknown:
            raise ValueError(f"unknown RILI-Transfer option(s) {', '.join(unknown)}"
                             f"{removed_note(unknown, REMOVED_TRANSFER_OPTIONS)}; accepted: {', '.join(names)}")
        return dataclasses.replace(config or cls(), **options)

    @classmethod
    def saved(cls, config: dict[str, Any]) -> "TransferConfig":
        """The options of a saved state (:meth:`Transfer.state_dict`), one of commit 7c8dfa9's or before included:
        a removed option at its old default is dropped, one in use a ValueError naming it. A state saved before
        ``explore_top`` existed explored the whole bank, one saved before ``anchor`` fine-tuned freely, and each goes
        on doing so."""
        kept = drop_removed_options(config, REMOVED_TRANSFER_OPTIONS, "the saved RILI-Transfer state")
        return cls(**{"explore_top": None, "anchor": 0.0, **kept})

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def decaying_epsilon(epsilon: float, explore_interactions: int, i: int) -> float:
    """Exploration probability at interaction ``i`` (0-based): ``epsilon`` falling linearly to 0
    at ``explore_interactions`` (0: never explore)."""
    if explore_interactions == 0:
        return 0.0
    return epsilon * max(0.0, 1.0 - i / explore_interactions)


class Transfer:
    """RILI-Transfer: adapt ``agent``'s encoder and decoder to the partner of ``env``, policy frozen.

    Args:
        agent: a trained agent with a learned latent (rili, lili, sili). Its encoder, decoder and
            their optimiser are updated in place; its actor and critics are never touched.
        env: the new partner's environment (see :func:`rili.agents.adapt.partner_env_kwargs`).
        config: the options (:class:`TransferConfig`; default: its defaults).
        seed: seeds the environment stream, k-means, exploration and batch sampling.
        bank: a bank built before (:func:`~rili.agents.bank.agent_bank`), instead of building
            one of ``bank_size``.
        **options: fields of :class:`TransferConfig` that replace ``config``'s.

    :meth:`interact` is one whole interaction with a simulated partner. Where the partner's
    response comes from elsewhere (a person in the app), its two halves are called around it:
    :meth:`choose` the bank trajectory under the predicted z, then :meth:`observe` the finished
    interaction. :meth:`state_dict` / :meth:`load_state_dict` hold everything needed to continue.
    """

    def __init__(self, agent: Agent, env: PartnerEnv, config: TransferConfig | None = None, *, seed: int = 0,
                 bank: TrajectoryBank | None = None, **options: Any) -> None:
        if agent.config.latent != "learned":
            raise ValueError(f"transfer needs a learned latent (rili, lili or sili); {agent.algorithm!r} has none")
        self.config = TransferConfig.make(config, **options)
        self.agent, self.env, self.seed = agent, env, int(seed)
        cfg = agent.config
        self.latent_updates = (int(round(cfg.updates_per_step * agent.horizon)) if self.config.latent_updates is None
                               else self.config.latent_updates)
        self.rng = np.random.default_rng(self.seed)
        self.bank = agent_bank(agent, self.config.bank_size, self.seed) if bank is None else bank
        # The new partner's interactions, a stream of their own (the encoder's history never mixes partners).
        size = cfg.buffer_size if self.config.buffer_size is None else self.config.buffer_size
        self.buffer = InteractionBuffer(size, agent.horizon, agent.obs_dim, agent.act_dim, env.strategy_dim,
                                        agent.reward_scale)
        self.interactions_done = 0
        # remember_rows: per bank row, its executions with the new partner and their summed (scaled) total reward
        self.row_plays = torch.zeros(len(self.bank))
        self.row_rewards = torch.zeros(len(self.bank))
        # anchor: the encoder's and decoder's weights as trained, which the Equation 1 steps are pulled back to
        self.anchor_weights = [p.detach().clone() for p in self.latent_parameters()]

    def latent_parameters(self) -> list[torch.Tensor]:
        """The weights RILI-Transfer adapts: the encoder's, then the decoder's."""
        return [p for module in (self.agent.encoder, self.agent.decoder) for p in module.parameters()]

    @property
    def remember_rows(self) -> bool:
        """Whether executed rows score what they earned: the option, or where it is None, whether the partners keep
        their rule."""
        option = self.config.remember_rows
        return bool(self.env.fixed_strategies) if option is None else option

    def epsilon_at(self, i: int) -> float:
        """Exploration probability at interaction ``i`` (0-based)."""
        return decaying_epsilon(self.config.epsilon, self.config.explore_interactions, i)

    def anchor_at(self, i: int) -> float:
        """The pull back to the trained weights after each Equation 1 step that follows interaction ``i`` (0-based)."""
        return decaying_epsilon(self.config.anchor, self.config.explore_interactions, i)

    @torch.no_grad()
    def predicted_rewards(self, z: torch.Tensor) -> torch.Tensor:
        """The decoder's predicted (scaled) reward of each step of every bank trajectory under z: (d, H)."""
        inputs = self.bank.inputs.to(self.agent.device)
        return self.agent.decoder(inputs, z.to(inputs.device).expand(len(inputs), -1))

    @torch.no_grad()
    def scores(self, z: torch.Tensor) -> torch.Tensor:
        """Every bank trajectory's score under z, (d,): its predicted total reward (with ``remember_rows``, for a row
        already executed, the mean total it earned)."""
        now = self.predicted_rewards(z).sum(-1)
        if self.remember_rows:
            played = (self.row_plays > 0).to(now.device)
            now = torch.where(played, (self.row_rewards / self.row_plays.clamp(min=1)).to(now), now)
        return now

    def latent(self, info: dict) -> torch.Tensor:
        """z for the next interaction, from the new partner's last k interactions."""
        return self.agent.decoder_latent(self.buffer.recent_history(self.agent.config.history))

    def choose(self, z: torch.Tensor) -> tuple[int, bool, torch.Tensor]:
        """The bank row to execute under z: the decoder's best, or with probability epsilon_i one
        drawn uniformly from its ``explore_top`` best. Returns the row, whether it was drawn, and the scores."""
        scores = self.scores(z)
        explored = bool(self.rng.random() < self.epsilon_at(self.interactions_done))
        if not explored:
            return int(torch.argmax(scores)), False, scores
        top = self.config.explore_top
        candidates = (torch.arange(len(scores)) if top is None
                      else torch.topk(scores.cpu(), min(top, len(scores))).indices)
        return int(candidates[int(self.rng.integers(len(candidates)))]), True, scores

    def plan(self, choice: int) -> np.ndarray:
        """The actions of bank row ``choice``, (H, act_dim): what is executed, open loop."""
        return self.bank.actions[choice].numpy().astype(np.float64)

    def observe(self, record: InteractionRecord) -> float:
        """Store a finished interaction with the new partner, then take the Equation 1 steps; their mean loss."""
        self.buffer.add(record)
        self.interactions_done += 1
        actions = torch.as_tensor(np.asarray(record.actions), dtype=self.bank.actions.dtype)
        executed = (self.bank.actions == actions).flatten(1).all(dim=1)  # the executed rows' actions, open loop
        self.row_plays += executed
        self.row_rewards += executed * (record.total_reward * self.buffer.reward_scale)  # scaled, as the decoder's
        if self.config.refresh_bank:
            if executed.any():
                next_obs = torch.as_tensor(np.asarray(record.next_obs), dtype=self.bank.next_obs.dtype)
                stored_next, inputs = self.bank.next_obs.clone(), self.bank.inputs.clone()  # a bank may be shared
                stored_next[executed] = next_obs
                inputs[executed] = Agent.decoder_input(next_obs.unsqueeze(0), actions.unsqueeze(0))[0]
                self.bank = dataclasses.replace(self.bank, next_obs=stored_next, inputs=inputs)
        losses = []
        if self.buffer.can_sample():
            agent, cfg = self.agent, self.agent.config
            pull, weights = self.anchor_at(self.interactions_done - 1), self.latent_parameters()
            for _ in range(self.latent_updates):
                windows = self.buffer.sample(cfg.batch_size, cfg.history, self.rng)
                losses.append(float(agent.latent_update(windows)[2]))
                if pull > 0:
                    with torch.no_grad():
                        for weight, trained in zip(weights, self.anchor_weights):
                            weight.lerp_(trained, pull)
        return float(np.mean(losses)) if losses else float("nan")

    def interact(self) -> dict[str, Any]:
        """One interaction with the new partner, then the encoder/decoder updates.

        Returns its ``reward`` (total), ``choice`` (bank row), ``explored``, the ``scores`` and ``z`` it was chosen
        with, the executed ``actions``, ``partner`` and ``decoder_loss``.
        """
        if self.interactions_done == 0:
            obs, info = self.env.reset(seed=self.seed)
            self.buffer.start_stream()
        else:
            obs, info = self.env.reset()
        z = self.latent(info)
        choice, explored, scores = self.choose(z)
        plan = self.plan(choice)
        record = self.agent.run_interaction(self.env, obs, info, z, policy=lambda _obs, t: plan[t])
        decoder_loss = self.observe(record)
        return {"reward": record.total_reward, "choice": choice, "explored": explored,
                "scores": scores.cpu(), "z": z.cpu(), "actions": record.actions, "partner": record.partner,
                "decoder_loss": decoder_loss}

    def learn(self, interactions: int, progress: bool = True,
              callback: Callable[["Transfer", dict], None] | None = None) -> list[dict[str, Any]]:
        """Run ``interactions`` interactions; returns their records (see :meth:`interact`)."""
        bar = None
        if progress:
            from tqdm.auto import tqdm
            bar = tqdm(total=interactions, desc=f"transfer on {self.agent.env_name}", unit="int")
        records = []
        try:
            for _ in range(interactions):
                record = self.interact()
                records.append(record)
                if callback is not None:
                    callback(self, record)
                if bar is not None:
                    bar.update(1)
                    bar.set_postfix(reward=f"{np.mean([r['reward'] for r in records[-50:]]):.1f}")
        finally:
            if bar is not None:
                bar.close()
        return records

    # ---------------------------------------------------------------- state
    def state_dict(self) -> dict[str, Any]:
        """Everything needed to continue exactly: the options, the bank, the new partner's buffer
        and environment, the random generator, the counter, and the encoder, decoder and their
        optimiser that RILI-Transfer adapts, and the trained weights it pulls them back to (the
        frozen policy and the original buffer stay in the agent's checkpoint)."""
        a = self.agent
        return {"format": STATE_FORMAT, "config": self.config.to_dict(), "seed": self.seed,
                "latent_updates": self.latent_updates, "bank": self.bank.state_dict(),
                "buffer": self.buffer.state_dict(), "rng": self.rng.bit_generator.state,
                "interactions": self.interactions_done,
                "latent_model": {"encoder": a.encoder.state_dict(), "decoder": a.decoder.state_dict(),
                                 "latent_opt": a.latent_opt.state_dict()},
                # The partner's state once the stream began (a reset with the seed): its next
                # reset() continues that stream.
                "env_state": self.env.get_partner_state() if self.interactions_done else None,
                "row_plays": self.row_plays.clone(), "row_rewards": self.row_rewards.clone(),
                "anchor_weights": [w.clone() for w in self.anchor_weights]}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state_dict` into this Transfer, made for the same agent's model and environment (a state
        saved by commit 7c8dfa9 or before too, where its removed options were off: :meth:`TransferConfig.saved`)."""
        if not isinstance(state, dict) or state.get("format") != STATE_FORMAT:
            raise ValueError(f"not a RILI-Transfer state ({STATE_FORMAT})")
        config = TransferConfig.saved(state["config"])
        if (config.buffer_size or self.agent.config.buffer_size) != self.buffer.capacity:
            self.buffer = InteractionBuffer(config.buffer_size or self.agent.config.buffer_size, self.agent.horizon,
                                            self.agent.obs_dim, self.agent.act_dim, self.env.strategy_dim,
                                            self.agent.reward_scale)
        self.config, self.seed, self.latent_updates = config, int(state["seed"]), int(state["latent_updates"])
        self.bank = TrajectoryBank.from_state_dict(state["bank"])  # the bank it began with, whatever k-means says now
        self.buffer.load_state_dict(state["buffer"])
        self.rng.bit_generator.state = state["rng"]
        self.interactions_done = int(state["interactions"])
        a, latent = self.agent, state["latent_model"]
        a.encoder.load_state_dict(latent["encoder"])
        a.decoder.load_state_dict(latent["decoder"])
        a.latent_opt.load_state_dict(latent["latent_opt"])
        if state["env_state"] is not None:
            self.env.set_partner_state(state["env_state"])
        if "anchor_weights" in state:  # (an older state fine-tuned freely: config.anchor is 0, the weights unused)
            self.anchor_weights = [w.clone().to(p.device) for w, p in zip(state["anchor_weights"],
                                                                          self.latent_parameters())]
        if "row_plays" in state:
            self.row_plays, self.row_rewards = state["row_plays"].clone(), state["row_rewards"].clone()
        else:  # an older state: its rows' rewards are in its buffer, not kept apart
            self.row_plays, self.row_rewards = torch.zeros(len(self.bank)), torch.zeros(len(self.bank))
