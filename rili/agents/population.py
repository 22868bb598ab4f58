"""A population: S agents of one environment and algorithm, trained in lockstep by one batched update.

Every member is an ordinary :class:`~rili.agents.agent.Agent` — its own seed, environment
stream, replay buffer, random generators, temperature and partner state — whose weights are
slices of tensors stacked along a leading member dimension. The update is the agent's own
(:meth:`Agent.latent_loss`, :meth:`Agent.critic_loss`, :meth:`Agent.actor_loss`), run for all
members at once by ``torch.func.vmap`` over the stacked weights, so each dispatched op does the
work of S members with S-times larger matmuls. One optimiser steps all members' slices together:
Adam is elementwise, so each slice follows exactly the Adam its member would run alone. Member k
is therefore the agent trained alone with seed k (to float tolerance); acting and storing
interactions stay each member's own.

On disk a population is a directory with ``population.json`` and one run directory per member
(by default ``seed-K/`` inside it; the manifest records where), holding that member's ordinary
checkpoint (``checkpoint.pt``), which every command that reads a run accepts.

Example::

    population = Population("circle", "rili", seeds=range(4))
    population.learn(2000, log_dir="runs/circle-rili")
    print([r["dynamics1"]["mean_cost"] for r in population.evaluate(interactions=100)])
    alone = population.members[2]  # an Agent
"""

from __future__ import annotations

import json
import os
import time
from collections import deque
from pathlib import Path
from types import SimpleNamespace
from typing import Any, Callable, Iterable, Sequence

import numpy as np
import torch
from torch import nn
from torch.func import functional_call, vmap

from rili.agents.agent import Agent, read_checkpoint
from rili.envs.core import InteractionRecord
from rili.io import atomic_torch_save, atomic_write_json

POPULATION_FILE = "population.json"
POPULATION_FORMAT = "rili-population-v1"
CHECKPOINT, PREVIOUS = "checkpoint.pt", "checkpoint.prev.pt"
OPTIMISERS = ("actor_opt", "critic_opt", "alpha_opt", "latent_opt")
# What of a sampled batch the update reads, stacked over members.
BATCH_FIELDS = ("obs", "next_obs", "actions", "rewards", "window", "next_first_obs", "strategy", "next_strategy")


def check_seeds(seeds: Iterable[int]) -> list[int]:
    """``seeds`` as a list, or ValueError if it is empty, repeats a seed or holds a negative one."""
    seeds = [int(s) for s in seeds]
    if not seeds:
        raise ValueError("a population needs at least one seed")
    repeated = sorted({s for s in seeds if seeds.count(s) > 1})
    if repeated:
        raise ValueError(f"seeds must differ, got {repeated} more than once")
    if min(seeds) < 0:
        raise ValueError(f"seeds must be >= 0, got {min(seeds)}")
    return seeds


def member_dir(directory: str | os.PathLike, seed: int) -> Path:
    """Where a population in ``directory`` keeps the member with ``seed`` unless told otherwise."""
    return Path(directory) / f"seed-{seed}"


def member_dirs(directory: str | os.PathLike) -> dict[int, Path]:
    """The run directory of each member (by seed) of the population saved in ``directory``."""
    record = read_population(directory)
    return {int(seed): Path(directory) / path for seed, path in zip(record["seeds"], record["members"])}


def stacked_views(tensors: list[torch.Tensor]) -> torch.Tensor:
    """The members' ``tensors`` stacked into one (with the first's requires_grad), each member's becoming a view of
    its slice, so that what is stepped in place is what every member acts with."""
    stacked = torch.stack([t.detach() for t in tensors]).requires_grad_(tensors[0].requires_grad)
    for k, t in enumerate(tensors):
        t.data = stacked.data[k]
    return stacked


class _Networks(nn.Module):
    """The lead member's networks as one module, so that ``functional_call`` can run any of their
    methods under another member's weights: ``forward(fn, *args)`` is ``fn(*args)``."""

    def __init__(self, modules: dict[str, nn.Module]) -> None:
        super().__init__()
        self.nets = nn.ModuleDict(modules)

    def forward(self, fn: Callable[..., Any], *args: Any) -> Any:
        return fn(*args)


