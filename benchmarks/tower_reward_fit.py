"""Is Tower's reward learnable from a few thousand interactions when the builder is *known*?

    python benchmarks/tower_reward_fit.py

For 3 000 random pushes (each with a random one of the four training builders) an MLP (scikit-learn,
256 x 256, early stopping) learns the reward from the pushes and the builder's one-hot, and is scored on
2 000 held-out interactions: with the default human (closeness 0.1) and a noiseless one, and with the
pushes' ranking (16 one-hot entries) as extra input. docs/recipes.md compares it with what RILI's decoder
reaches when it must read the builder from z (benchmarks/latent_precision.py --env tower).
"""

from __future__ import annotations

import json

import numpy as np

from rili.envs.tower import DEFAULT_TARGET, FILL_ORDERS, build_tower, tower_reward

BUILDERS = ("bottom-up", "top-down", "middle-out-a", "middle-out-b")


def interactions(n: int, closeness: float, ranks: bool, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    features, rewards = [], []
    for _ in range(n):
        pushes, builder = rng.random(4), int(rng.integers(len(BUILDERS)))
        tower = build_tower(pushes.tolist(), FILL_ORDERS[BUILDERS[builder]], closeness, rng)
        row = [*pushes, *np.eye(len(BUILDERS))[builder]]
        if ranks:
            order = np.zeros((4, 4))
            order[np.arange(4), np.argsort(-pushes)] = 1.0  # row r: the block pushed r-th farthest
            row += list(order.ravel())
        features.append(row)
        rewards.append(tower_reward(tower, DEFAULT_TARGET) / 100)  # scaled as the agent scales them
    return np.array(features), np.array(rewards)


def main() -> None:
    from sklearn.metrics import r2_score
    from sklearn.neural_network import MLPRegressor

    rng = np.random.default_rng(0)
    for closeness in (0.1, 0.0):
        for ranks in (False, True):
            x, y = interactions(3000, closeness, ranks, rng)
            x_held, y_held = interactions(2000, closeness, ranks, rng)
            model = MLPRegressor(hidden_layer_sizes=(256, 256), max_iter=300, early_stopping=True, random_state=0)
            predicted = model.fit(x, y).predict(x_held)
            print(json.dumps({"closeness": closeness, "ranks": ranks,
                              "heldout_r2": round(r2_score(y_held, predicted), 3),
                              "heldout_rmse": round(float(np.sqrt(np.mean((y_held - predicted) ** 2))), 3),
                              "constant_rmse": round(float(y_held.std()), 3)}), flush=True)


if __name__ == "__main__":
    main()
