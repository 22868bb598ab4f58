"""Adapting a trained agent to a new partner: RILI-Transfer, RILI-Scratch and RILI-Resume.

The paper's second experiment ("Playing With New Partner Dynamics") deploys an agent trained
with Dynamics 1-3 against a partner it has never met and compares three ways to adapt:

- ``transfer`` (RILI-Transfer, Section "Transferring to New Partners"): the policy is frozen.
  k-means picks ``d`` diverse trajectories from the buffer of experience with the original
  partners (the *bank*). Before each interaction the encoder predicts z from the last k
  interactions with the new partner, the decoder predicts every bank trajectory's total reward
  under z, and the best one is executed (its actions, open loop). After each interaction the
  encoder and decoder take Equation 1 steps on the new partner's interactions (optionally with
  some of the original partners' replayed, ``replay``, see below).
- ``scratch`` (RILI-Scratch): a fresh agent of the same configuration, trained on the new
  partner alone.
- ``resume`` (RILI-Resume): the trained encoder, decoder, policy and critics (and their
  optimisers) keep training with full RILI updates, on a fresh buffer of the new partner's data.

Exploration in RILI-Transfer is epsilon-greedy over the bank: with probability epsilon_i a bank
trajectory drawn uniformly is executed instead of the decoder's best, where epsilon decays
linearly from ``epsilon`` at the first interaction to 0 after ``explore_interactions``. The
decoder only learns the rewards of what is executed, so a few trajectories it would not pick
keep its ranking honest early on; afterwards the choice is purely greedy, as in the paper.

Replay (an option; the default 0 is the paper's procedure): ``replay=0.5`` draws half of each
Equation 1 batch from the original partners' buffer. Trained on a few dozen executed
interactions only, the decoder fits those and forgets how reward depends on the rest of the
bank, which is what the choice ranks; the replayed half keeps it grounded on every kind of
trajectory (and keeps the model of the original partners). Measured on Circle's ``new`` partner
from 300-interaction RILI agents (3 agents x 5 seeds, mean reward of the first 100 interactions):
-947 (sd 174, worst -1109; above RILI-Scratch in 12 of 15 paired runs) without replay, -927
(sd 41, worst -1018; 15 of 15) with half replay; Scratch -1086.

Example::

    agent = Agent.load("runs/circle-rili-s0")
    result = adapt(agent, "new", "transfer", interactions=500, out="runs/circle-rili-s0/adapt-new-transfer")
    print(result.rewards[:100].mean())

or ``rili adapt runs/circle-rili-s0 --partner new --method transfer``.
"""

from __future__ import annotations

import argparse
import copy
import csv
import io
import os
import time
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np
import torch

from rili.agents.agent import Agent
from rili.agents.buffer import InteractionBuffer, Windows
from rili.envs.core import PartnerEnv
from rili.io import atomic_torch_save, atomic_write_text

METHODS = ("transfer", "scratch", "resume")


def decaying_epsilon(epsilon: float, explore_interactions: int, i: int) -> float:
    """Exploration probability at interaction ``i`` (0-based): ``epsilon`` falling linearly to 0
    at ``explore_interactions`` (0: never explore)."""
    if explore_interactions == 0:
        return 0.0
    return epsilon * max(0.0, 1.0 - i / explore_interactions)


