"""Where a Circle agent's evaluation cost comes from: the chase of the partner where it is, and the excess.

    python benchmarks/circle_chase_gap.py CHECKPOINT [--steps dynamics3 ...]

plays the evaluation (mean action, no switching, 190 interactions per partner, seed 12345) and prints, per partner,
the mean cost, the *ideal chase* (the cost of the same interactions had the agent moved straight at the partner's
position at full speed: each step the displacement clipped to the action box, which is optimal for a known target),
the excess of the one over the other, how often the agent ended outside the unit circle (what the partners react
to), and per partner angle the same. ``--steps`` prints, for the first 8 interactions with each partner named, the
distance to the partner after each step beside the ideal chase's, and the final radius: an agent that reaches the
partner and then drifts away towards the side it wants to end on shows here.

The ideal chase is no bound on influence (where the partner goes next is what influence chooses), but with the
partner's positions the agent itself met, every cost above it is imprecision of the chase within the interaction.
"""

from __future__ import annotations

import argparse

import numpy as np

from rili.agents import Agent


def chase_distances(target: np.ndarray, start: np.ndarray, horizon: int, max_move: float) -> np.ndarray:
    """The distance to ``target`` after each of ``horizon`` steps of moving straight at it, each coordinate at most
    ``max_move`` per step (the projection onto the reachable box, so no path is nearer at any step)."""
    x, distances = start.astype(np.float64), []
    for _ in range(horizon):
        x = x + np.clip(target - x, -max_move, max_move)
        distances.append(float(np.linalg.norm(x - target)))
    return np.array(distances)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("checkpoint")
    parser.add_argument("--interactions", type=int, default=190)
    parser.add_argument("--steps", nargs="*", default=[], metavar="PARTNER")
    args = parser.parse_args()
    agent = Agent.load(args.checkpoint)
    env = agent.make_env()
    if env.spec is None or not env.spec.id.startswith("rili/Circle"):
        raise SystemExit(f"{args.checkpoint} is an agent of {agent.env_name}, not Circle")
    start, horizon, max_move = np.array(env.start), env.horizon, env.max_move
    env.close()
    for name in agent.env.partners:
        env = agent.make_env(partner=name, switch_prob=0.0)
        played = agent.rollout(env, args.interactions, seed=12345, policy="mean")
        env.close()
        costs, partners = np.array(played["costs"]), np.array(played["strategies"])
        paths = [start + np.cumsum(actions, axis=0) for actions in played["actions"]]
        ideal = np.array([100 * chase_distances(p, start, horizon, max_move).sum() for p in partners])
        radius = np.array([np.linalg.norm(path[-1]) for path in paths])
        angles = np.degrees(np.arctan2(partners[:, 1], partners[:, 0])).round()
        print(f"{name}: cost {costs.mean():.1f}, ideal chase {ideal.mean():.1f}, excess {(costs - ideal).mean():.1f}; "
              f"ended outside {np.mean(radius > 1):.2f}")
        for angle in np.unique(angles):
            k = angles == angle
            if k.sum() >= 3:
                print(f"  partner at {angle:4.0f} deg: {k.sum():3d} interactions, cost {costs[k].mean():6.1f}, "
                      f"ideal chase {ideal[k].mean():6.1f}, ended outside {np.mean(radius[k] > 1):.2f}, "
                      f"final radius {radius[k].mean():.3f}")
        if name in args.steps:
            for path, partner, angle in list(zip(paths, partners, angles))[:8]:
                reached = np.linalg.norm(path - partner, axis=1)
                ideal_steps = chase_distances(partner, start, horizon, max_move)
                print(f"  {angle:4.0f} deg, distance after each step: {' '.join(f'{d:.2f}' for d in reached)}"
                      f" | ideal chase {' '.join(f'{d:.2f}' for d in ideal_steps)} | final radius "
                      f"{np.linalg.norm(path[-1]):.3f}")


if __name__ == "__main__":
    main()
