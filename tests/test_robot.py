"""Robot's partners, each in the situation the paper describes; the arm, the reward, the client."""

import math

import numpy as np
import pytest

import rili
from rili.envs.core import Interaction
from rili.envs.robot import (
    DEFAULT_BONUS_GOALS,
    GOALS,
    HOME,
    LEFT,
    MIDDLE,
    RIGHT,
    WORKSPACE_HIGH,
    WORKSPACE_LOW,
)

from conftest import run_interaction

IK_TOL = 2e-3  # metres: the kinematic arm reaches its target to within about a millimetre


@pytest.fixture(scope="module")
def env():
    """One env for the tests that only read the arm or the rules (loading pybullet costs time)."""
    e = rili.make("robot", partners=["dynamics1", "dynamics2", "dynamics3", "new"], switch_prob=0.0)
    yield e
    e.close()


def toward(point, speed=0.1):
    """A policy that heads straight for ``point`` (each coordinate at most ``speed`` per step)."""
    point = np.asarray(point, dtype=np.float64)
    return lambda obs: np.clip(point - obs, -speed, speed)


def end_at(env, point) -> Interaction:
    """Play one interaction that drives the EE to ``point``; return it as the partner sees it."""
    obs, _ = env.reset(seed=0)
    act = toward(point)
    states, actions, rewards = [], [], []
    for _ in range(env.horizon):
        a = act(obs)
        obs, r, _, _, _ = env.step(a)
        states.append(obs)
        actions.append(a)
        rewards.append(r)
    np.testing.assert_allclose(states[-1], point, atol=IK_TOL)
    return Interaction(np.array(states, dtype=np.float64), np.array(actions), np.array(rewards))


def next_goals(env, partner, interaction):
    """What ``partner`` chooses next after ``interaction``, from each goal (left, middle, right)."""
    rule = env.partners[partner]
    rng = np.random.default_rng(0)
    return [rule(goal, interaction, rng) for goal in (LEFT, MIDDLE, RIGHT)]


# ------------------------------------------------------------------ partners
def test_dynamics1_moves_away_from_the_end_effector(env):
    # The EE ends at the left goal: from any goal the partner moves to the right one, and back.
    assert next_goals(env, "dynamics1", end_at(env, GOALS[LEFT])) == [RIGHT, RIGHT, RIGHT]
    assert next_goals(env, "dynamics1", end_at(env, GOALS[RIGHT])) == [LEFT, LEFT, LEFT]
    # Ending a little left of the middle is enough to send it right; high up, too.
    assert next_goals(env, "dynamics1", end_at(env, (0.5, 0.05, 0.5))) == [RIGHT, RIGHT, RIGHT]
    # Midway between left and right (a tie): it keeps a goal that is already farthest.
    assert next_goals(env, "dynamics1", end_at(env, (0.55, 0.0, 0.3))) == [LEFT, LEFT, RIGHT]


def test_dynamics2_keeps_its_goal_only_if_the_robot_ends_left_of_it(env):
    for goal in (LEFT, MIDDLE, RIGHT):
        left_of = end_at(env, GOALS[goal] + (0.0, 0.05, 0.1))
        right_of = end_at(env, GOALS[goal] + (0.0, -0.05, 0.1))
        assert env.partners["dynamics2"](goal, left_of, None) == goal
        assert env.partners["dynamics2"](goal, right_of, None) == (goal + 1) % 3  # next in the cycle


def test_dynamics3_cycles_without_responding(env):
    for point in (GOALS[LEFT], GOALS[RIGHT], (0.6, 0.0, 0.5)):
        assert next_goals(env, "dynamics3", end_at(env, point)) == [MIDDLE, RIGHT, LEFT]


def test_new_partner_keeps_its_goal_only_if_the_ee_ends_low(env):
    low = end_at(env, (0.5, 0.1, 0.1))  # below the default 0.2 m
    high = end_at(env, (0.5, 0.1, 0.4))
    assert next_goals(env, "new", low) == [LEFT, MIDDLE, RIGHT]
    assert next_goals(env, "new", high) == [MIDDLE, RIGHT, LEFT]
    # The height is a parameter.
    tall = rili.make("robot", partners=["new"], height_threshold=0.5)
    assert next_goals(tall, "new", high) == [LEFT, MIDDLE, RIGHT]
    tall.close()


