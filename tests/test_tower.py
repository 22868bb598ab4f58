"""Tower's simulated humans, each building from blocks the way the paper's user study describes."""

import itertools

import numpy as np
import pytest

import rili
from rili.envs.tower import BLOCK_NAMES, FILL_ORDERS, build_tower, tower_reward

from conftest import run_interaction

# Well separated: yellow closest to the human, then red, green, purple (farthest).
SPREAD = np.array([0.9, 0.6, 0.3, 0.0])
Y, R, G, P = range(4)


def built(partner, action=SPREAD, **kwargs):
    env = rili.make("tower", partners=[partner], switch_prob=0.0, **kwargs)
    env.reset(seed=0)
    _, reward, _, _, info = env.step(action)
    return info["tower"], reward


@pytest.mark.parametrize(
    "partner, tower",
    [
        ("bottom-up", (Y, R, G, P)),  # the closest block at the bottom
        ("top-down", (P, G, R, Y)),  # the closest block at the top
        ("middle-out-a", (G, Y, R, P)),  # the two closest in the middle, lower middle first
        ("middle-out-b", (P, R, Y, G)),  # the two closest in the middle, upper middle first
        ("ends-in", (Y, G, P, R)),  # closest at the bottom, next at the top, then inwards
    ],
)
def test_building_rules_with_well_separated_blocks(partner, tower):
    assert built(partner) == (tower, tower_reward(tower, (0, 1, 2, 3)))
    # ... every time, and it is the rule, not the colours, that decides.
    reordered = SPREAD[[3, 2, 1, 0]]  # now purple is closest
    names = {Y: P, R: G, G: R, P: Y}
    assert built(partner, reordered)[0] == tuple(names[b] for b in tower)


def test_build_tower_is_pure_and_matches_the_fill_order(rng):
    for order in itertools.permutations(range(4)):
        tower = build_tower(SPREAD, order, 0.1, rng)
        for rank, position in enumerate(order):
            assert tower[position] == rank  # the rank-th closest block is block `rank` here


def test_noise_only_among_close_blocks(rng):
    close_pair = [0.9, 0.85, 0.3, 0.0]  # yellow and red within 0.1 of each other
    towers = {build_tower(close_pair, FILL_ORDERS["bottom-up"], 0.1, rng) for _ in range(200)}
    assert towers == {(Y, R, G, P), (R, Y, G, P)}
    # closeness 0: a noiseless human, even for exact ties (lower index first)
    for d in (close_pair, [0.5, 0.5, 0.5, 0.5]):
        assert len({build_tower(d, FILL_ORDERS["bottom-up"], 0.0, rng) for _ in range(50)}) == 1
    assert build_tower([0.5] * 4, FILL_ORDERS["bottom-up"], 0.0, rng) == (Y, R, G, P)


def test_equal_blocks_give_every_tower(rng):
    towers = {build_tower([0.5] * 4, FILL_ORDERS["top-down"], 0.1, rng) for _ in range(1500)}
    assert towers == set(itertools.permutations(range(4)))


def test_env_human_is_noisy_where_blocks_are_close():
    env = rili.make("tower", partners=["bottom-up"], switch_prob=0.0)
    env.reset(seed=0)
    towers = set()
    for _ in range(200):
        _, _, _, _, info = env.step(np.full(4, 1.0))  # all pushed right to the human
        towers.add(info["tower"])
        env.reset()
    assert len(towers) > 12
    env = rili.make("tower", partners=["bottom-up"], closeness=0.0)
    env.reset(seed=0)
    assert env.step(np.full(4, 1.0))[4]["tower"] == (Y, R, G, P)


@pytest.mark.parametrize(
    "tower, reward",
    [((0, 1, 2, 3), 0.0), ((0, 1, 3, 2), -400.0), ((1, 0, 3, 2), -800.0), ((3, 2, 1, 0), -800.0),
     ((0, 2, 1, 3), -400.0)],
)
def test_reward_values(tower, reward):
    assert tower_reward(tower, (0, 1, 2, 3)) == reward


def test_reward_in_the_env_and_custom_target():
    # Bottom-up human: the robot gets its tower by pushing the bottom block closest.
    assert built("bottom-up")[1] == 0.0
    assert built("top-down")[1] == -800.0  # (P, G, R, Y) shares no position with (Y, R, G, P)
    assert built("bottom-up", target=(0, 1, 3, 2))[1] == -400.0
    assert built("top-down", target=("purple", "green", "red", "yellow"))[1] == 0.0


def test_observation_and_info():
    env = rili.make("tower", partners=["ends-in"])
    obs, info = env.reset(seed=0)
    np.testing.assert_array_equal(obs, np.zeros(4))
    assert info["tower"] is None
    np.testing.assert_array_equal(info["strategy"], [0, 3, 1, 2])
    obs, *_ = env.step(np.array([0.2, 1.7, -0.5, 0.4]))  # clipped to [0, 1]
    np.testing.assert_allclose(obs, [0.2, 1.0, 0.0, 0.4], atol=1e-6)

    env = rili.make("tower", partners=["bottom-up"], observe_tower=True)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (20,) and not obs.any()
    obs, _, _, _, info = env.step(SPREAD)
    np.testing.assert_allclose(obs[:4], SPREAD, atol=1e-6)
    grid = obs[4:].reshape(4, 4)  # row = position, column = block
    assert tuple(grid.argmax(axis=1)) == info["tower"] == (Y, R, G, P)
    assert grid.sum() == 4
    # the tower is the partner's doing: a decoder that does not see the partner does not see it
    assert env.partner_obs == tuple(range(4, 20)) and rili.make("tower").partner_obs == ()


