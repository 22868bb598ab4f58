"""How well the learned latent z knows the partner: a linear probe from z to the true strategy.

RILI's cost has two sources that look alike from outside: a policy that acts badly on a good
latent, and a latent that does not say precisely where the partner is. The Oracle is given the
true strategy, so the first gap is the Oracle's cost against the planner's; this probe measures
the second one directly: the R^2 of a linear map from z to ``info["strategy"]``, fitted on one
half of a set of interactions and scored on the other half.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import torch

if TYPE_CHECKING:
    from rili.agents.agent import Agent


def probe_r2(latents: np.ndarray, strategies: np.ndarray, seed: int = 0) -> float:
    """Held-out R^2 of a linear probe ``latents (N, d) -> strategies (N, m)``.

    A random half fits the probe, the other half scores it (variance-weighted over the strategy's
    dimensions, so a dimension that never varies does not count). NaN with fewer than 8 rows or a
    strategy that never varies in the scored half."""
    from sklearn.linear_model import LinearRegression  # lazy: scikit-learn's import is slow
    from sklearn.metrics import r2_score

    latents, strategies = np.asarray(latents, dtype=np.float64), np.asarray(strategies, dtype=np.float64)
    if latents.shape[0] != strategies.shape[0]:
        raise ValueError(f"latents and strategies differ in length: {latents.shape[0]} vs {strategies.shape[0]}")
    n = latents.shape[0]
    if n < 8 or latents.shape[1] == 0:
        return float("nan")
    order = np.random.default_rng(seed).permutation(n)
    fit, test = order[: n // 2], order[n // 2:]
    if np.allclose(strategies[test].var(0), 0.0):
        return float("nan")
    probe = LinearRegression().fit(latents[fit], strategies[fit])
    return float(r2_score(strategies[test], probe.predict(latents[test]), multioutput="variance_weighted"))


@torch.no_grad()
def buffer_latent_r2(agent: "Agent", samples: int = 512, seed: int = 0) -> float:
    """The probe on interactions drawn from ``agent``'s replay buffer, z computed by its current
    encoder from each interaction's stored history. Uses its own random generator: training is
    unaffected. NaN for agents without a learned latent or a buffer too small to sample."""
    if agent.encoder is None or not agent.buffer.can_sample():
        return float("nan")
    w = agent.buffer.sample(samples, agent.config.history, np.random.default_rng(seed))
    z = agent.encoder(w.history.to(agent.device)).cpu().numpy()
    return probe_r2(z, w.strategy.numpy(), seed)


def evaluation_r2(results: dict[str, dict]) -> float | None:
    """The probe on :meth:`~rili.agents.agent.Agent.evaluate`'s interactions, all partners pooled
    (None for an agent without a latent; 1 for the Oracle, which is told the strategy)."""
    latents = np.concatenate([np.asarray(r["latents"], dtype=np.float64) for r in results.values()])
    strategies = np.concatenate([np.asarray(r["strategies"], dtype=np.float64) for r in results.values()])
    r2 = probe_r2(latents, strategies)
    return None if np.isnan(r2) else r2