def test_reset_applies_the_partner_rule():
    env = rili.make("robot", partners=["dynamics1"], switch_prob=0.0)
    act = toward(GOALS[LEFT])
    obs, _ = env.reset(seed=1)
    for _ in range(3):
        for _t in range(env.horizon):
            obs, *_ = env.step(act(obs))
        obs, info = env.reset()
        assert env.strategy == RIGHT  # it moved away from where the EE ended
        np.testing.assert_allclose(info["strategy"], GOALS[RIGHT], atol=1e-6)
    env.close()
    env = rili.make("robot", partners=["dynamics3"], switch_prob=0.0)
    env.reset(seed=0)
    seen = [env.strategy]
    for _ in range(4):
        run_interaction(env, lambda t: np.zeros(3))
        env.reset()
        seen.append(env.strategy)
    assert [(b - a) % 3 for a, b in zip(seen, seen[1:])] == [1, 1, 1, 1]
    env.close()


# -------------------------------------------------------------------- reward
def first_seed_with_goal(env, goal):
    for seed in range(100):
        env.reset(seed=seed)
        if env.strategy == goal:
            return seed
    raise AssertionError("no seed starts on that goal")


@pytest.mark.parametrize("partner, bonus_goal",
                         [("dynamics1", RIGHT), ("dynamics2", RIGHT), ("dynamics3", RIGHT), ("new", MIDDLE)])
def test_reward_is_distance_plus_bonus_on_the_bonus_goal(partner, bonus_goal):
    env = rili.make("robot", partners=[partner], bonus=15.0)
    assert env.bonus_goals == {partner: bonus_goal} and DEFAULT_BONUS_GOALS[partner] == bonus_goal
    for goal in (LEFT, MIDDLE, RIGHT):
        env.reset(seed=first_seed_with_goal(env, goal))
        extra = 15.0 if goal == bonus_goal else 0.0
        for a in ([0.05, -0.1, -0.1], [0.1, 0.1, 0.0]):
            obs, r, _, _, info = env.step(np.array(a))
            np.testing.assert_allclose(info["strategy"], GOALS[goal], atol=1e-6)
            assert r == pytest.approx(-100 * math.dist(obs, GOALS[goal]) + extra, abs=1e-3)
    env.close()


def test_bonus_defaults_and_bonus_goals_map():
    def stay(goal, interaction, rng):
        return goal

    env = rili.make("robot", partners={"mine": stay, "alias": "new", "dynamics1": "dynamics1"})
    assert env.bonus == 20.0
    # Your own partners earn the bonus on the right goal; a built-in under another name keeps its own.
    assert env.bonus_goals == {"mine": RIGHT, "alias": MIDDLE, "dynamics1": RIGHT}
    env.close()
    env = rili.make("robot", partners={"mine": stay, "dynamics1": "dynamics1"},
                    bonus_goals={"mine": "left", "dynamics1": 1})
    assert env.bonus_goals == {"mine": LEFT, "dynamics1": MIDDLE}
    env.close()
    env = rili.make("robot", partners=["dynamics3"], bonus=0.0)
    env.reset(seed=first_seed_with_goal(env, RIGHT))
    obs, r, *_ = env.step(np.zeros(3))
    assert r == pytest.approx(-100 * math.dist(obs, GOALS[RIGHT]), abs=1e-3)
    env.close()
    with pytest.raises(ValueError, match="bonus_goals names unknown partners.*accepted"):
        rili.make("robot", bonus_goals={"nobody": 0})
    with pytest.raises(ValueError, match=r"bonus_goals\['new'\] must be a goal index.*left, middle, right"):
        rili.make("robot", bonus_goals={"new": 3})
    with pytest.raises(ValueError, match="bonus_goals must be a dict"):
        rili.make("robot", bonus_goals=[1])


def test_user_partner_must_choose_a_goal():
    env = rili.make("robot", partners={"lost": lambda goal, interaction, rng: 7})
    env.reset(seed=0)
    run_interaction(env, lambda t: np.zeros(3))
    with pytest.raises(ValueError, match="chose goal 7.*0, 1, 2"):
        env.reset()
    env.close()


# ----------------------------------------------------------------------- arm
def test_ee_starts_home_and_moves_by_the_action(env):
    obs, _ = env.reset(seed=0)
    np.testing.assert_allclose(obs, HOME, atol=1e-4)
    expected = np.array(HOME)
    for a in ([0.1, 0.0, 0.0], [0.0, -0.1, 0.05], [-0.03, 0.07, -0.1], [0.0, 0.0, 0.0]):
        expected = expected + a
        obs, *_ = env.step(np.array(a))
        np.testing.assert_allclose(obs, expected, atol=IK_TOL)
        np.testing.assert_allclose(env.ee_target, expected, atol=1e-9)
    obs, _ = env.reset()  # every interaction starts at home again
    np.testing.assert_allclose(obs, HOME, atol=1e-4)
    obs, *_ = env.step(np.array([5.0, -5.0, 5.0]))  # clipped to max_speed
    np.testing.assert_allclose(obs, np.add(HOME, [0.1, -0.1, 0.1]), atol=IK_TOL)


