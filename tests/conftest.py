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