class Population:
    """S agents of one environment and algorithm (one per seed), trained together.

    Args:
        env, algorithm, env_kwargs, recipe, **overrides: as for :class:`Agent`, shared by all members.
        seeds: one member per seed (distinct, >= 0).
    """

    def __init__(self, env: str = "circle", algorithm: str = "rili", *, seeds: Iterable[int] = (0,),
                 env_kwargs: dict[str, Any] | None = None, recipe: str | None = None, **overrides: Any) -> None:
        members = [Agent(env, algorithm, seed=seed, env_kwargs=env_kwargs, recipe=recipe, **overrides)
                   for seed in check_seeds(seeds)]
        self._bind(members)

    @classmethod
    def from_members(cls, members: Sequence[Agent]) -> "Population":
        """A population of existing agents (e.g. loaded checkpoints): same environment, algorithm,
        configuration and progress, different seeds. Their weights move into the stacked tensors."""
        population = cls.__new__(cls)
        population._bind(list(members))
        return population

    # ------------------------------------------------------------- stacking
    def _bind(self, members: list[Agent]) -> None:
        if not members:
            raise ValueError("a population needs at least one member")
        check_seeds(m.seed for m in members)
        lead = members[0]
        for m in members[1:]:
            if (m.env_name, m.env_kwargs, m.algorithm, m.config) != (lead.env_name, lead.env_kwargs, lead.algorithm,
                                                                      lead.config):
                raise ValueError("members must share environment, its arguments, algorithm and configuration; "
                                 f"seed {m.seed} differs from seed {lead.seed}")
            if (m.interactions_done, m.updates_done) != (lead.interactions_done, lead.updates_done):
                raise ValueError(f"members must be at the same point of training: seed {m.seed} has "
                                 f"{m.interactions_done} interactions, seed {lead.seed} {lead.interactions_done}")
        self.members, self.config, self.device = members, lead.config, lead.device
        nets = {name: module for name, module in lead.modules().items() if isinstance(module, nn.Module)}
        self._networks = _Networks(nets)
        # Each member's parameters become views of one stacked tensor per parameter: what the
        # optimisers step in place is what every member acts with.
        self.params: dict[str, torch.Tensor] = {}
        stacked_of: dict[int, torch.Tensor] = {}  # id(lead's parameter) -> its stacked tensor
        for name in nets:
            per_member = [dict(m.modules()[name].named_parameters()) for m in members]
            for pname, first in per_member[0].items():
                stacked = stacked_views([pm[pname] for pm in per_member])
                self.params[f"nets.{name}.{pname}"] = stacked_of[id(first)] = stacked
        self.log_alpha = stacked_of[id(lead.log_alpha)] = stacked_views([m.log_alpha for m in members])
        self._targets = [p for n, p in self.params.items() if n.startswith("nets.critic_target.")]
        self._critics = [p for n, p in self.params.items() if n.startswith("nets.critic.")]
        # Buffers too: each member runs with its own.
        for name in nets:
            per_member = [dict(m.modules()[name].named_buffers()) for m in members]
            for bname in per_member[0]:
                self.params[f"nets.{name}.{bname}"] = stacked_views([pm[bname] for pm in per_member])
        # One Adam per member optimiser, over the stacked tensors, with the members' states stacked.
        self.optimisers: dict[str, torch.optim.Optimizer] = {}
        for attr in OPTIMISERS:
            if not hasattr(lead, attr):
                continue
            own = [getattr(m, attr) for m in members]
            group = own[0].param_groups[0]
            params = [stacked_of[id(p)] for p in group["params"]]
            optimiser = torch.optim.Adam(params, **own[0].defaults)
            for i, p in enumerate(params):
                states = [o.state.get(o.param_groups[0]["params"][i], {}) for o in own]
                if states[0]:
                    optimiser.state[p] = {key: value.clone() if key == "step" else torch.stack([s[key] for s in states])
                                          for key, value in states[0].items()}
            self.optimisers[attr] = optimiser

    def _per_member(self, fn: Callable[..., Any]) -> Callable[..., Any]:
        """``fn`` (a method of the lead's networks) vmapped over members: called with the stacked
        weights and arguments stacked along dim 0, it runs each member's slice under its weights."""
        return vmap(lambda params, *args: functional_call(self._networks, params, (fn, *args)))

    def _export_optimisers(self) -> None:
        """Copy each member's slice of the stacked optimiser states into the member's own optimisers
        (what its checkpoint holds)."""
        for attr, optimiser in self.optimisers.items():
            for k, member in enumerate(self.members):
                own = getattr(member, attr)
                for p_own, p in zip(own.param_groups[0]["params"], optimiser.param_groups[0]["params"]):
                    state = optimiser.state.get(p)
                    if state:
                        own.state[p_own] = {key: value.clone() if key == "step" else value[k].clone()
                                            for key, value in state.items()}

    # ------------------------------------------------------------- learning
    @property
    def seeds(self) -> list[int]:
        return [m.seed for m in self.members]

    @property
    def interactions_done(self) -> int:
        return self.members[0].interactions_done

    def __len__(self) -> int:
        return len(self.members)

    def observe(self, records: Sequence[InteractionRecord]) -> list[dict[str, float]]:
        """Each member learns from its finished interaction: store them, then take the updates
        due (the same number for every member) as batched updates. Returns each member's mean losses."""
        if len(records) != len(self.members):
            raise ValueError(f"observe takes one record per member ({len(self.members)}), got {len(records)}")
        due = {m.store(r) for m, r in zip(self.members, records)}
        if len(due) != 1:
            raise RuntimeError(f"members out of lockstep: updates due {sorted(due)}")
        n = due.pop()
        sums: dict[str, torch.Tensor] = {}
        for _ in range(n):
            for key, value in self.update().items():
                sums[key] = sums.get(key, 0.0) + value
        return [{key: float(value[k]) / n for key, value in sums.items()} for k in range(len(self.members))]

    def update(self) -> dict[str, torch.Tensor]:
        """One gradient update of every member (:meth:`Agent.update`, batched): (S,) statistics.

        In bfloat16 (the members' ``precision``) the agent's losses run their forward passes under autocast
        here too; under ``vmap`` autocast multiplies in bfloat16 but adds a layer's bias in float32
        (pytorch/pytorch#192617), so a member matches the agent alone to bfloat16's tolerance, not float32's."""
        lead, cfg, dev, members = self.members[0], self.config, self.device, self.members
        b, h, s = cfg.batch_size, lead.horizon, len(members)
        sampled = [m.sample_windows() for m in members]
        w = {f: torch.stack([getattr(x, f) for x in sampled]).to(dev) for f in BATCH_FIELDS}
        # each member's own scale (reward_scale=None derives it from that member's warm-up)
        scales = [m.reward_scale for m in members]
        rewards = (w["rewards"] * scales[0] if len(set(scales)) == 1
                   else w["rewards"] * torch.tensor(scales, device=dev).view(s, 1, 1))
        p = self.params
        stats: dict[str, torch.Tensor] = {}

        # 1. The latent strategy of interaction n and of n + 1 (Equation 1 trains E and D).
        if cfg.latent == "learned":
            refine_at = (torch.stack([m.refine_steps(b) for m in members]),) if lead.refines else ()
            latent_loss, z, z_next = self._per_member(lead.latent_loss)(p, w["window"], w["next_obs"],
                                                                        w["actions"], rewards, *refine_at)
            optimiser = self.optimisers["latent_opt"]
            optimiser.zero_grad(set_to_none=True)
            latent_loss.sum().backward()  # members are independent: each slice gets its own gradient
            optimiser.step()
            z, z_next, stats["decoder_loss"] = z.detach(), z_next.detach(), latent_loss.detach()
        elif cfg.latent == "oracle":
            z, z_next = w["strategy"], w["next_strategy"]
        else:
            z = z_next = torch.zeros(s, b, 0, device=dev)
        if cfg.stability_weight > 0:  # SILI: reward a latent strategy that stays put
            rewards = rewards.clone()
            z_start = z[:, :, 0] if z.dim() == 4 else z  # the interaction's own z, before refining
            rewards[:, :, -1] -= cfg.stability_weight * (z_next - z_start).pow(2).sum(-1)

        # 2. SAC on every step of interaction n (Equation 2).
        x, x_next = vmap(lambda obs, next_obs, first, r, z_, zn: lead.transition_inputs(
            SimpleNamespace(obs=obs, next_obs=next_obs, next_first_obs=first, rewards=r), z_, zn))(
            w["obs"], w["next_obs"], w["next_first_obs"], w["rewards"], z, z_next)
        a = w["actions"].reshape(s, b * h, -1)
        alpha = self.log_alpha.exp().detach()
        noise_next = torch.stack([torch.randn((b * h, lead.act_dim), generator=m.torch_rng) for m in members]).to(dev)
        critic_loss = self._per_member(lead.critic_loss)(p, x, a, x_next, rewards.reshape(s, -1), noise_next, alpha)
        optimiser = self.optimisers["critic_opt"]
        optimiser.zero_grad(set_to_none=True)
        critic_loss.sum().backward()
        optimiser.step()

        noise = torch.stack([torch.randn((b * h, lead.act_dim), generator=m.torch_rng) for m in members]).to(dev)
        actor_loss, alpha_loss = self._per_member(lead.actor_loss)(p, x, noise, alpha, self.log_alpha)
        actor_opt, alpha_opt = self.optimisers["actor_opt"], self.optimisers["alpha_opt"]
        actor_opt.zero_grad(set_to_none=True)
        alpha_opt.zero_grad(set_to_none=True)
        (actor_loss + alpha_loss if cfg.autotune_alpha else actor_loss).sum().backward()
        actor_opt.step()
        if cfg.autotune_alpha:
            alpha_opt.step()

        with torch.no_grad():
            torch._foreach_lerp_(self._targets, self._critics, cfg.tau)
        for m in members:
            m.updates_done += 1
        stats.update(critic_loss=critic_loss.detach(), actor_loss=actor_loss.detach(), alpha=alpha)
        return stats

    def learn(self, interactions: int, progress: bool = True, log_dir: str | os.PathLike | None = None,
              checkpoint_every: int | None = None, callback: Callable[[Agent, dict], None] | None = None,
              member_dirs: Sequence[str | os.PathLike] | None = None) -> "Population":
        """Train every member for ``interactions`` more interactions, in lockstep.

        Each member plays its own interaction (:meth:`Agent.reset`, :meth:`Agent.next_latent`,
        :meth:`Agent.run_interaction`), then :meth:`observe` updates them all. With ``log_dir``,
        each member logs to its run directory (``member_dirs``, one per member; default
        ``log_dir/seed-K``): ``progress.csv`` and TensorBoard, as :meth:`Agent.learn`, whose
        ``seconds`` are the population's wall time per interaction; and the population is saved
        (:meth:`save`) every ``checkpoint_every`` interactions and at the end.
        ``callback(member, row)`` is called for each member after every interaction.
        """
        from rili.logs import RunLog  # lazy: TensorBoard's import is slow

        if interactions < 0:
            raise ValueError(f"interactions must be >= 0, got {interactions}")
        if checkpoint_every is not None and checkpoint_every < 1:
            raise ValueError(f"checkpoint_every must be >= 1, got {checkpoint_every}")
        dirs = self._member_dirs(log_dir, member_dirs) if log_dir is not None else None
        logs = [RunLog(d, resume_at=m.interactions_done) for d, m in zip(dirs, self.members)] if dirs else None
        bar = None
        if progress:
            from tqdm.auto import tqdm
            lead = self.members[0]
            bar = tqdm(total=interactions, unit="int",
                       desc=f"{lead.algorithm} on {lead.env_name}, {len(self)} seeds")
        recent_costs: deque[float] = deque(maxlen=50)
        saved_at = None
        try:
            for _ in range(interactions):
                started = time.perf_counter()
                records = []
                for m in self.members:
                    obs, info = m.reset()
                    records.append(m.run_interaction(m.env, obs, info, m.next_latent(info)))
                losses = self.observe(records)
                seconds = time.perf_counter() - started
                recent_costs.append(float(np.mean([r.cost for r in records])))
                for k, (m, record) in enumerate(zip(self.members, records)):
                    row = m.progress_row(record, losses[k], seconds)
                    if logs is not None:
                        logs[k].write(row)
                    if callback is not None:
                        callback(m, row)
                if bar is not None:
                    bar.update(1)
                    bar.set_postfix(mean_cost=f"{np.mean(recent_costs):.1f}")
                if logs is not None and checkpoint_every and self.interactions_done % checkpoint_every == 0:
                    for log in logs:
                        log.flush()
                    self.save(log_dir, dirs)
                    saved_at = self.interactions_done
        finally:
            if bar is not None:
                bar.close()
            for log in logs or []:
                log.close()
        if log_dir is not None and saved_at != self.interactions_done:
            self.save(log_dir, dirs)
        return self

    def evaluate(self, partners: list[str] | None = None, interactions: int = 100, seed: int = 12345,
                 deterministic: bool = True) -> list[dict[str, dict[str, Any]]]:
        """:meth:`Agent.evaluate` of every member, in seed order."""
        return [m.evaluate(partners, interactions=interactions, seed=seed, deterministic=deterministic)
                for m in self.members]

    # ------------------------------------------------------------ checkpoints
    def member_state_dict(self, k: int) -> dict[str, Any]:
        """Member k's ordinary checkpoint (:meth:`Agent.state_dict`), its tensors its own."""
        self._export_optimisers()
        state = self.members[k].state_dict()
        state["log_alpha"] = state["log_alpha"].clone()
        # Module tensors are views of the stacked ones: copy them, or a save would write all members'.
        state["modules"] = {name: {key: value.clone() if isinstance(value, torch.Tensor) else value
                                   for key, value in module.items()} if name in self._networks.nets else module
                            for name, module in state["modules"].items()}
        return state

    def _member_dirs(self, directory: str | os.PathLike, given: Sequence[str | os.PathLike] | None) -> list[Path]:
        if given is None:
            return [member_dir(directory, m.seed) for m in self.members]
        if len(given) != len(self.members):
            raise ValueError(f"member_dirs: one per member ({len(self.members)}), got {len(given)}")
        return [Path(d) for d in given]

    def save(self, directory: str | os.PathLike, member_dirs: Sequence[str | os.PathLike] | None = None) -> Path:
        """Write every member's checkpoint into its run directory (``member_dirs``, one per member;
        default ``directory/seed-K``) and ``directory/population.json``, which records them.

        Each member's previous checkpoint is kept as ``checkpoint.prev.pt`` until the new one is
        written, so a kill part way through leaves every member a checkpoint at a common point:
        :meth:`load` resumes all of them from there."""
        directory = Path(directory)
        dirs = self._member_dirs(directory, member_dirs)
        for k, (m, folder) in enumerate(zip(self.members, dirs)):
            path = folder / CHECKPOINT
            if path.exists():
                os.replace(path, path.with_name(PREVIOUS))
            atomic_torch_save(self.member_state_dict(k), path)
        lead = self.members[0]
        atomic_write_json(directory / POPULATION_FILE, {
            "format": POPULATION_FORMAT, "env": lead.env_name, "algorithm": lead.algorithm,
            "seeds": self.seeds, "members": [os.path.relpath(d, directory) for d in dirs],
            "interactions": self.interactions_done})
        return directory

    @classmethod
    def load(cls, directory: str | os.PathLike, device: str | None = None, precision: str | None = None,
             **env_kwargs: Any) -> "Population":
        """Rebuild a population saved by :meth:`save` (all members at the latest interaction count
        that every one of them has a checkpoint for); ``device`` and ``precision`` as for :meth:`Agent.load`."""
        candidates = []  # per member: {interactions: checkpoint path}
        for folder in member_dirs(directory).values():
            found = {}
            for name in (CHECKPOINT, PREVIOUS):
                path = folder / name
                if path.exists():
                    found[read_checkpoint(path)["counters"]["interactions"]] = path
            candidates.append(found)
        common = set.intersection(*(set(c) for c in candidates))
        if not common:
            raise ValueError(f"{directory}: the members' checkpoints share no point of training "
                             f"({[sorted(c) for c in candidates]} interactions); cannot resume the population")
        point = max(common)
        return cls.from_members([Agent.load(c[point], device=device, precision=precision, **env_kwargs)
                                 for c in candidates])


def read_population(directory: str | os.PathLike) -> dict[str, Any]:
    """``population.json`` of a population directory, or ValueError if it is not one."""
    path = Path(directory) / POPULATION_FILE
    if not path.exists():
        raise ValueError(f"{directory} holds no {POPULATION_FILE}: not a population directory")
    try:
        record = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path} is not readable JSON: {exc}") from None
    if not isinstance(record, dict) or record.get("format") != POPULATION_FORMAT:
        raise ValueError(f"{path} is not a rili population (expected format {POPULATION_FORMAT})")
    return record


__all__ = ["Population", "check_seeds", "member_dir", "member_dirs", "read_population"]
