"""Driving's partners, each in the situation the paper describes, and the env's geometry."""

import numpy as np
import pytest

import rili
from rili.envs import driving
from rili.envs.driving import ALONGSIDE, LEFT, MERGE_STEP, MIDDLE, PASS_STEP, RIGHT

from conftest import run_interaction


def moves(*steps):
    """An action function: lateral velocity ``steps[t]`` at step t+1, then 0."""
    return lambda t: np.array([steps[t] if t < len(steps) else 0.0])


STAY = moves()  # passes in the middle lane
LEFT_EARLY = moves(-0.25, -0.25, -0.25, -0.25)  # x = -0.75 after 3 steps; passes left
RIGHT_EARLY = moves(0.25, 0.25, 0.25, 0.25)  # x = +0.75 after 3 steps; passes right
LEFT_LATE = moves(0, 0, 0, -0.25, -0.25, -0.25, -0.25)  # x = 0 after 3 steps; passes left
RIGHT_LATE = moves(0, 0, 0, 0.25, 0.25, 0.25, 0.25)
LEFT_THEN_BACK = moves(-0.25, -0.25, -0.25, -0.25, 0, 0, 0, 0, 0.25, 0.25)  # passes left, ends middle


def next_lane(partner, action_fn, **kwargs):
    """The partner's merge lane after one interaction with ``action_fn``."""
    env = rili.make("driving", partners=[partner], switch_prob=0.0, **kwargs)
    env.reset(seed=0)
    run_interaction(env, action_fn)
    env.reset()
    return env.strategy


def env_merging_into(lane, **kwargs):
    """An env whose partner merges into ``lane`` in the interaction just begun; and reset's output."""
    env = rili.make("driving", partners={"fixed": lambda z, interaction, rng: lane}, switch_prob=0.0, **kwargs)
    env.reset(seed=0)
    run_interaction(env, STAY)
    obs, info = env.reset()
    assert env.strategy == lane
    return env, obs, info


def play(env, first_obs, action_fn):
    """Step through one interaction; return the observations (``first_obs`` first), rewards, last info."""
    obs = [first_obs]
    rewards = []
    info = None
    for t in range(env.horizon):
        o, r, _, _, info = env.step(action_fn(t))
        obs.append(o)
        rewards.append(r)
    return np.array(obs), np.array(rewards), info


# ---------------------------------------------------------------- the partners
@pytest.mark.parametrize(
    "action_fn, lane",
    [(STAY, MIDDLE), (LEFT_EARLY, LEFT), (RIGHT_EARLY, RIGHT), (LEFT_LATE, LEFT), (LEFT_THEN_BACK, LEFT)],
)
def test_dynamics1_merges_where_the_ego_most_recently_passed(action_fn, lane):
    assert next_lane("dynamics1", action_fn) == lane


@pytest.mark.parametrize(
    "action_fn, lane",
    [
        (LEFT_EARLY, RIGHT),  # moved left early: far right
        (STAY, MIDDLE),  # otherwise the ego's lane
        (RIGHT_EARLY, RIGHT),
        (LEFT_LATE, LEFT),  # moved left, but not early
    ],
)
def test_dynamics2_merges_right_if_the_ego_moved_left_early(action_fn, lane):
    assert next_lane("dynamics2", action_fn) == lane


def test_dynamics3_cycles_through_the_lanes_without_reacting():
    env = rili.make("driving", partners=["dynamics3"], switch_prob=0.0)
    env.reset(seed=0)
    lanes = [env.strategy]
    for action_fn in (STAY, LEFT_EARLY, RIGHT_EARLY, LEFT_LATE, RIGHT_LATE, STAY):
        run_interaction(env, action_fn)
        env.reset()
        lanes.append(env.strategy)
    successor = {LEFT: MIDDLE, MIDDLE: RIGHT, RIGHT: LEFT}
    assert all(b == successor[a] for a, b in zip(lanes, lanes[1:]))