def test_partner_keeps_its_rule_and_a_switch_changes_it():
    env = rili.make("tower", partners=["top-down"], switch_prob=0.0)
    _, info = env.reset(seed=0)
    for _ in range(10):
        run_interaction(env, lambda t: env.action_space.sample())
        _, info = env.reset()
        assert env.strategy == FILL_ORDERS["top-down"]
        assert info["partner"] == "top-down"
    env = rili.make("tower", partners=["bottom-up", "middle-out-a"], switch_prob=1.0)
    _, info = env.reset(seed=0)
    seen = set()
    for _ in range(30):
        # the strategy is always the current partner's own rule
        assert env.strategy == FILL_ORDERS[info["partner"]]
        seen.add(info["partner"])
        run_interaction(env, lambda t: SPREAD)
        _, info = env.reset()
    assert seen == {"bottom-up", "middle-out-a"}


def test_user_defined_partner_that_changes_its_rule():
    def pushed_back(order, interaction, rng):
        """Builds bottom-up, until the robot pushes the yellow block all the way: then top-down for good."""
        if order is None:
            return FILL_ORDERS["bottom-up"]
        return FILL_ORDERS["top-down"] if interaction.states[-1][0] >= 1.0 else order

    env = rili.make("tower", partners={"mine": pushed_back}, switch_prob=0.0)
    env.reset(seed=0)
    assert env.step(SPREAD)[4]["tower"] == (Y, R, G, P)
    env.reset()
    assert env.strategy == FILL_ORDERS["bottom-up"]
    env.step(np.array([1.0, 0.6, 0.3, 0.0]))  # still bottom-up in this interaction
    _, info = env.reset()
    np.testing.assert_array_equal(info["strategy"], FILL_ORDERS["top-down"])
    assert env.step(SPREAD)[4]["tower"] == (P, G, R, Y)
    env.reset()
    assert env.strategy == FILL_ORDERS["top-down"]


def test_user_defined_partner_that_tires_of_its_rule():
    def tiring(order, interaction, rng):
        if order is None:
            return FILL_ORDERS["bottom-up"]
        return FILL_ORDERS["top-down"] if rng.random() < 0.2 else order

    env = rili.make("tower", partners={"tiring": tiring}, switch_prob=0.0)
    env.reset(seed=1)
    orders = []
    for _ in range(60):
        orders.append(env.strategy)
        run_interaction(env, lambda t: SPREAD)
        env.reset()
    switch = orders.index(FILL_ORDERS["top-down"])
    assert switch > 0
    assert set(orders[:switch]) == {FILL_ORDERS["bottom-up"]}
    assert set(orders[switch:]) == {FILL_ORDERS["top-down"]}


def test_invalid_fill_order_from_a_user_partner():
    env = rili.make("tower", partners={"bad": lambda order, interaction, rng: (0, 0, 1, 2)})
    with pytest.raises(ValueError, match="'bad'.*fill order"):
        env.reset(seed=0)


@pytest.mark.parametrize("target", [(0, 1, 2), (0, 1, 2, 2), (0, 1, 2, 4), ("yellow", "red", "green", "blue"), 3,
                                    (0.0, 1, 2, 3)])
def test_target_must_be_a_permutation(target):
    with pytest.raises(ValueError, match="target"):
        rili.make("tower", target=target)


@pytest.mark.parametrize("closeness", [-0.1, 1.5, float("nan")])
def test_closeness_is_validated(closeness):
    with pytest.raises(ValueError, match="closeness"):
        rili.make("tower", closeness=closeness)


def test_ends_in_is_built_in_but_new():
    env = rili.make("tower")
    assert "ends-in" in env.builtin_partners()
    assert set(env.partners) == {"bottom-up", "top-down", "middle-out-a", "middle-out-b"}
    assert BLOCK_NAMES == ("yellow", "red", "green", "purple")
    env = rili.make("tower", partners=["ends-in"])
    env.reset(seed=0)
    assert env.strategy == (0, 3, 1, 2)


def test_render_before_and_after_the_build():
    env = rili.make("tower", render_mode="rgb_array")
    env.reset(seed=0)
    before = env.render()
    env.step(SPREAD)
    after = env.render()
    assert before.shape == after.shape and before.dtype == np.uint8
    assert (before != after).any()


def test_a_mutated_user_fill_order_is_rechecked():
    def flips_in_place(order, interaction, rng):
        if order is None:
            return [0, 1, 2, 3]
        order.reverse()  # the same list object, now top-down
        return order

    env = rili.make("tower", partners={"flips": flips_in_place}, switch_prob=0.0)
    env.reset(seed=0)
    assert env.step(SPREAD)[4]["tower"] == (Y, R, G, P)
    env.reset()
    assert env.step(SPREAD)[4]["tower"] == (P, G, R, Y)
