"""The ``latent_types`` option: z is a belief over partner types, computed from a decoder of types."""

import math

import numpy as np
import pytest
import torch

from rili.agents import Agent, make_config
from rili.agents.networks import Decoder, Encoder, TypeBelief

TINY = dict(hidden=32, encoder_hidden=16, decoder_hidden=16, batch_size=8, warmup=4, buffer_size=200)


def tiny_belief(types=3, noise=1.0):
    torch.manual_seed(0)
    decoder = Decoder(2 * (2 + 1), 0, 2, hidden=8, types=types)  # H = 2 steps, obs 2, act 1
    return decoder, TypeBelief(decoder, obs_dim=2, act_dim=1, noise=noise)


def test_the_belief_is_the_posterior_of_the_historys_rewards_under_each_types_model():
    decoder, belief = tiny_belief(noise=0.5)
    history = torch.randn(4, 3, 6 + 2)  # 4 histories of 3 interactions: xi (6), then the 2 rewards
    history[1, 0] = 0.0  # a missing interaction (before the stream's start)
    with torch.no_grad():
        per_type = decoder.type_rewards(history[..., :6])  # (4, 3, H, types)
    log_lik = -0.5 * ((per_type - history[..., 6:].unsqueeze(-1)) / 0.5).square().sum(-2)  # (4, 3, types)
    log_lik[1, 0] = 0.0
    expected = log_lik.sum(1).softmax(-1)
    torch.testing.assert_close(belief(history), expected)
    assert torch.allclose(belief(history).sum(-1), torch.ones(4))

    z, z_next = belief.pair(history)  # a window of k + 1 = 3: histories of n (rows 0, 1) and n + 1 (rows 1, 2)
    torch.testing.assert_close(z, log_lik[:, :2].sum(1).softmax(-1))
    torch.testing.assert_close(z_next, log_lik[:, 1:].sum(1).softmax(-1))
    assert not z.requires_grad


def test_the_windows_loss_is_their_negative_log_marginal_likelihood_per_reward():
    decoder, belief = tiny_belief(types=4)
    window = torch.randn(5, 3, 8)
    window[0, 0] = 0.0  # missing: its rewards do not count
    with torch.no_grad():
        per_type = decoder.type_rewards(window[..., :6])
    log_lik = -0.5 * (per_type - window[..., 6:].unsqueeze(-1)).square().sum(-2)
    log_lik[0, 0] = 0.0
    marginal = torch.log(torch.exp(log_lik.sum(1)).mean(-1))  # log (1/K) sum_c prod_j N(...)
    expected = -marginal.sum() / ((5 * 3 - 1) * 2)
    torch.testing.assert_close(belief.window_nll(window), expected)
    nll, z, z_next = belief.nll_and_pair(window)  # the update's single pass gives the same three
    torch.testing.assert_close(nll, expected)
    for mine, theirs in zip((z, z_next), belief.pair(window)):
        torch.testing.assert_close(mine, theirs)


def test_the_decoder_of_types_predicts_each_types_rewards_mixed_by_the_belief():
    decoder, _ = tiny_belief(types=3)
    xi = torch.randn(7, 6)
    z = torch.softmax(torch.randn(7, 3), -1)
    per_type = decoder.type_rewards(xi)  # (7, H, 3)
    torch.testing.assert_close(decoder(xi, z), (per_type * z.unsqueeze(1)).sum(-1))
    torch.testing.assert_close(decoder(xi, torch.eye(3)[[1] * 7]), per_type[..., 1])
    # per step (H = 2, obs 2, act 1): each step's K rewards from that step alone (next state, action, t / H)
    per_step = Decoder(6, 0, 2, hidden=8, per_step=True, obs_dim=2, types=3)
    steps = [torch.cat([xi[:, 2 * t:2 * t + 2], xi[:, 4 + t:5 + t], torch.full((7, 1), t / 2)], -1) for t in (0, 1)]
    torch.testing.assert_close(per_step.type_rewards(xi), torch.stack([per_step.net(x) for x in steps], 1))