@torch.no_grad()
def bank_scores(decoder: torch.nn.Module, inputs: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
    """The decoder's predicted total reward of every bank trajectory (``inputs``, (d, F)) under z: (d,)."""
    return decoder(inputs, z.to(inputs.device).expand(len(inputs), -1)).sum(-1)


# ------------------------------------------------------------------ the bank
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


def build_bank(buffer: InteractionBuffer, size: int = 40, seed: int = 0) -> TrajectoryBank:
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


# -------------------------------------------------------------- RILI-Transfer
class Transfer:
    """RILI-Transfer: adapt ``agent``'s encoder and decoder to the partner of ``env``, policy frozen.

    Args:
        agent: a trained agent with a learned latent (rili, lili, sili). Its encoder, decoder and
            their optimiser are updated in place; its actor and critics are never touched.
        env: the new partner's environment (see :func:`partner_env_kwargs`).
        bank_size: d, trajectories in the bank (the paper: 10-80).
        epsilon: probability of a uniformly drawn bank trajectory at the first interaction.
        explore_interactions: epsilon decays linearly to 0 over this many interactions.
        latent_updates: Equation 1 steps after each interaction (default: the agent's
            ``updates_per_step`` x horizon, RILI's own ratio).
        replay: fraction of each Equation 1 batch drawn from the original partners' buffer
            (0: the paper's procedure, the new partner's interactions alone; 0.5 is more robust
            at small training budgets, see the module docstring).
        seed: seeds the environment stream, k-means, exploration and batch sampling.
        bank: a bank built before (:func:`build_bank`), instead of building one of ``bank_size``.
        buffer_size: interactions of the new partner kept (default: the agent's ``buffer_size``).

    :meth:`interact` is one whole interaction with a simulated partner. Where the partner's
    response comes from elsewhere (a person in the app), its two halves are called around it:
    :meth:`choose` the bank trajectory under the predicted z, then :meth:`observe` the finished
    interaction.
    """

    def __init__(self, agent: Agent, env: PartnerEnv, bank_size: int = 40, epsilon: float = 0.3,
                 explore_interactions: int = 50, latent_updates: int | None = None, replay: float = 0.0,
                 seed: int = 0, bank: TrajectoryBank | None = None, buffer_size: int | None = None) -> None:
        if agent.config.latent != "learned":
            raise ValueError(f"transfer needs a learned latent (rili, lili or sili); {agent.algorithm!r} has none")
        if not 0.0 <= epsilon <= 1.0:
            raise ValueError(f"epsilon must lie in [0, 1], got {epsilon}")
        if explore_interactions < 0:
            raise ValueError(f"explore_interactions must be >= 0, got {explore_interactions}")
        self.agent, self.env, self.seed = agent, env, int(seed)
        self.epsilon, self.explore_interactions = float(epsilon), int(explore_interactions)
        cfg = agent.config
        self.latent_updates = (int(round(cfg.updates_per_step * agent.horizon)) if latent_updates is None
                               else int(latent_updates))
        if self.latent_updates < 0:
            raise ValueError(f"latent_updates must be >= 0, got {self.latent_updates}")
        if not 0.0 <= replay < 1.0:
            raise ValueError(f"replay must lie in [0, 1), got {replay}")
        self.replay = float(replay)
        self.rng = np.random.default_rng(self.seed)
        self.bank = build_bank(agent.buffer, bank_size, seed=self.seed) if bank is None else bank
        # The new partner's interactions, a stream of their own (the encoder's history never mixes
        # partners); replayed windows are drawn from the agent's buffer of the original partners.
        self.buffer = InteractionBuffer(cfg.buffer_size if buffer_size is None else buffer_size, agent.horizon,
                                        agent.obs_dim, agent.act_dim, env.strategy_dim, cfg.reward_scale)
        self.interactions_done = 0

    def epsilon_at(self, i: int) -> float:
        """Exploration probability at interaction ``i`` (0-based)."""
        return decaying_epsilon(self.epsilon, self.explore_interactions, i)

    def scores(self, z: torch.Tensor) -> torch.Tensor:
        """The decoder's predicted total reward of every bank trajectory under z: (d,)."""
        return bank_scores(self.agent.decoder, self.bank.inputs.to(self.agent.device), z)

    def latent(self, info: dict) -> torch.Tensor:
        """z for the next interaction, from the new partner's last k interactions."""
        return self.agent.latent(self.buffer.recent_history(self.agent.config.history), info)

    def choose(self, z: torch.Tensor) -> tuple[int, bool, torch.Tensor]:
        """The bank row to execute under z: the decoder's best, or with probability epsilon_i one
        drawn uniformly. Returns the row, whether it was drawn, and the scores."""
        scores = self.scores(z)
        explored = bool(self.rng.random() < self.epsilon_at(self.interactions_done))
        choice = int(self.rng.integers(len(self.bank))) if explored else int(torch.argmax(scores))
        return choice, explored, scores

    def observe(self, step: dict[str, Any], info: dict) -> float:
        """Store a finished interaction with the new partner (:meth:`Agent.run_interaction`'s
        arrays and the ``info`` it began with), then take the Equation 1 steps; their mean loss."""
        self.buffer.add(step["obs"], step["next_obs"], step["actions"], step["rewards"], info["strategy"],
                        info["partner"])
        self.interactions_done += 1
        losses = []
        if self.buffer.can_sample():
            agent, cfg = self.agent, self.agent.config
            old = int(round(self.replay * cfg.batch_size)) if agent.buffer.can_sample() else 0
            for _ in range(self.latent_updates):
                windows = self.buffer.sample(cfg.batch_size - old, cfg.history, self.rng)
                if old:
                    windows = concat_windows(windows, agent.buffer.sample(old, cfg.history, self.rng))
                losses.append(float(agent.latent_update(windows)[2]))
        return float(np.mean(losses)) if losses else float("nan")

    def interact(self) -> dict[str, Any]:
        """One interaction with the new partner, then the encoder/decoder updates.

        Returns its ``reward`` (total), ``choice`` (bank row), ``explored``, the ``scores``
        and ``z`` it was chosen with, the executed ``actions``, ``partner`` and ``decoder_loss``.
        """
        if self.interactions_done == 0:
            obs, info = self.env.reset(seed=self.seed)
            self.buffer.start_stream()
        else:
            obs, info = self.env.reset()
        z = self.latent(info)
        choice, explored, scores = self.choose(z)
        plan = self.bank.actions[choice].numpy().astype(np.float64)
        step = self.agent.run_interaction(self.env, obs, z, policy=lambda _obs, t: plan[t])
        decoder_loss = self.observe(step, info)
        return {"reward": float(step["rewards"].sum()), "choice": choice, "explored": explored,
                "scores": scores.cpu(), "z": z.cpu(), "actions": step["actions"], "partner": info["partner"],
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

    def state_dict(self) -> dict[str, Any]:
        """The bank, the new partner's buffer and the settings (the networks live in the agent)."""
        return {"bank": self.bank.__dict__, "buffer": self.buffer.state_dict(), "seed": self.seed,
                "epsilon": self.epsilon, "explore_interactions": self.explore_interactions,
                "latent_updates": self.latent_updates, "replay": self.replay,
                "interactions": self.interactions_done}


def concat_windows(a: Windows, b: Windows) -> Windows:
    """One batch of the windows of ``a`` and then of ``b``."""
    return Windows(**{f.name: torch.cat([getattr(a, f.name), getattr(b, f.name)]) for f in fields(Windows)})


# -------------------------------------------------------------------- adapt
@dataclass
class AdaptResult:
    """What :func:`adapt` returns.

    Attributes:
        rewards: total reward of each interaction with the new partner, in order.
        agent: the adapted agent (for ``transfer`` a copy whose encoder and decoder adapted).
        transfer: the :class:`Transfer` run (bank, choices), ``None`` for the other methods.
        records: per-interaction extras (``choice``, ``explored`` for transfer).
    """

    method: str
    partner: str
    seed: int
    rewards: np.ndarray
    agent: Agent
    seconds: float
    transfer: Transfer | None = None
    records: list[dict[str, Any]] | None = None

    def save(self, out: str | os.PathLike) -> Path:
        """Write ``rewards.csv``, ``rewards.png`` and ``checkpoint.pt`` (plus ``transfer.pt``) into ``out``."""
        out = Path(out)
        columns = ["interaction", "reward"] + (["choice", "explored"] if self.transfer is not None else [])
        text = io.StringIO()
        writer = csv.writer(text)
        writer.writerow(columns)
        for i, reward in enumerate(self.rewards):
            row = [i + 1, f"{reward:.6g}"]
            if self.transfer is not None:
                row += [self.records[i]["choice"], int(self.records[i]["explored"])]
            writer.writerow(row)
        atomic_write_text(out / "rewards.csv", text.getvalue())
        plot_rewards(self.rewards, out / "rewards.png",
                     title=f"RILI-{self.method.capitalize()} on {self.agent.env_name}, partner {self.partner}")
        self.agent.save(out / "checkpoint.pt")
        if self.transfer is not None:
            atomic_torch_save(self.transfer.state_dict(), out / "transfer.pt")
        return out


def partner_env_kwargs(agent: Agent, partner: str, env_kwargs: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The environment arguments for ``agent`` facing ``partner`` alone, without switching.

    ``partner`` is a partner of the agent's pool or a built-in name of its environment; for a
    partner of your own pass ``env_kwargs={"partners": {partner: rule}}``. Other entries of
    ``env_kwargs`` (e.g. ``switch_prob``) override the training environment's.
    """
    extra = {"switch_prob": 0.0, **(env_kwargs or {})}
    own = extra.pop("partners", None)
    if own is None:
        agent.make_env(partner=partner)  # raises ValueError naming the accepted partners
        own = agent.env_kwargs.get("partners")
        if not (isinstance(own, Mapping) and partner in own):
            own = [partner]  # a built-in name: checkpoints keep the name, not the rule
    pool = agent.make_env(partners=own).partners  # resolves names, checks the rules
    if partner not in pool:
        raise ValueError(f"partner {partner!r} is not among the partners passed: {', '.join(pool)}")
    chosen = {partner: own[partner]} if isinstance(own, Mapping) else [partner]
    return {**agent.env_kwargs, **extra, "partners": chosen}


def adapt(agent: Agent, partner: str, method: str, interactions: int = 500, seed: int = 0,
          out: str | os.PathLike | None = None, progress: bool = True,
          env_kwargs: Mapping[str, Any] | None = None, **transfer_options: Any) -> AdaptResult:
    """Adapt the trained ``agent`` to ``partner`` for ``interactions`` interactions by ``method``.

    Args:
        agent: the trained agent; it is not modified (each method works on its own agent).
        partner: the new partner (see :func:`partner_env_kwargs`).
        method: ``"transfer"``, ``"scratch"`` or ``"resume"`` (see the module docstring).
        seed: seeds the new partner's stream and the method's randomness.
        out: if given, :meth:`AdaptResult.save` writes the results there.
        env_kwargs: partners of your own, or other environment overrides.
        **transfer_options: ``bank_size``, ``epsilon``, ``explore_interactions``,
            ``latent_updates``, ``replay`` of :class:`Transfer` (transfer only).
    """
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; accepted: {', '.join(METHODS)}")
    if interactions < 1:
        raise ValueError(f"interactions must be >= 1, got {interactions}")
    if transfer_options and method != "transfer":
        raise ValueError(f"{sorted(transfer_options)} apply to method 'transfer' only")
    kwargs = partner_env_kwargs(agent, partner, env_kwargs)
    started = time.perf_counter()
    transfer = records = None
    if method == "transfer":
        adapted = copy.deepcopy(agent)  # the caller's agent keeps its encoder and decoder
        transfer = Transfer(adapted, adapted.make_env(**kwargs), seed=seed, **transfer_options)
        records = transfer.learn(interactions, progress=progress)
        rewards = [r["reward"] for r in records]
    else:
        config = agent.config.to_dict()
        if method == "resume":
            config["warmup"] = 0  # the trained policy acts from the first interaction
        adapted = Agent(agent.env_name, agent.algorithm, seed=seed, env_kwargs=kwargs, **config)
        if method == "resume":
            # The trained networks and optimiser moments (copied: Adam would share the caller's
            # tensors), with the fresh agent's buffer, counters and random streams.
            trained, fresh = agent.state_dict(), adapted.state_dict()
            adapted.load_state_dict({**trained, "modules": copy.deepcopy(trained["modules"]),
                                     **{key: fresh[key] for key in ("buffer", "counters", "rng", "env_state")}})
        rewards = []
        adapted.learn(interactions, progress=progress, callback=lambda _agent, row: rewards.append(-row["cost"]))
    result = AdaptResult(method=method, partner=partner, seed=seed, rewards=np.asarray(rewards, dtype=float),
                         agent=adapted, seconds=time.perf_counter() - started, transfer=transfer, records=records)
    if out is not None:
        result.save(out)
    return result


def plot_rewards(rewards: np.ndarray, out: str | os.PathLike, title: str = "", window: int = 20) -> Path:
    """Reward per interaction (faint) and its running mean over ``window``; PNG (and PDF)."""
    from rili.plots import plot_training

    return plot_training({f"running mean ({window})": rewards}, out, title=title, window=window,
                         xlabel="interaction with the new partner", ylabel="reward per interaction")


# ---------------------------------------------------------------------- CLI
def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The arguments of ``rili adapt``."""
    parser.add_argument("run", help="run directory (or checkpoint file) of the trained agent")
    parser.add_argument("--partner", required=True, help="the new partner, e.g. new")
    parser.add_argument("--method", required=True, help=f"one of {', '.join(METHODS)}")
    parser.add_argument("--interactions", type=int, default=500)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", help="where to write (default RUN/adapt-PARTNER-METHOD-sSEED)")
    parser.add_argument("--bank-size", type=int, default=40, help="transfer: trajectories in the bank (d)")
    parser.add_argument("--epsilon", type=float, default=0.3, help="transfer: initial exploration probability")
    parser.add_argument("--explore-interactions", type=int, default=50,
                        help="transfer: interactions over which epsilon decays to 0")
    parser.add_argument("--replay", type=float, default=0.0,
                        help="transfer: fraction of each encoder/decoder batch replayed from the original partners")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def cmd_adapt(args: argparse.Namespace) -> int:
    """``rili adapt``: adapt the run in ``args.run`` to a new partner and write the results."""
    if args.method not in METHODS:
        raise ValueError(f"unknown method {args.method!r}; accepted: {', '.join(METHODS)}")
    run = Path(args.run)
    agent = Agent.load(run)
    run_dir = run if run.is_dir() else run.parent
    out = Path(args.out) if args.out else run_dir / f"adapt-{args.partner}-{args.method}-s{args.seed}"
    options = ({"bank_size": args.bank_size, "epsilon": args.epsilon,
                "explore_interactions": args.explore_interactions, "replay": args.replay}
               if args.method == "transfer" else {})
    print(f"adapting {agent.algorithm} on {agent.env_name} to partner {args.partner} by {args.method}: "
          f"{args.interactions} interactions, into {out}")
    result = adapt(agent, args.partner, args.method, interactions=args.interactions, seed=args.seed, out=out,
                   progress=not args.no_progress, **options)
    r = result.rewards
    print(f"done in {result.seconds:.0f} s: mean reward {r.mean():.1f} (first 50: {r[:50].mean():.1f}, "
          f"last 50: {r[-50:].mean():.1f}); {out / 'rewards.csv'}, {out / 'rewards.png'}, {out / 'checkpoint.pt'}")
    return 0