@pytest.mark.parametrize(
    "action_fn, lane",
    [
        (RIGHT_EARLY, LEFT),  # moved right early: far left
        (STAY, MIDDLE),  # otherwise the ego's lane
        (LEFT_EARLY, LEFT),
        (RIGHT_LATE, RIGHT),  # moved right, but not early
    ],
)
def test_new_partner_merges_left_if_the_ego_moves_right_early(action_fn, lane):
    assert next_lane("new", action_fn) == lane


def test_early_steps_and_threshold_are_parameters():
    slow_left = moves(-0.1, -0.1, -0.1, -0.25, -0.25, -0.25)  # x = -0.3 after 3 steps, -0.2 after 2
    assert next_lane("dynamics2", slow_left) == RIGHT  # default: 3 steps, 0.3
    assert next_lane("dynamics2", slow_left, early_threshold=0.5) == LEFT
    assert next_lane("dynamics2", slow_left, early_steps=2) == LEFT
    assert next_lane("new", moves(0.3), early_steps=1, early_threshold=0.25, max_steer=0.3) == LEFT


# ---------------------------------------------------------------- reward and timing
def test_collision_costs_100_once():
    env, obs0, _ = env_merging_into(MIDDLE)
    _, rewards, info = play(env, obs0, STAY)  # alongside for three steps in the partner's lane
    assert rewards.sum() == pytest.approx(-100.0)
    assert rewards[MERGE_STEP - 1] == pytest.approx(-100.0)
    assert info["collision"] is True
    env, obs0, _ = env_merging_into(LEFT)
    _, rewards, info = play(env, obs0, STAY)  # the partner cuts into the left lane: a free pass
    assert rewards.sum() == 0.0 and info["collision"] is False
    env, obs0, _ = env_merging_into(MIDDLE, collision_penalty=40.0)
    _, rewards, _ = play(env, obs0, STAY)
    assert rewards.sum() == pytest.approx(-40.0)


def test_dodging_by_a_car_width_avoids_the_collision():
    env, obs0, _ = env_merging_into(MIDDLE)
    _, rewards, info = play(env, obs0, moves(-0.2, -0.2, -0.2, -0.2))  # x = -0.8 = -car_width
    assert not info["collision"]
    assert rewards.sum() == pytest.approx(-30.0 * 0.8, rel=1e-6)
    env, obs0, _ = env_merging_into(MIDDLE)
    _, rewards, info = play(env, obs0, moves(-0.2, -0.2, -0.2, -0.19))  # 0.79: still touching
    assert info["collision"]


def test_lateral_cost_is_proportional_to_the_distance_travelled():
    env = rili.make("driving", partners={"left": lambda z, i, rng: LEFT})
    env.reset(seed=0)
    for a in (0.1, -0.2, 0.25, 0.0):
        _, r, *_ = env.step(np.array([a]))
        assert r == pytest.approx(-30.0 * abs(a), rel=1e-6)
    env = rili.make("driving", cost_scale=5.0)
    env.reset(seed=0)
    _, r, *_ = env.step(np.array([0.2]))
    assert r == pytest.approx(-1.0, rel=1e-6)
    _, r, *_ = env.step(np.array([3.0]))  # clipped to max_steer
    assert r == pytest.approx(-5.0 * 0.25, rel=1e-6)


def test_the_road_edge_stops_the_ego_car_and_pushing_on_it_is_free():
    env, obs0, _ = env_merging_into(LEFT)
    obs, rewards, _ = play(env, obs0, lambda t: np.array([0.25]))
    x_max = 1.5 - 0.8 / 2
    assert obs[:, 0].max() == pytest.approx(x_max)
    assert -rewards.sum() == pytest.approx(30.0 * x_max, rel=1e-6)  # collides with no one on the right


def test_the_strategy_is_not_observable_before_the_merge():
    actions = np.random.default_rng(0).uniform(-0.25, 0.25, size=(10, 1))
    obs = {}
    for lane in (LEFT, MIDDLE, RIGHT):
        env, obs0, info = env_merging_into(lane)
        np.testing.assert_array_equal(obs0, [0.0, 0.0, 0.0, 7.0])
        obs[lane], _, _ = play(env, obs0, lambda t: actions[t])
    for lane in (LEFT, RIGHT):
        # Rows 0..MERGE_STEP-1 (reset, then steps 1..MERGE_STEP-1) do not depend on the lane.
        np.testing.assert_array_equal(obs[lane][:MERGE_STEP], obs[MIDDLE][:MERGE_STEP])
    for lane in (LEFT, MIDDLE, RIGHT):
        assert np.all(obs[lane][:MERGE_STEP, 2] == 0.0)  # the partner drives in the middle
        assert np.all(obs[lane][MERGE_STEP:, 2] == lane)  # then in its merge lane


