"""Does a learned latent know how the partner responds, or only where it is?

    python benchmarks/latent_type_probe.py CHECKPOINT [--windows 3000]

draws windows from the checkpoint's replay buffer and fits, with 3-fold cross-validation (scikit-learn):

- the partner's *type* (which of the training partners it was: Circle's Dynamics 1-3) from its true strategy alone,
  from z, and from both (k-nearest neighbours and logistic regression): where z predicts the type better than the
  strategy does, z carries how the partner responds, beyond where it is;
- the partner's *next* strategy from what is known when interaction n ends: its strategy (or z^n) and whether the
  robot ended outside the unit circle (Circle's partners react to that; elsewhere the column means little).

The rewards of interaction n need only the partner's strategy in z^n; the critics, valuing where the robot ends,
need where the partner goes next, which depends on its type. ``latent_dynamics_weight`` asks z^n for that.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from rili.agents import Agent


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("checkpoint")
    parser.add_argument("--windows", type=int, default=3000)
    args = parser.parse_args()
    from sklearn.linear_model import LinearRegression, LogisticRegression
    from sklearn.model_selection import cross_val_score
    from sklearn.neighbors import KNeighborsClassifier, KNeighborsRegressor

    agent = Agent.load(args.checkpoint)
    if agent.encoder is None:
        raise SystemExit(f"{args.checkpoint} is an agent without a learned latent ({agent.algorithm})")
    buffer = agent.buffer
    w = buffer.sample(args.windows, agent.config.history, np.random.default_rng(0))
    with torch.no_grad():
        z = agent.encoder(w.history.to(agent.device)).cpu().numpy()
    types = buffer.partners[w.index.numpy() % buffer.capacity].numpy()
    strategy, next_strategy = w.strategy.numpy(), w.next_strategy.numpy()
    outside = (np.linalg.norm(w.next_obs[:, -1, :2].numpy(), axis=1) > 1).astype(float)[:, None]
    counts = ", ".join(f"{name} {n}" for name, n in zip(buffer.partner_names, np.bincount(types)))
    print(f"{args.checkpoint}: {len(types)} windows ({counts})")
    for name, x in [("strategy", strategy), ("z", z), ("z and strategy", np.hstack([z, strategy]))]:
        scores = [cross_val_score(model, x, types, cv=3).mean()
                  for model in (KNeighborsClassifier(15), LogisticRegression(max_iter=2000))]
        print(f"  type from {name:16s} accuracy: k-NN {scores[0]:.3f}, logistic {scores[1]:.3f}")
    for name, x in [("strategy, outside", np.hstack([strategy, outside])), ("z, outside", np.hstack([z, outside]))]:
        scores = [cross_val_score(model, x, next_strategy, cv=3, scoring="r2").mean()
                  for model in (KNeighborsRegressor(15), LinearRegression())]
        print(f"  next strategy from {name:18s} R^2: k-NN {scores[0]:.3f}, linear {scores[1]:.3f}")


if __name__ == "__main__":
    main()
