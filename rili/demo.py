"""The README's first command: a short RILI training on Circle that ends in things to look at."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

import rili
from rili.agents import Agent
from rili.envs.rendering import save_gif
from rili.plots import plot_training, read_costs

EVAL_INTERACTIONS = 50  # per partner, in the demo's evaluation
EVAL_SEED = 12345  # Agent.evaluate's default seed, which the demo's evaluation uses


def stand_still_costs(env: str = "circle", interactions: int = EVAL_INTERACTIONS, seed: int = EVAL_SEED,
                      **env_kwargs: Any) -> dict[str, float]:
    """Mean cost per interaction of an agent that never moves (zero actions at every step), against each
    partner of ``env``'s pool, played as :meth:`~rili.agents.Agent.evaluate` plays a trained agent: one
    partner at a time, no switching, ``interactions`` interactions from ``reset(seed=seed)`` on."""
    if interactions < 1:
        raise ValueError(f"interactions must be >= 1, got {interactions}")
    pool = rili.make(env, **env_kwargs).partners
    costs = {}
    for name, dynamics in pool.items():
        partner_env = rili.make(env, **{**env_kwargs, "partners": {name: dynamics}, "switch_prob": 0.0})
        zero = np.zeros(partner_env.action_space.shape, dtype=partner_env.action_space.dtype)
        played = []
        partner_env.reset(seed=seed)
        for i in range(interactions):
            if i:
                partner_env.reset()
            total = 0.0
            for _ in range(partner_env.horizon):
                total += float(partner_env.step(zero)[1])
            played.append(-total)
        partner_env.close()
        costs[name] = float(np.mean(played))
    return costs


def stand_still_cost(env: str = "circle", interactions: int = EVAL_INTERACTIONS, seed: int = EVAL_SEED,
                     **env_kwargs: Any) -> float:
    """The mean over the partners of :func:`stand_still_costs`: the cost a learned policy must beat."""
    costs = stand_still_costs(env, interactions, seed, **env_kwargs)
    return float(np.mean(list(costs.values())))

# Enough for the default recipe's cost to fall by three quarters (docs/recipes.md): at commit 90979da (2026-12-24,
# a 2-core AMD EPYC) evaluation 184 / 249 / 294 against the never-moving policy's 1 045 (README).
DEFAULT_INTERACTIONS = 1500


def run_demo(out: str | Path = "demo", interactions: int = DEFAULT_INTERACTIONS, seed: int = 0,
             progress: bool = True, precision: str | None = None) -> dict:
    """Train RILI (the default recipe) on Circle with Dynamics 1-3 (switching with probability 0.01) for
    ``interactions``, then write ``training.png`` (cost against interaction), ``rili-circle.gif`` (the learned behaviour
    with each partner) and ``evaluation.txt``. A rerun resumes the run in ``out/run``. ``precision``: the agent's
    (:class:`~rili.agents.config.AgentConfig`; None: float32, or on a rerun the run's)."""
    if interactions < 1:
        raise ValueError(f"--interactions must be at least 1, got {interactions}")
    out = Path(out)
    run_dir = out / "run"
    started = time.perf_counter()
    if (run_dir / "checkpoint.pt").exists():
        agent = Agent.load(run_dir / "checkpoint.pt", precision=precision)
    else:
        agent = Agent("circle", "rili", seed=seed, **({} if precision is None else {"precision": precision}))
    agent.learn(max(0, interactions - agent.interactions_done), progress=progress, log_dir=run_dir,
                checkpoint_every=100)
    train_seconds = time.perf_counter() - started
    never_moving = stand_still_cost(interactions=EVAL_INTERACTIONS, seed=EVAL_SEED, **agent.env_kwargs)

    curve = plot_training({"RILI": read_costs(run_dir / "progress.csv")}, out / "training.png",
                          title=f"RILI ({agent.config.recipe} recipe) on Circle, Dynamics 1-3 switching (p = 0.01)",
                          reference={"never moving": never_moving})
    results = agent.evaluate(interactions=EVAL_INTERACTIONS, seed=EVAL_SEED)
    frames = []
    for partner in agent.env.partners:
        env = agent.make_env(partner=partner, render_mode="rgb_array", switch_prob=0.0)
        frames += agent.rollout(env, 3, seed=seed, render=True)["frames"]
        env.close()
    gif = save_gif(frames, out / "rili-circle.gif")

    lines = [f"RILI on Circle after {agent.interactions_done} interactions ({train_seconds:.0f} s of training)",
             "mean cost per interaction (mean action, no switching, 50 interactions each):"]
    lines += [f"  {name:<10} {r['mean_cost']:7.1f} +- {r['sem']:.1f}" for name, r in results.items()]
    lines.append(f"  (an agent that never moves costs {never_moving:.0f}, measured the same way)")
    text = "\n".join(lines)
    (out / "evaluation.txt").write_text(text + "\n")
    print(text)
    print(f"wrote {curve}, {gif}, {out / 'evaluation.txt'}")
    return {"agent": agent, "results": results, "plot": curve, "gif": gif}
