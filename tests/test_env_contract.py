"""The repeated-interaction contract, checked on every registered environment."""

import copy
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils import env_checker
from gymnasium.utils.env_checker import check_env

import rili
from rili.envs import ENVIRONMENTS

from conftest import run_interaction

NAMES = list(ENVIRONMENTS)


def make(name, **kwargs):
    return rili.make(name, **kwargs)


def _step_determinism_allowing_one_step(env, seed=123):
    """Gymnasium's determinism check, minus its assertion that step 1 cannot truncate."""
    env.action_space.seed(seed)
    action = env.action_space.sample()
    first = copy.deepcopy([env.reset(seed=seed), env.step(action)])
    second = [env.reset(seed=seed), env.step(action)]
    assert env_checker.data_equivalence(first, second), "step is not deterministic for a seed"


@pytest.mark.parametrize("name", NAMES)
def test_check_env(name, monkeypatch):
    env = make(name, render_mode="rgb_array")
    if env.horizon == 1:  # Tower: one arrangement per interaction, so step 1 truncates by design
        monkeypatch.setattr(env_checker, "check_step_determinism", _step_determinism_allowing_one_step)
    with warnings.catch_warnings():
        warnings.simplefilter("error", category=UserWarning)
        check_env(env, skip_render_check=False)


@pytest.mark.parametrize("name", NAMES)
def test_gymnasium_make_by_id(name):
    make(name)  # skip if absent
    env = gym.make(ENVIRONMENTS[name][0])
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    assert set(info) >= {"strategy", "partner"}


@pytest.mark.parametrize("name", NAMES)
def test_interaction_truncates_after_horizon_and_strategy_is_hidden(name):
    env = make(name)
    obs, info = env.reset(seed=3)
    assert info["strategy"].shape == (env.strategy_dim,)
    assert info["strategy"].dtype == np.float32
    assert isinstance(info["partner"], str)
    last = run_interaction(env, lambda t: env.action_space.sample())
    assert last["interaction"] == 0
    with pytest.raises(RuntimeError, match="reset"):
        env.step(env.action_space.sample())
    _, info = env.reset()
    assert info["interaction"] == 1


@pytest.mark.parametrize("name", NAMES)
def test_seeding_reproduces_the_stream(name):
    def stream(seed):
        env = make(name, switch_prob=0.5)
        env.action_space.seed(seed)
        out = []
        _, info = env.reset(seed=seed)
        for _ in range(6):
            out.append((info["partner"], info["strategy"].tolist()))
            rewards = []
            for _t in range(env.horizon):
                obs, r, _, _, info = env.step(env.action_space.sample())
                rewards.append(r)
            out.append((obs.tolist(), rewards))
            _, info = env.reset()
        return out

    assert stream(7) == stream(7)
    assert stream(7) != stream(8)


@pytest.mark.parametrize("name", NAMES)
def test_switch_prob_zero_never_switches_and_one_redraws(name):
    env = make(name, switch_prob=0.0)
    _, info = env.reset(seed=0)
    first = info["partner"]
    for _ in range(30):
        run_interaction(env, lambda t: env.action_space.sample())
        _, info = env.reset()
        assert info["partner"] == first
    env = make(name, switch_prob=1.0)
    _, info = env.reset(seed=0)
    seen = {info["partner"]}
    for _ in range(40):
        run_interaction(env, lambda t: env.action_space.sample())
        _, info = env.reset()
        seen.add(info["partner"])
    assert len(seen) >= 2


@pytest.mark.parametrize("name", NAMES)
def test_bad_actions_raise_clear_errors(name):
    env = make(name)
    env.reset(seed=0)
    dim = env.action_space.shape[0]
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(dim + 1))
    bad = np.zeros(dim)
    bad[0] = np.nan
    with pytest.raises(ValueError, match="finite"):
        env.step(bad)
    bad[0] = np.inf
    with pytest.raises(ValueError, match="finite"):
        env.step(bad)
    # Out-of-range actions are clipped, not refused.
    env.step(np.full(dim, 1e6))


@pytest.mark.parametrize("name", NAMES)
def test_bad_constructor_arguments(name):
    make(name)
    with pytest.raises(ValueError, match="unknown partner 'nobody'.*accepted"):
        rili.make(name, partners=["nobody"])
    with pytest.raises(ValueError, match="switch_prob"):
        rili.make(name, switch_prob=1.5)
    with pytest.raises(ValueError, match="render_mode"), warnings.catch_warnings():
        warnings.simplefilter("ignore")  # Gymnasium warns first; our ValueError is what matters
        rili.make(name, render_mode="human-eyes")
    with pytest.raises(ValueError, match="at least one"):
        rili.make(name, partners=[])


@pytest.mark.parametrize("name", NAMES)
def test_render_gives_an_image(name):
    env = make(name, render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert frame.std() > 0  # something is drawn


def test_unknown_environment_name():
    with pytest.raises(ValueError, match="unknown environment 'pong'.*circle"):
        rili.make("pong")