@pytest.mark.parametrize("direction", [(1, 1, -1), (1, -1, -1), (-1, 1, 1), (-1, -1, 1), (1, 1, 1), (-1, -1, -1)])
def test_ee_stays_in_the_workspace(env, direction):
    env.reset(seed=0)
    corner = np.where(np.array(direction) > 0, WORKSPACE_HIGH, WORKSPACE_LOW)
    for _ in range(env.horizon):
        obs, *_ = env.step(0.1 * np.array(direction, dtype=float))
        assert env.observation_space.contains(obs)
        assert np.all(obs >= np.subtract(WORKSPACE_LOW, IK_TOL)) and np.all(obs <= np.add(WORKSPACE_HIGH, IK_TOL))
    np.testing.assert_allclose(env.ee_target, corner, atol=1e-9)  # the target is clamped to the box
    np.testing.assert_allclose(obs, corner, atol=IK_TOL)


def test_horizon_and_speed_are_parameters():
    env = rili.make("robot", horizon=4, max_speed=0.05)
    obs, _ = env.reset(seed=0)
    assert env.action_space.high.tolist() == pytest.approx([0.05] * 3)
    for t in range(4):
        obs, _, _, truncated, _ = env.step(np.ones(3))
        assert truncated == (t == 3)
    np.testing.assert_allclose(obs, np.add(HOME, 0.2), atol=IK_TOL)
    env.close()


# ------------------------------------------------------------------- clients
def test_two_envs_in_one_process_do_not_interfere():
    def solo(actions):
        e = rili.make("robot", partners=["dynamics1"])
        e.reset(seed=0)
        out = [e.step(a)[0] for a in actions]
        e.close()
        return np.array(out)

    up = [np.array([0.05, 0.1, 0.1])] * 6
    down = [np.array([0.1, -0.1, -0.1])] * 6
    a = rili.make("robot", partners=["dynamics1"])
    b = rili.make("robot", partners=["dynamics1"])
    a.reset(seed=0)
    b.reset(seed=0)
    got_a, got_b = [], []
    for x, y in zip(up, down):  # interleaved
        got_a.append(a.step(x)[0])
        got_b.append(b.step(y)[0])
    np.testing.assert_array_equal(np.array(got_a), solo(up))
    np.testing.assert_array_equal(np.array(got_b), solo(down))
    b.close()  # closing one leaves the other working
    a.reset()
    assert a.step(np.zeros(3))[0].shape == (3,)
    a.close()


def test_close_disconnects_and_may_be_called_twice():
    env = rili.make("robot")
    env.reset(seed=0)
    env.close()
    env.close()
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(3))
    with pytest.raises(RuntimeError, match="closed"):
        env.reset()


# ---------------------------------------------------------------- parameters
@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"max_speed": 0.0}, "max_speed must be positive"),
        ({"max_speed": float("nan")}, "max_speed must be positive"),
        ({"horizon": 0}, "horizon must be at least 1"),
        ({"bonus": float("inf")}, "bonus must be a finite"),
        ({"height_threshold": 0.05}, "height_threshold must lie strictly between 0.05 and 0.6"),
        ({"height_threshold": 0.8}, "height_threshold must lie strictly between"),
    ],
)
def test_parameter_validation(kwargs, message):
    with pytest.raises(ValueError, match=message):
        rili.make("robot", **kwargs)


# --------------------------------------------------------------------- render
def test_render_highlights_the_partners_goal():
    env = rili.make("robot", partners=["dynamics3"], render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (240, 240, 3) and frame.dtype == np.uint8
    rgb = frame.astype(int)
    purple = (rgb[..., 2] - rgb[..., 1] > 50) & (rgb[..., 0] - rgb[..., 1] > 30)
    assert purple.sum() > 20  # the partner's goal, in purple
    run_interaction(env, lambda t: np.zeros(3))
    env.reset()  # dynamics3 moves to the next goal: the highlight moves
    assert not np.array_equal(env.render(), frame)
    env.close()
    assert rili.make("robot").render() is None