@pytest.mark.parametrize("lane, hedge", [(MIDDLE, 0.0), (LEFT, -0.5), (RIGHT, 0.5)])
def test_seeing_the_merge_is_too_late_to_dodge(lane, hedge):
    # The first state that shows the merge lane is that of step MERGE_STEP, the first step
    # alongside, where the collision is checked: an ego car that waits at some spot and then
    # swerves (here at a huge max_steer) once it sees the partner coming has already collided.
    env, obs, _ = env_merging_into(lane, max_steer=10.0)
    collided_at = None
    for t in range(1, env.horizon + 1):
        x, _, partner_x, _ = obs
        if t == 1:
            action = hedge
        elif t > MERGE_STEP and abs(x - partner_x) < env.car_width:
            action = env.max_steer if x >= partner_x else -env.max_steer
        else:
            action = 0.0
        obs, _, _, _, info = env.step(np.array([action]))
        if info["collision"] and collided_at is None:
            collided_at = t
    assert collided_at == MERGE_STEP == ALONGSIDE[0]


def test_no_lateral_position_is_safe_from_every_merge_lane():
    env = rili.make("driving")
    for x in np.linspace(-env.x_max, env.x_max, 241):
        assert any(abs(x - lane) < env.car_width for lane in (LEFT, MIDDLE, RIGHT))


def test_timing_constants_agree_with_the_geometry():
    def gap(t):
        return driving.START_GAP - (driving.EGO_SPEED - driving.PARTNER_SPEED) * t

    assert ALONGSIDE == tuple(t for t in range(1, driving.HORIZON + 1) if abs(gap(t)) < driving.CAR_LENGTH)
    assert MERGE_STEP == ALONGSIDE[0] and gap(PASS_STEP) == 0.0
    assert rili.make("driving").horizon == 10


def test_strategy_is_a_one_hot_lane():
    for lane, onehot in ((LEFT, [1, 0, 0]), (MIDDLE, [0, 1, 0]), (RIGHT, [0, 0, 1])):
        env, _, info = env_merging_into(lane)
        np.testing.assert_array_equal(info["strategy"], onehot)
    assert env.strategy_dim == 3


# ---------------------------------------------------------------- parameters and rendering
@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"max_steer": 0.0}, "max_steer"),
        ({"cost_scale": -1.0}, "cost_scale"),
        ({"collision_penalty": -5.0}, "collision_penalty"),
        ({"car_width": 0.5}, r"car_width must lie in \(0.5, 1\]"),
        ({"car_width": 1.2}, "car_width"),
        ({"early_steps": 0}, r"early_steps must be an integer in 1..5"),
        ({"early_steps": 6}, "early_steps"),
        ({"early_steps": 2.5}, "early_steps"),
        ({"early_threshold": 0.0}, "early_threshold"),
        ({"early_threshold": 0.8}, r"early_threshold .*reachable"),  # 3 steps x 0.25 < 0.8
        ({"max_steer": float("nan")}, "max_steer"),
        ({"max_steer": float("inf")}, "max_steer must be positive and finite"),
        ({"cost_scale": float("inf")}, "cost_scale"),
    ],
)
def test_bad_parameters_raise(kwargs, match):
    with pytest.raises(ValueError, match=match):
        rili.make("driving", **kwargs)


def test_render_draws_the_road_and_both_cars():
    env, obs0, _ = env_merging_into(LEFT, render_mode="rgb_array")
    run_interaction(env, moves(0, 0, 0, 0, 0, 0, 0))
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.shape[2] == 3
    colors = {tuple(c) for c in frame.reshape(-1, 3)}
    assert (40, 160, 70) in colors and (130, 60, 170) in colors and (70, 70, 76) in colors
