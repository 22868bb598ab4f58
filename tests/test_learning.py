"""Learning tests with fixed seeds: something is learned at small scale.

Budgets are sized for CI on 2 cores (a few minutes in all). Networks are narrower than the
paper's (64 instead of 256) for every agent alike, so the comparisons stay fair and fast.
"""

import numpy as np
import pytest

from rili.agents import Agent

pytestmark = pytest.mark.slow

SMALL = dict(hidden=64, threads=1)
# Mean cost per interaction of an agent that never moves, on Dynamics 1-3 (docs/results.md,
# "The authors' implementation, measured here").
STAND_STILL_COST = 1064


def train(algorithm: str, interactions: int, seed: int = 0, recipe: str = "paper") -> tuple[Agent, list[float]]:
    """The agent after ``interactions`` on Circle (Dynamics 1-3, switching 0.01), and its training costs."""
    agent = Agent("circle", algorithm, seed=seed, recipe=recipe, **SMALL)
    costs: list[float] = []
    agent.learn(interactions, progress=False, callback=lambda _agent, row: costs.append(row["cost"]))
    return agent, costs


def evaluate(agent: Agent) -> dict[str, float]:
    return {name: r["mean_cost"] for name, r in agent.evaluate(interactions=60, seed=999).items()}


def test_rili_influences_changing_partners_better_than_sac_on_circle():
    """The paper's recipe, 600 interactions each (seed 0): RILI finds the partners, SAC cannot."""
    rili, sac = evaluate(train("rili", 600)[0]), evaluate(train("sac", 600)[0])
    print("rili", rili, "sac", sac)
    assert np.mean(list(rili.values())) < np.mean(list(sac.values())) - 150
    # SAC, blind to where the partner is, stays near the cost of never moving.
    assert np.mean(list(sac.values())) > 0.85 * STAND_STILL_COST
    # RILI does better with each partner that responds to it (Dynamics 1 and 2). (Measured on an
    # AMD EPYC: 833 and 775 against SAC's 1009 and 1001.)
    assert rili["dynamics1"] < 0.9 * sac["dynamics1"] and rili["dynamics2"] < 0.9 * sac["dynamics2"]


def test_the_default_recipe_learns_faster_than_the_papers():
    """RILI, 1 000 interactions each (seed 0): the mean training cost of the last 250 interactions
    (measured: default 497, paper 717; seed 1: 356 and 790; before the default's wider encoder and decoder
    533 and 551; session 12's default, the latent learned step by step, on an Intel Xeon: 589 and 764; session
    13's, refined within the interaction, passes in CI, its figures not recorded). The evaluation with the
    mean action is still erratic this early for both recipes (706 and 737), so the test reads the training cost."""
    default = np.mean(train("rili", 1000, recipe="default")[1][-250:])
    paper = np.mean(train("rili", 1000, recipe="paper")[1][-250:])
    print("training cost, last 250 interactions: default", default, "paper", paper)
    assert default < paper - 100
    assert default < 0.6 * STAND_STILL_COST
