import numpy as np
import pytest


def run_interaction(env, action_fn):
    """Step ``env`` through one interaction with ``action_fn(t) -> action``; return the last info."""
    info = None
    for t in range(env.horizon):
        _, _, terminated, truncated, info = env.step(action_fn(t))
        assert not terminated
        assert truncated == (t == env.horizon - 1)
    return info


@pytest.fixture
def rng():
    return np.random.default_rng(0)


def pytest_configure(config):
    # Small networks on a shared 2-core machine: one intra-op thread avoids oversubscription
    # (with other processes busy, two threads can be 20x slower).
    import torch

    torch.set_num_threads(1)


@pytest.fixture(scope="session")
def circle_rili_dynamics123():
    """A RILI agent trained briefly on Circle with Dynamics 1-3 (the paper's first experiment and recipe):
    the starting point of the new-partner tests. 300 interactions with 64-wide SAC networks,
    about 45 s of one core; seeded, so every test that shares it sees the same agent."""
    from rili.agents import Agent

    agent = Agent("circle", "rili", seed=0, recipe="paper", hidden=64)
    agent.learn(300, progress=False)
    return agent
