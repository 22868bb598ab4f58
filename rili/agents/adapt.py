"""Adapting a trained agent to a new partner: RILI-Transfer, RILI-Scratch and RILI-Resume.

The paper's second experiment ("Playing With New Partner Dynamics") deploys an agent trained
with Dynamics 1-3 against a partner it has never met and compares three ways to adapt:

- ``transfer`` (RILI-Transfer, :class:`rili.agents.transfer.Transfer`): the policy is frozen;
  a bank of trajectories from the original partners is ranked by the decoder under the
  predicted z, and the encoder and decoder adapt on the new partner's interactions;
- ``scratch`` (RILI-Scratch): a fresh agent of the same configuration, trained on the new
  partner alone (in one stream: without the training's fresh starts, ``fresh_history``);
- ``resume`` (RILI-Resume): the trained encoder, decoder, policy and critics (and their
  optimisers) keep training with full RILI updates, on a fresh buffer of the new partner's data.

Example::

    agent = Agent.load("runs/circle-rili-default-s0")
    result = adapt(agent, "new", "transfer", interactions=500, out="runs/circle-rili-default-s0/adapt-new-transfer")
    print(result.rewards[:100].mean())

or ``rili adapt runs/circle-rili-default-s0 --partner new --method transfer``.
"""

from __future__ import annotations

import copy
import csv
import io
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from rili.agents.agent import Agent
from rili.agents.transfer import Transfer
from rili.io import atomic_torch_save, atomic_write_text

METHODS = ("transfer", "scratch", "resume")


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
                record = self.records[i]
                row += [record["choice"], int(record["explored"])]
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
        **transfer_options: fields of :class:`~rili.agents.transfer.TransferConfig` (transfer only).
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
        adapted = new_partner_agent(agent, kwargs, seed, resume=(method == "resume"))
        rewards = []
        adapted.learn(interactions, progress=progress, callback=lambda _agent, row: rewards.append(-row["cost"]))
    result = AdaptResult(method=method, partner=partner, seed=seed, rewards=np.asarray(rewards, dtype=float),
                         agent=adapted, seconds=time.perf_counter() - started, transfer=transfer, records=records)
    if out is not None:
        result.save(out)
    return result


def new_partner_agent(agent: Agent, env_kwargs: Mapping[str, Any], seed: int, resume: bool) -> Agent:
    """RILI-Scratch's agent (``resume=False``: a fresh one of ``agent``'s configuration) or RILI-Resume's (the trained
    networks and optimiser moments, with a fresh buffer, counters and random streams), playing ``env_kwargs``."""
    config = agent.config.to_dict()
    # The new partner's interactions are one stream, as RILI-Transfer's and a person's are: a training's fresh
    # starts (fresh_history, fresh_partner: a training device for the original partners) would restart it.
    config.update(fresh_history=0.0, fresh_partner=False)
    if resume:
        config["warmup"] = 0  # the trained policy acts from the first interaction
    adapted = Agent(agent.env_name, agent.algorithm, seed=seed, env_kwargs=dict(env_kwargs), **config)
    if resume:
        # The trained networks and optimiser moments (copied: Adam would share the caller's
        # tensors), with the fresh agent's buffer, counters and random streams.
        trained, fresh = agent.state_dict(), adapted.state_dict()
        adapted.load_state_dict({**trained, "modules": copy.deepcopy(trained["modules"]),
                                 **{key: fresh[key] for key in ("buffer", "counters", "rng", "env_state")}})
    return adapted


def plot_rewards(rewards: np.ndarray, out: str | os.PathLike, title: str = "", window: int = 20) -> Path:
    """Reward per interaction (faint) and its running mean over ``window``; PNG (and PDF)."""
    from rili.plots import plot_training

    return plot_training({f"running mean ({window})": rewards}, out, title=title, window=window,
                         xlabel="interaction with the new partner", ylabel="reward per interaction")
