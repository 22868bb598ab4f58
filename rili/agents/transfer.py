"""RILI-Transfer (the paper's "Transferring to New Partners"): adapt to a new partner, policy frozen.

k-means picks ``d`` diverse trajectories from the buffer of experience with the original
partners (the *bank*, :mod:`rili.agents.bank`). Before each interaction the encoder predicts z
from the last k interactions with the new partner, the decoder predicts every bank
trajectory's total reward under z, and the best one is executed (its actions, open loop).
Once executed, a trajectory's states in the bank are the ones the new partner produced
(``refresh_bank``; the paper keeps those of the original partners, which on Driving show where
an original partner merged, so the decoder went on predicting a pass for a trajectory that
crashed every time).
The bank's trajectories come from the training buffer (the paper's) or, with ``repertoire``, from
the trained policy's own interactions with its original partners (:func:`rili.agents.bank.repertoire`;
see :class:`TransferConfig`).
After each interaction the encoder and decoder take Equation 1 steps on the new partner's
interactions (optionally with some of the original partners' replayed, ``replay``, see below).
:func:`rili.agents.adapt.adapt` runs it beside RILI-Scratch and RILI-Resume.

Exploration is epsilon-greedy over the bank: with probability epsilon_i a bank trajectory
drawn uniformly is executed instead of the decoder's best, where epsilon decays linearly from
``epsilon`` at the first interaction to 0 after ``explore_interactions``. The decoder only
learns the rewards of what is executed, so a few trajectories it would not pick keep its
ranking honest early on; afterwards the choice is purely greedy, as in the paper.

Replay (an option; the default 0 is the paper's procedure): ``replay=0.5`` draws half of each
Equation 1 batch from the original partners' buffer. Trained on a few dozen executed
interactions only, the decoder fits those and forgets how reward depends on the rest of the
bank, which is what the choice ranks; the replayed half keeps it grounded on every kind of
trajectory (and keeps the model of the original partners). Measured on Circle's ``new`` partner
from 300-interaction RILI agents (3 agents x 5 seeds, mean reward of the first 100 interactions):
-947 (sd 174, worst -1109; above RILI-Scratch in 12 of 15 paired runs) without replay, -927
(sd 41, worst -1018; 15 of 15) with half replay; Scratch -1086.

The policy arm (an option, ``policy_arm``; off is the paper's procedure): the bank alone holds only what the
original partners were played; where the new partner needs something else (on Robot, ending high to move it on) no
row does it. With ``policy_arm`` a RILI-Resume copy of the trained agent plays the same stream as a second arm and
learns from every interaction, the bank's included; a bandit on each arm's discounted mean reward picks who plays
(:meth:`Transfer.choose_arm`).

Its options live in :class:`TransferConfig`, once: ``rili adapt``, the experiments and the app
take their defaults from there.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, fields
from typing import Any, Callable

import numpy as np
import torch

from rili.agents.agent import Agent
from rili.agents.bank import TrajectoryBank, agent_bank
from rili.agents.config import enforce_field_types
from rili.agents.buffer import InteractionBuffer, Windows
from rili.envs.core import InteractionRecord, PartnerEnv

STATE_FORMAT = "rili-transfer-v1"
ARMS = ("bank", "policy")  # what an interaction executes: a bank row, or (with policy_arm) the resumed policy


@dataclass(frozen=True)
class TransferConfig:
    """RILI-Transfer's options and their defaults.

    Attributes:
        bank_size: d, trajectories in the bank (the paper: 10-80).
        epsilon: probability of a uniformly drawn bank trajectory at the first interaction.
        explore_interactions: epsilon decays linearly to 0 over this many interactions.
        latent_updates: Equation 1 steps after each interaction (``None``: the agent's
            ``updates_per_step`` x horizon, RILI's own ratio without its ``min_updates_per_interaction``
            floor: with the floor, 10 on Tower and at the quick budget, the user study lost on its trained
            builders; docs/results.md, experiment 2).
        replay: fraction of each Equation 1 batch drawn from the original partners' buffer
            (0: the paper's procedure, the new partner's interactions alone; 0.5 is more robust
            at small training budgets, see the module docstring).
        buffer_size: interactions of the new partner kept (``None``: the agent's ``buffer_size``).
        refresh_bank: after a bank trajectory is executed, its states in the bank become the ones just
            observed (False: the paper's procedure, the states it had with the original partners). Where
            the state shows the partner (Driving: the partner car's lane), the stored states tell the
            decoder how an *original* partner responded, and it scores the trajectory by that outcome
            however often it fails with the new one. Where the state is the ego agent's alone (Circle,
            Robot, Tower) it changes nothing: the same actions give the same states.
        lookahead: 0 (the paper's procedure): a row is scored by its predicted reward in the next interaction alone.
            Above 0: plus this weight times the best row's predicted reward in the interaction after it, under the z
            the encoder would read from the history with the row appended (its states, actions and predicted
            rewards; :meth:`Transfer.next_latents`). The choice then sees what a row does to the partner: on Robot's
            new partner, which keeps its goal only where the arm ends low, two rows that reach the same goal earn
            the same now and differ in what comes next. Measured (docs/results.md, experiment 2, "Looking one
            interaction ahead"): with the repertoire's bank at 0.5 the best on Driving (no run sticks on a crashing
            row) but worse on Circle, and on Robot still behind RILI-Resume over ten runs; so it is off.
        repertoire: 0 (the paper's procedure): k-means picks the bank from the training buffer. Above 0: from the
            trained policy's own interactions with each original partner, this many per partner
            (:func:`~rili.agents.bank.repertoire`). The training buffer is mostly what the policy did while it
            was still learning; the finished policy's trajectories are the ones that reach a partner precisely
            and end where they influence it. Measured at 200 (docs/results.md, experiment 2): better on Circle
            and Robot, worse on Driving, where the greedy choice sometimes settles on a row that crashes while
            better rows stay untried, so it is not the default.
        policy_arm: False (the paper's procedure): every interaction executes a bank row. True: a second arm, a
            RILI-Resume copy of the trained agent (its policy, critics, encoder and decoder keep training on every
            interaction with the new partner, the bank's rows included, off-policy), and each interaction is played
            by the arm whose plays earned more of late (``arm_rate``), or with probability ``arm_epsilon`` by either
            at random. The bank adapts fast where it holds what the new partner needs; the resumed policy finds
            what the bank lacks (on Robot, the rows that move the new partner on), at RILI-Resume's cost per
            interaction.
        arm_epsilon: with ``policy_arm``, the probability of an arm drawn at random instead of the better one. Measured
            (docs/results.md, experiment 2, "The resumed policy as a second arm"): at 0.1 ahead of RILI-Resume and
            RILI-Scratch on all three (on Robot over ten runs, within its bimodal spread: the resumed policy's costly
            first plays keep it to 5 % of the interactions); at 0.3 far ahead on Robot, behind on Circle.
        arm_rate: with ``policy_arm``, each arm's value moves this fraction of the way to the reward of each of its
            plays (a discounted mean: the arms' rewards change as both adapt).
        remember_rows: False (the paper's procedure): every row is scored by the decoder. True: a row already
            executed with the new partner is scored by the mean total reward it earned there instead. None (the
            default): True where the environment's partners keep their rule (``fixed_strategies``: Tower's builders),
            False elsewhere. Where a partner keeps its rule a row's reward is the same each time it is played (up to
            the person's slips), and the decoder, a few Equation 1 steps away from the trained builders, ranked one
            wrong arrangement first however often it failed: in the simulated user study the new builder got the
            same all-wrong tower about ten times a session (docs/results.md, the user study). Where the
            partner moves every interaction (Circle, Driving, Robot) a row's past reward is of another state of the
            partner: on experiment 2's new partners it cost (Circle -1 089 against -547, Driving -34.6 against -24.9).
    """

    bank_size: int = 40
    epsilon: float = 0.3
    explore_interactions: int = 50
    latent_updates: int | None = None
    replay: float = 0.0
    buffer_size: int | None = None
    refresh_bank: bool = True
    repertoire: int = 0
    lookahead: float = 0.0
    policy_arm: bool = False
    arm_epsilon: float = 0.1
    arm_rate: float = 0.1
    remember_rows: bool | None = None

    def __post_init__(self) -> None:
        enforce_field_types(self)
        if self.bank_size < 1:
            raise ValueError(f"bank size must be at least 1, got {self.bank_size}")
        if not 0.0 <= self.epsilon <= 1.0:
            raise ValueError(f"epsilon must lie in [0, 1], got {self.epsilon}")
        if self.explore_interactions < 0:
            raise ValueError(f"explore_interactions must be >= 0, got {self.explore_interactions}")
        if self.latent_updates is not None and self.latent_updates < 0:
            raise ValueError(f"latent_updates must be >= 0, got {self.latent_updates}")
        if not 0.0 <= self.replay < 1.0:
            raise ValueError(f"replay must lie in [0, 1), got {self.replay}")
        if self.buffer_size is not None and self.buffer_size < 2:
            raise ValueError(f"buffer_size must be at least 2 interactions, got {self.buffer_size}")
        if self.repertoire < 0:
            raise ValueError(f"repertoire must be >= 0 interactions per partner, got {self.repertoire}")
        if not self.lookahead >= 0.0:  # also rejects NaN
            raise ValueError(f"lookahead must be a weight >= 0, got {self.lookahead}")
        if not 0.0 <= self.arm_epsilon <= 1.0:
            raise ValueError(f"arm_epsilon must lie in [0, 1], got {self.arm_epsilon}")
        if not 0.0 < self.arm_rate <= 1.0:
            raise ValueError(f"arm_rate must lie in (0, 1], got {self.arm_rate}")
        if self.remember_rows not in (None, True, False):
            raise ValueError(f"remember_rows must be true, false or None (where partners keep their rule), "
                             f"got {self.remember_rows!r}")

    @classmethod
    def make(cls, config: "TransferConfig | None" = None, **options: Any) -> "TransferConfig":
        """``config`` (default: the defaults) with ``options`` replaced; ValueError for an unknown option."""
        names = [f.name for f in fields(cls)]
        unknown = sorted(set(options) - set(names))
        if unknown:
            raise ValueError(f"unknown RILI-Transfer option(s) {', '.join(unknown)}; accepted: {', '.join(names)}")
        return dataclasses.replace(config or cls(), **options)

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
        self.bank = (agent_bank(agent, self.config.bank_size, self.seed, self.config.repertoire) if bank is None
                     else bank)
        # The new partner's interactions, a stream of their own (the encoder's history never mixes
        # partners); replayed windows are drawn from the agent's buffer of the original partners.
        size = cfg.buffer_size if self.config.buffer_size is None else self.config.buffer_size
        self.buffer = InteractionBuffer(size, agent.horizon, agent.obs_dim, agent.act_dim, env.strategy_dim,
                                        agent.reward_scale)
        self.interactions_done = 0
        # remember_rows: per bank row, its executions with the new partner and their summed (scaled) total reward
        self.row_plays = torch.zeros(len(self.bank))
        self.row_rewards = torch.zeros(len(self.bank))
        # policy_arm: a RILI-Resume copy of the trained agent plays the same stream as a second arm, learning from every
        # interaction (the bank's too, off-policy); a bandit on realised reward picks the arm of each interaction.
        self.resumed: Agent | None = None
        self.arm_values = [float("nan"), float("nan")]  # (bank, policy): discounted mean reward of each arm's plays
        if self.config.policy_arm:
            from rili.agents.adapt import new_partner_agent  # adapt imports this module

            self.resumed = new_partner_agent(agent, agent.env_kwargs, self.seed, resume=True)
            self.resumed.env.close()
            self.resumed.begin(env, seed=self.seed)

    @property
    def remember_rows(self) -> bool:
        """Whether executed rows score what they earned: the option, or where it is None, whether the partners keep
        their rule."""
        option = self.config.remember_rows
        return bool(self.env.fixed_strategies) if option is None else option

    def choose_arm(self) -> int:
        """0: the bank's row; 1: the resumed policy. An arm not yet played first, then the higher discounted mean
        reward, or with probability ``arm_epsilon`` either arm at random."""
        if self.resumed is None:
            return 0
        untried = [arm for arm, value in enumerate(self.arm_values) if np.isnan(value)]
        if untried:
            return untried[0]
        if self.rng.random() < self.config.arm_epsilon:
            return int(self.rng.integers(2))
        return int(self.arm_values[1] > self.arm_values[0])

    def epsilon_at(self, i: int) -> float:
        """Exploration probability at interaction ``i`` (0-based)."""
        return decaying_epsilon(self.config.epsilon, self.config.explore_interactions, i)

    @torch.no_grad()
    def predicted_rewards(self, z: torch.Tensor) -> torch.Tensor:
        """The decoder's predicted (scaled) reward of each step of every bank trajectory under z: (d, H)."""
        inputs = self.bank.inputs.to(self.agent.device)
        return self.agent.decoder(inputs, z.to(inputs.device).expand(len(inputs), -1))

    @torch.no_grad()
    def next_latents(self, z: torch.Tensor) -> torch.Tensor:
        """For every bank row, the z the encoder would read after it: from the new partner's last k - 1
        interactions and the row (its states, actions and rewards predicted under z) as the newest: (d, latent)."""
        a, bank, buffer = self.agent, self.bank, self.buffer
        rewards = self.predicted_rewards(z).cpu() / buffer.reward_scale  # the decoder's are scaled, as features' are
        rows = buffer.interaction_features(bank.next_obs, bank.actions, rewards).unsqueeze(1)  # (d, 1, F)
        history = buffer.recent_history(a.config.history)[1:].expand(len(bank), -1, -1)
        return a.encoder(torch.cat([history, rows], dim=1).to(a.device))

    @torch.no_grad()
    def scores(self, z: torch.Tensor) -> torch.Tensor:
        """Every bank trajectory's score under z, (d,): its predicted total reward (with ``remember_rows``, for a row
        already executed, the mean total it earned), plus with ``lookahead`` that weight times the best row's
        predicted total under the z it leads to (:meth:`next_latents`)."""
        now = self.predicted_rewards(z).sum(-1)
        if self.remember_rows:
            played = (self.row_plays > 0).to(now.device)
            now = torch.where(played, (self.row_rewards / self.row_plays.clamp(min=1)).to(now), now)
        if not self.config.lookahead:
            return now
        inputs = self.bank.inputs.to(now.device)
        d, z_next = len(inputs), self.next_latents(z)
        after = self.agent.decoder(inputs.repeat(d, 1), z_next.repeat_interleave(d, dim=0)).sum(-1).view(d, d)
        return now + self.config.lookahead * after.max(dim=1).values

    def latent(self, info: dict) -> torch.Tensor:
        """z for the next interaction, from the new partner's last k interactions."""
        return self.agent.decoder_latent(self.buffer.recent_history(self.agent.config.history))

    def choose(self, z: torch.Tensor) -> tuple[int, bool, torch.Tensor]:
        """The bank row to execute under z: the decoder's best, or with probability epsilon_i one
        drawn uniformly. Returns the row, whether it was drawn, and the scores."""
        scores = self.scores(z)
        explored = bool(self.rng.random() < self.epsilon_at(self.interactions_done))
        choice = int(self.rng.integers(len(self.bank))) if explored else int(torch.argmax(scores))
        return choice, explored, scores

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
            old = int(round(self.config.replay * cfg.batch_size)) if agent.buffer.can_sample() else 0
            for _ in range(self.latent_updates):
                windows = self.buffer.sample(cfg.batch_size - old, cfg.history, self.rng)
                if old:
                    windows = concat_windows(windows, agent.buffer.sample(old, cfg.history, self.rng))
                losses.append(float(agent.latent_update(windows)[2]))
        return float(np.mean(losses)) if losses else float("nan")

    def interact(self) -> dict[str, Any]:
        """One interaction with the new partner, then the encoder/decoder updates.

        Returns its ``reward`` (total), ``arm`` (``"bank"``, or with ``policy_arm`` ``"policy"``), ``choice`` (bank row;
        -1 for the policy), ``explored``, the ``scores`` and ``z`` it was chosen with, the executed ``actions``,
        ``partner`` and ``decoder_loss``.
        """
        if self.resumed is not None:
            obs, info = self.resumed.reset()  # seeds the stream at its first, as below
        elif self.interactions_done == 0:
            obs, info = self.env.reset(seed=self.seed)
        else:
            obs, info = self.env.reset()
        if self.interactions_done == 0:
            self.buffer.start_stream()
        arm = self.choose_arm()
        if arm == 0:
            z = self.latent(info)
            choice, explored, scores = self.choose(z)
            plan = self.plan(choice)
            record = self.agent.run_interaction(self.env, obs, info, z, policy=lambda _obs, t: plan[t])
        else:
            z = self.resumed.next_latent(info)
            record = self.resumed.run_interaction(self.env, obs, info, z)
            choice, explored, scores = -1, False, torch.full((len(self.bank),), float("nan"))  # -1: no bank row
        decoder_loss = self.observe(record)
        if self.resumed is not None:
            self.resumed.observe(record)
            old = self.arm_values[arm]
            reward = record.total_reward
            self.arm_values[arm] = reward if np.isnan(old) else old + self.config.arm_rate * (reward - old)
        return {"reward": record.total_reward, "arm": ARMS[arm], "choice": choice, "explored": explored,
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
        optimiser that RILI-Transfer adapts (the frozen policy and the original buffer stay in
        the agent's checkpoint)."""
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
                "resumed": None if self.resumed is None else self.resumed.state_dict(),
                "arm_values": list(self.arm_values),
                "row_plays": self.row_plays.clone(), "row_rewards": self.row_rewards.clone()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state_dict` into this Transfer, made for the same agent's model and environment."""
        if not isinstance(state, dict) or state.get("format") != STATE_FORMAT:
            raise ValueError(f"not a RILI-Transfer state ({STATE_FORMAT})")
        config = TransferConfig(**state["config"])
        if config.policy_arm != (self.resumed is not None):
            raise ValueError(f"the state is of a RILI-Transfer with policy_arm={config.policy_arm}, "
                             f"this one has policy_arm={self.resumed is not None}")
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
        if self.resumed is not None:
            self.resumed.load_state_dict(state["resumed"])  # it plays this Transfer's environment
        self.arm_values = [float(v) for v in state.get("arm_values", (float("nan"),) * 2)]  # older states: no arms
        if "row_plays" in state:
            self.row_plays, self.row_rewards = state["row_plays"].clone(), state["row_rewards"].clone()
        else:  # an older state: its rows' rewards are in its buffer, not kept apart
            self.row_plays, self.row_rewards = torch.zeros(len(self.bank)), torch.zeros(len(self.bank))


def concat_windows(a: Windows, b: Windows) -> Windows:
    """One batch of the windows of ``a`` and then of ``b``."""
    return Windows(**{f.name: torch.cat([getattr(a, f.name), getattr(b, f.name)]) for f in fields(Windows)})
