"""How well can the last k Tower interactions tell the builder? The exact posterior, as a bound for a learned latent.

    python benchmarks/tower_posterior_bound.py --k 4

Draws a builder (one of the four trained ones, uniformly), k interactions of uniformly random pushes
with it and a (k + 1)-th; scores each builder's likelihood of the k rewards seen by simulating the
human (``build_tower``, the default closeness) ``--sims`` times per interaction, and prints: how often
the posterior's most likely builder is the true one, and the error of its predicted reward for the
(k + 1)-th interaction (scaled rewards: one misplaced block is 2.0) against the true builder's expected
reward and a constant's (the mean reward of random pushes). docs/recipes.md ("A belief over partner
types") compares the learned latents offline (``latent_precision.py --env tower``) with it.
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from rili.envs.tower import DEFAULT_CLOSENESS, DEFAULT_TARGET, FILL_ORDERS, TowerEnv, build_tower, tower_reward

SCALE = 0.01  # the agents' reward_scale: rewards in blocks x 2


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--k", type=int, default=4, help="interactions seen (RILI's history)")
    parser.add_argument("--trials", type=int, default=400)
    parser.add_argument("--sims", type=int, default=40, help="simulated builds per likelihood")
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    builders = [FILL_ORDERS[name] for name in TowerEnv.default_partners]

    def rewards(action: np.ndarray, order: tuple[int, ...], n: int) -> np.ndarray:
        return np.array([tower_reward(build_tower(action, order, DEFAULT_CLOSENESS, rng), DEFAULT_TARGET)
                         for _ in range(n)])

    hits, errors, true_errors, constant_errors = 0, [], [], []
    for _ in range(args.trials):
        true = int(rng.integers(len(builders)))
        posterior = np.full(len(builders), 1.0 / len(builders))
        for _ in range(args.k):
            action = rng.random(4)
            seen = rewards(action, builders[true], 1)[0]
            likelihood = [(np.isclose(rewards(action, b, args.sims), seen).sum() + 0.5) / (args.sims + 2.5)
                          for b in builders]  # add-half smoothing: no builder is ruled out by sampling alone
            posterior = posterior * likelihood
            posterior /= posterior.sum()
        hits += int(posterior.argmax() == true)
        action = rng.random(4)
        reward = rewards(action, builders[true], 1)[0]
        expected = np.array([rewards(action, b, args.sims).mean() for b in builders])
        errors.append(posterior @ expected - reward)
        true_errors.append(expected[true] - reward)
        constant_errors.append(-600.0 - reward)  # random pushes misplace 3 blocks of 4 on average

    def rmse(values: list[float]) -> float:
        return round(float(np.sqrt(np.mean(np.square(values)))) * SCALE, 3)

    print(json.dumps({"k": args.k, "builder_identified": hits / args.trials, "posterior_reward_rmse": rmse(errors),
                      "true_builder_reward_rmse": rmse(true_errors), "constant_reward_rmse": rmse(constant_errors)}))


if __name__ == "__main__":
    main()
