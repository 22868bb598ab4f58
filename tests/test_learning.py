"""Learning tests with fixed seeds: something is learned at small scale.

Budgets are sized for CI on 2 cores (a few minutes in all). Networks are narrower than the
paper's (64 instead of 256) for every agent alike, so the comparisons stay fair and fast.
"""

import numpy as np
import pytest

from rili.agents import Agent
from rili.demo import stand_still_cost

# slow; and its tests share one training (paper_rili), so one xdist worker runs them
pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("paper_rili")]

SMALL = dict(hidden=64, threads=1)
# Mean cost per interaction of an agent that never moves, on Dynamics 1-3, measured as `evaluate` below
# plays (60 interactions per partner, seed 999): about 1 061.
STAND_STILL_COST = stand_still_cost("circle", interactions=60, seed=999)


def train(algorithm: str, interactions: int, seed: int = 0, recipe: str = "paper") -> tuple[Agent, list[float]]:
    """The agent after ``interactions`` on Circle (Dynamics 1-3, switching 0.01), and its training costs."""
    agent = Agent("circle", algorithm, seed=seed, recipe=recipe, **SMALL)
    costs: list[float] = []
    agent.learn(interactions, progress=False, callback=lambda _agent, row: costs.append(row["cost"]))
    return agent, costs


def evaluate(agent: Agent) -> dict[str, float]:
    return {name: r["mean_cost"] for name, r in agent.evaluate(interactions=60, seed=999).items()}


@pytest.fixture(scope="module")
def paper_rili() -> tuple[dict[str, float], list[float]]:
    """RILI under the paper's recipe, 600 interactions (seed 0): its evaluation and its training costs,
    shared by the tests below (one training instead of two)."""
    agent, costs = train("rili", 600)
    return evaluate(agent), costs


def test_rili_influences_changing_partners_better_than_sac_on_circle(paper_rili):
    """The paper's recipe, 600 interactions each (seed 0): RILI finds the partners, SAC cannot."""
    rili, sac = paper_rili[0], evaluate(train("sac", 600)[0])
    print("rili", rili, "sac", sac)
    assert np.mean(list(rili.values())) < np.mean(list(sac.values())) - 150
    # SAC, blind to where the partner is, stays near the cost of never moving.
    assert np.mean(list(sac.values())) > 0.85 * STAND_STILL_COST
    # RILI does better with each partner that responds to it (Dynamics 1 and 2). (Measured on an
    # AMD EPYC: 833 and 775 against SAC's 1009 and 1001.)
    assert rili["dynamics1"] < 0.9 * sac["dynamics1"] and rili["dynamics2"] < 0.9 * sac["dynamics2"]


def test_the_default_recipe_learns_faster_than_the_papers(paper_rili):
    """RILI, 600 interactions each (seed 0): the mean training cost of the last 250 interactions, and the
    evaluation. The figures move with the CPU's arithmetic: before commit 7c8dfa9 on an AMD EPYC with AVX2, training
    576 against the paper's 788, evaluation 487 against 761; on 2026-12-24 on an AMD EPYC with AVX-512 (Zen 5),
    training 636 against 849, evaluation 428 (464 / 317 / 502) against 730. Never moving costs 1 061."""
    agent, costs = train("rili", 600, recipe="default")
    default, paper = np.mean(costs[-250:]), np.mean(paper_rili[1][-250:])
    evaluation = evaluate(agent)
    print("training cost, last 250 interactions: default", default, "paper", paper, "evaluation", evaluation)
    assert default < paper - 100
    assert default < 0.65 * STAND_STILL_COST  # 35 % below never moving, on either CPU
    assert np.mean(list(evaluation.values())) < np.mean(list(paper_rili[0].values()))
