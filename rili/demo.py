"""The README's first command: a short RILI training on Circle that ends in things to look at."""

from __future__ import annotations

import time
from pathlib import Path

from rili.agents import Agent
from rili.envs.rendering import save_gif
from rili.plots import plot_training, read_costs

# Mean cost per interaction of an agent that never moves, on Dynamics 1-3 (measured beside the
# authors' implementation: docs/results.md, "The authors' implementation, measured here").
STAND_STILL_COST = 1064
# Enough for the default recipe's cost to fall by three quarters (docs/recipes.md): about 1 100 s of training on one
# thread (session 13, AMD EPYC, beside another training); evaluation 156 / 226 / 332 (session 25) against the
# never-moving 1 064.
DEFAULT_INTERACTIONS = 1500


def run_demo(out: str | Path = "demo", interactions: int = DEFAULT_INTERACTIONS, seed: int = 0,
             progress: bool = True, precision: str | None = None) -> dict:
    """Train RILI (the default recipe) on Circle with Dynamics 1-3 (switching with probability 0.01) for
    ``interactions``, then write ``training.png`` (cost against interaction), ``rili-circle.gif`` (the learned behaviour
    with each partner) and ``evaluation.txt``. A rerun resumes the run in ``out/run``. ``precision``: the agent's
    (:class:`~rili.agents.config.AgentConfig`; None: float32, or on a rerun the run's)."""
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

    curve = plot_training({"RILI": read_costs(run_dir / "progress.csv")}, out / "training.png",
                          title=f"RILI ({agent.config.recipe} recipe) on Circle, Dynamics 1-3 switching (p = 0.01)",
                          reference={"never moving": STAND_STILL_COST})
    results = agent.evaluate(interactions=50)
    frames = []
    for partner in agent.env.partners:
        env = agent.make_env(partner=partner, render_mode="rgb_array", switch_prob=0.0)
        frames += agent.rollout(env, 3, seed=seed, render=True)["frames"]
        env.close()
    gif = save_gif(frames, out / "rili-circle.gif")

    lines = [f"RILI on Circle after {agent.interactions_done} interactions ({train_seconds:.0f} s of training)",
             "mean cost per interaction (mean action, no switching, 50 interactions each):"]
    lines += [f"  {name:<10} {r['mean_cost']:7.1f} +- {r['sem']:.1f}" for name, r in results.items()]
    lines.append(f"  (an agent that never moves costs about {STAND_STILL_COST})")
    text = "\n".join(lines)
    (out / "evaluation.txt").write_text(text + "\n")
    print(text)
    print(f"wrote {curve}, {gif}, {out / 'evaluation.txt'}")
    return {"agent": agent, "results": results, "plot": curve, "gif": gif}
