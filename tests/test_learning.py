"""Learning tests with fixed seeds: something is learned at small scale.

Budgets are sized for CI on 2 cores (a few minutes in all). Networks are narrower than the
paper's (64 instead of 256) for both agents alike, so the comparison stays fair and fast.
"""

import numpy as np
import pytest

from rili.agents import Agent
from rili.demo import STAND_STILL_COST  # an agent that never moves (docs/results.md)

pytestmark = pytest.mark.slow

SMALL = dict(hidden=64, threads=1)


def train_and_evaluate(algorithm: str, interactions: int, seed: int = 0, recipe: str = "paper") -> dict:
    agent = Agent("circle", algorithm, seed=seed, recipe=recipe, **SMALL)
    agent.learn(interactions, progress=False)
    results = agent.evaluate(interactions=60, seed=999)
    return {name: r["mean_cost"] for name, r in results.items()}


def test_rili_influences_changing_partners_better_than_sac_on_circle():
    """Circle, Dynamics 1-3 switching with p = 0.01, 600 interactions each (seed 0), the paper's recipe."""
    rili = train_and_evaluate("rili", 600)
    sac = train_and_evaluate("sac", 600)
    print("rili", rili, "sac", sac)
    assert np.mean(list(rili.values())) < np.mean(list(sac.values())) - 150
    # SAC, blind to where the partner is, stays near the cost of never moving.
    assert np.mean(list(sac.values())) > 0.85 * STAND_STILL_COST
    # RILI learns to find the partners that respond to it (Dynamics 1 and 2).
    assert rili["dynamics1"] < 0.8 * sac["dynamics1"] and rili["dynamics2"] < 0.8 * sac["dynamics2"]
