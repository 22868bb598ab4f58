"""Circle's partners, each in the situation the paper describes."""

import math

import numpy as np
import pytest

import rili
from rili.envs.circle import DEFAULT_STEPS

from conftest import run_interaction

def INSIDE(t):  # stays at (0, 0.5): inside the circle
    return np.zeros(2)


def OUTSIDE(t):  # ends at (0, 2.5): outside
    return np.array([0.0, 0.2])


def angle_after(partner, action_fn, steps=None):
    env = rili.make("circle", partners=[partner], switch_prob=0.0, steps=steps)
    env.reset(seed=0)
    before = env.strategy
    run_interaction(env, action_fn)
    env.reset()
    return env.strategy - before


@pytest.mark.parametrize(
    "partner, outside, inside",
    [
        ("dynamics1", -1, +1),  # clockwise if outside, counterclockwise otherwise
        ("dynamics2", 0, +1),  # stays if outside, counterclockwise otherwise
        ("dynamics3", -1, -1),  # always clockwise
        ("new", +1, -1),  # counterclockwise if outside, clockwise otherwise
    ],
)
def test_partner_rules(partner, outside, inside):
    step = DEFAULT_STEPS[partner]
    assert angle_after(partner, OUTSIDE) == pytest.approx(outside * step)
    assert angle_after(partner, INSIDE) == pytest.approx(inside * step)


def test_steps_are_parameters():
    assert angle_after("dynamics3", INSIDE, steps={"dynamics3": 0.5}) == pytest.approx(-0.5)
    with pytest.raises(ValueError, match="unknown partners"):
        rili.make("circle", steps={"dynamics9": 0.1})


def test_start_reward_and_strategy():
    env = rili.make("circle", partners=["dynamics3"])
    obs, info = env.reset(seed=1)
    np.testing.assert_allclose(obs, [0.0, 0.5])
    x, y = info["strategy"]
    assert math.hypot(x, y) == pytest.approx(1.0, abs=1e-6)
    obs, r, *_ = env.step(np.array([0.1, -0.1]))
    np.testing.assert_allclose(obs, [0.1, 0.4], atol=1e-6)
    assert r == pytest.approx(-100 * math.hypot(0.1 - x, 0.4 - y), rel=1e-5)


def test_actions_are_clipped():
    env = rili.make("circle")
    env.reset(seed=0)
    obs, *_ = env.step(np.array([5.0, -5.0]))
    np.testing.assert_allclose(obs, [0.2, 0.3], atol=1e-6)


def test_user_defined_partner():
    def halfway_round(angle, interaction, rng):
        return angle + math.pi

    env = rili.make("circle", partners={"mine": halfway_round, "d3": "dynamics3"}, switch_prob=0.0)
    env.reset(seed=0)
    env.partners["mine"]  # in the pool under its own name
    with pytest.raises(ValueError, match="callable"):
        rili.make("circle", partners={"broken": 42})


def test_circle_n_draws_a_fresh_step_per_partner():
    env = rili.make("circle-n", switch_prob=1.0)
    _, info = env.reset(seed=0)
    names = set()
    for _ in range(10):
        kind, step = info["partner"].split("@")
        assert kind in ("dynamics1", "dynamics2", "dynamics3")
        assert math.pi / 10 <= float(step) <= math.pi / 4 + 1e-3
        names.add(info["partner"])
        run_interaction(env, INSIDE)
        _, info = env.reset()
    assert len(names) >= 8  # an unbounded family, not three partners
    with pytest.raises(ValueError, match="step_range"):
        rili.make("circle-n", step_range=(0.5, 0.1))