def test_an_agent_of_types_acts_on_its_belief_learns_it_and_keeps_it_through_a_checkpoint(tmp_path):
    agent = Agent("tower", "rili", latent_types=5, **TINY).learn(TINY["warmup"] + 6, progress=False)
    assert agent.latent_size == 5 and isinstance(agent.encoder, TypeBelief)
    assert agent.actor.trunk[0].in_features == agent.obs_dim + 1 + 5 + 1  # state, t / H, belief, reward
    w = agent.buffer.sample(8, agent.config.history, np.random.default_rng(0))
    loss, z, _ = agent.latent_loss(w.window, w.next_obs, w.actions, w.rewards * agent.reward_scale)
    torch.testing.assert_close(loss, agent.encoder.window_nll(w.window))
    torch.testing.assert_close(z.sum(-1), torch.ones(8))
    history = agent.buffer.recent_history(agent.config.history)
    loaded = Agent.load(agent.save(tmp_path / "types.pt"))
    assert loaded.config.latent_types == 5 and isinstance(loaded.encoder, TypeBelief)
    assert Agent("tower", "rili", latent_types=5, latent_type_noise=2.5, **TINY).encoder.noise == 2.5
    torch.testing.assert_close(loaded.latent(history, {}), agent.latent(history, {}))
    # A Tower model saved before latent_types existed (a GRU encoder) loads as it was trained, whatever the default.
    old = Agent("tower", "rili", latent_types=0, **TINY)
    state = old.state_dict()
    for key in ("latent_types", "latent_type_noise"):
        del state["config"][key]
    torch.save(state, tmp_path / "old.pt")
    assert Agent("tower", "rili", **TINY).types == 8  # today's default: the belief
    assert not Agent.load(tmp_path / "old.pt").types and isinstance(Agent.load(tmp_path / "old.pt").encoder, Encoder)
    before = [p.clone() for p in agent.decoder.parameters()]
    agent.latent_update(w)
    assert any(not torch.equal(b, p) for b, p in zip(before, agent.decoder.parameters()))


def test_impossible_values_are_clear_errors_and_types_apply_only_where_partners_keep_their_strategy():
    with pytest.raises(ValueError, match="latent_types must be >= 0"):
        make_config("rili", latent_types=-1)
    with pytest.raises(ValueError, match="latent_type_noise must be positive"):
        make_config("rili", latent_types=4, latent_type_noise=0.0)
    circle = Agent("circle", "rili", latent_types=4, refine_latent=True, **TINY)  # a position is no type
    assert not circle.types and circle.latent_size == circle.config.latent_dim and circle.encoder.refine is not None
    assert Agent("tower", "sac", latent_types=4, **TINY).latent_size == 0  # no latent: nothing to type
    # Tower with the tower observed: the decoder of types predicts rewards only, whatever the partner weight
    observed = Agent("tower", "rili", latent_types=4, partner_prediction_weight=1.0, decoder_sees_partner=False,
                     env_kwargs={"observe_tower": True}, **TINY).learn(TINY["warmup"] + 2, progress=False)
    assert observed.decoder.predicted == 0 and observed.decoder.keep is not None


def test_the_belief_learns_which_builder_it_faces_from_random_pushes():
    # Offline: a buffer of random pushes; only the decoder of types learns. The belief after 4
    # interactions, mapped to builders by majority, must beat what the same belief scores before it
    # learned, and its predicted reward of the next interaction must beat the mean reward (where the
    # GRU encoder's decoder memorises its windows and does worse than that constant: docs/recipes.md).
    def filled(seed):
        agent = Agent("tower", "rili", seed=seed, latent_types=8, warmup=10**9, buffer_size=2000, threads=1)
        return agent.learn(1500, progress=False)

    agent, held = filled(0), filled(1).buffer
    w = held.sample(1000, 4, np.random.default_rng(1))
    builders = np.unique(w.strategy.numpy(), axis=0, return_inverse=True)[1].ravel()

    def guesses() -> np.ndarray:
        with torch.no_grad():
            return agent.encoder(w.history).argmax(-1).numpy()

    def accuracy(guess: np.ndarray) -> float:
        """The share of the held-out windows whose builder is the majority one of their guessed type."""
        return sum(np.bincount(builders[guess == c]).max() for c in np.unique(guess)) / len(guess)

    # What a belief that knows nothing scores: before learning (its types carry no builder: about the majority
    # builder's share, 0.446 here), and the learned guesses shuffled over the windows (the same number of types,
    # of the same sizes, by chance alone: each type's majority is then a little above the overall one).
    untrained = accuracy(guesses())
    for _ in range(1500):
        agent.latent_update(agent.buffer.sample(50, 4, agent.rng))
    guess = guesses()
    trained = accuracy(guess)
    shuffles = np.random.default_rng(2)
    by_chance = max(accuracy(shuffles.permutation(guess)) for _ in range(50))
    print("accuracy: trained", trained, "untrained", untrained, "shuffled, the best of 50", by_chance)
    with torch.no_grad():
        z = agent.encoder(w.history)
        predicted = agent.decoder(agent.decoder_input(w.next_obs, w.actions), z)[:, 0]
    rewards = w.rewards[:, 0] * agent.reward_scale
    error, constant = (predicted - rewards).square().mean().sqrt(), (rewards - rewards.mean()).square().mean().sqrt()
    # Measured on 2026-12-24: trained 0.586, untrained 0.446, the best of 50 shuffles 0.447. The bar is halfway from
    # chance to what learning gave (0.07 above chance): 70 times the chance spread above the floor (0.001), yet
    # room for another platform's arithmetic to learn a little less.
    assert trained > max(untrained, by_chance) + 0.07, (trained, untrained, by_chance)
    assert error < constant - 0.05, (float(error), float(constant))
    with torch.no_grad():
        assert math.isfinite(float(agent.encoder.window_nll(w.window)))
