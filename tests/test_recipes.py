"""Training recipes: the paper's kept exactly by name, and each mechanism of the default one."""

import dataclasses
import json
import math
import re

import numpy as np
import pytest
import torch

from rili import runs
from rili.agents import Agent, AgentConfig, make_config
from rili.agents.config import ENV_RECIPES, RECIPES
from rili.agents.diagnostics import buffer_latent_r2, probe_r2
from rili.agents.networks import TwinCritic

TINY = dict(hidden=32, encoder_hidden=16, decoder_hidden=8, batch_size=8, warmup=4, buffer_size=100)


def test_the_paper_recipe_is_the_dataclass_defaults():
    paper = make_config("rili", "paper")
    assert dataclasses.replace(paper, recipe="paper") == AgentConfig(recipe="paper")
    assert RECIPES["paper"] == {}


def test_the_default_recipe_is_used_unless_told_and_overrides_go_on_top():
    assert make_config("rili").recipe == "default"
    assert make_config("rili").entropy_target == "normalized"
    assert make_config("rili", "paper", entropy_target="normalized").entropy_target == "normalized"
    assert make_config("oracle", recipe="paper").latent == "oracle"
    assert make_config("sili", "default").stability_weight == 1.0  # the algorithm's own settings stay


def test_a_recipe_tunes_one_environment_under_the_overrides(tmp_path):
    tower = ENV_RECIPES["default"]["tower"]
    share = tower["random_interactions"]
    assert make_config("rili", env="tower").random_interactions == share > AgentConfig.random_interactions
    assert make_config("oracle", env="rili/Tower-v0").random_interactions == share
    circle = make_config("rili", env="circle")
    assert circle.fresh_partner and circle.fresh_history > 0 and circle.latent_dynamics_weight > 0
    # Circle's and Driving's narrower latent is theirs: the shared recipe's widths elsewhere, the paper's under paper
    assert (circle.encoder_hidden, circle.decoder_hidden) == (128, 128)
    assert make_config("rili", env="driving").encoder_hidden == 128
    assert (make_config("rili", env="robot").encoder_hidden, make_config("rili").decoder_hidden) == (256, 256)
    assert make_config("rili", "paper", env="circle").decoder_hidden == AgentConfig.decoder_hidden
    assert not make_config("rili").fresh_partner and not make_config("rili", env="circle-n").fresh_partner
    assert not make_config("rili", "paper", env="circle").fresh_partner
    assert make_config("oracle", env="driving").critic_layer_norm and not make_config("oracle").critic_layer_norm
    assert not make_config("oracle", "paper", env="driving").critic_layer_norm
    assert make_config("rili", "paper", env="tower") == make_config("rili", "paper")  # nor in the paper's recipe
    assert make_config("sac", env="tower", random_interactions=0.5).random_interactions == 0.5  # --set goes on top
    assert Agent("tower", "sili", **TINY).config.random_interactions == share
    # a run directory records, and compares, the configuration resolved for its environment
    spec = runs.RunSpec(env="tower", algorithm="rili", seed=0, interactions=5, config={"hidden": 32})
    assert spec.record()["config"]["random_interactions"] == share
    (tmp_path / runs.RUN_FILE).write_text(json.dumps(spec.record()))
    runs.check_run_dir(spec, tmp_path)
    with pytest.raises(ValueError, match="differs in config"):
        runs.check_run_dir(runs.RunSpec(**{**vars(spec), "config": {"hidden": 32, "random_interactions": 0.0}}),
                           tmp_path)


def test_an_unknown_recipe_is_a_clear_error():
    with pytest.raises(ValueError, match="unknown recipe 'fast'; accepted: paper, default"):
        make_config("rili", "fast")
    with pytest.raises(ValueError, match="entropy_target must be one of box, normalized"):
        make_config("rili", entropy_target="wide")


@pytest.mark.parametrize("env, half_width", [("circle", 0.2), ("driving", None)])
def test_the_entropy_target_in_the_normalised_box(env, half_width):
    paper = Agent(env, "sac", recipe="paper", **TINY)
    fixed = Agent(env, "sac", recipe="paper", entropy_target="normalized", **TINY)
    assert paper.target_entropy == -paper.act_dim
    shift = np.log((paper.action_high - paper.action_low) / 2).sum()
    assert fixed.target_entropy == pytest.approx(-fixed.act_dim + shift)
    if half_width is not None:  # Circle: -2 + 2 log 0.2 = -5.22
        assert fixed.target_entropy == pytest.approx(-2 + 2 * math.log(half_width))


def test_a_checkpoint_from_before_recipes_loads_as_the_papers(tmp_path):
    agent = Agent("circle", "sac", recipe="paper", **TINY)
    state = agent.state_dict()
    for key in ("recipe", "entropy_target", "reward_feedback", "critic_layer_norm"):
        del state["config"][key]
    torch.save(state, tmp_path / "old.pt")
    loaded = Agent.load(tmp_path / "old.pt")
    assert loaded.config.recipe == "paper" and loaded.target_entropy == -2


def test_a_key_added_after_a_save_keeps_the_behaviour_the_model_was_trained_with(tmp_path):
    # A Driving model of the default recipe saved before decoder_sees_partner existed had a decoder
    # that saw the partner car; today's default hides it, so loading must not take the recipe's value.
    agent = Agent("driving", "rili", partner_prediction_weight=0.0, **TINY)  # (a later key still, so absent too)
    state = agent.state_dict()
    for key in ("decoder_sees_partner", "partner_prediction_weight", "latent_types", "latent_type_noise"):
        del state["config"][key]
    torch.save(state, tmp_path / "old.pt")
    loaded = Agent.load(tmp_path / "old.pt")
    assert loaded.config.recipe == "default" and loaded.config.decoder_sees_partner
    assert loaded.decoder.keep is None

    spec = runs.RunSpec(env="driving", algorithm="rili", seed=0, interactions=5, config=dict(TINY))
    run_dir = tmp_path / "recorded"
    run_dir.mkdir()
    record = spec.record()
    for key in ("decoder_sees_partner", "partner_prediction_weight", "latent_types", "latent_type_noise"):
        del record["config"][key]
    (run_dir / runs.RUN_FILE).write_text(json.dumps(record))
    assert runs.read_run(run_dir).config["decoder_sees_partner"] is True
    with pytest.raises(ValueError, match="differs in config"):
        runs.check_run_dir(spec, run_dir)  # not the training today's default would continue


# The options removed after 7c8dfa9 at their old defaults (off), as checkpoints and run.json files of then hold them.
OLD_OFF = {"critic_fourier_features": 0, "critic_fourier_scale": 3.0, "n_step": 1, "policy_encoder_tau": None,
           "latent_weight_decay": 0.0, "latent_type_spread": False, "balanced_types": False, "replay_priority": 0.0,
           "replay_priority_correction": 0.4, "random_when_failing": False, "action_candidates": 0, "reset_at": []}


def test_a_checkpoint_with_the_removed_options_off_loads_and_acts_as_saved(tmp_path):
    from rili.agents.config import REMOVED_OPTIONS

    assert set(OLD_OFF) == set(REMOVED_OPTIONS) and not set(OLD_OFF) & {f.name for f in dataclasses.fields(AgentConfig)}
    agent = Agent("circle", "rili", **TINY)
    agent.learn(TINY["warmup"] + 2, progress=False)
    state = agent.state_dict()
    state["config"] = {**state["config"], **OLD_OFF, "reset_at": ()}  # a tuple in a checkpoint, a list in JSON
    state["buffer"] = {**state["buffer"], "priorities": torch.ones(agent.buffer.capacity, dtype=torch.float64)}
    torch.save(state, tmp_path / "old.pt")
    loaded = Agent.load(tmp_path / "old.pt")
    assert loaded.config == agent.config and not hasattr(loaded.buffer, "priorities")
    obs, info = loaded.reset()
    z = loaded.next_latent(info)
    agent.reset()
    np.testing.assert_array_equal(loaded.predict(obs, 0, z), agent.predict(obs, 0, agent.next_latent(info)))
    # a dependent option at another value did nothing where the option it acted through was off
    torch.save({**state, "config": {**state["config"], "replay_priority_correction": 1.0}}, tmp_path / "dep.pt")
    assert Agent.load(tmp_path / "dep.pt").config == agent.config

    spec = runs.RunSpec(env="circle", algorithm="rili", seed=0, interactions=5, config=dict(TINY))
    run_dir = tmp_path / "recorded"
    run_dir.mkdir()
    record = spec.record()
    (run_dir / runs.RUN_FILE).write_text(json.dumps({**record, "config": {**record["config"], **OLD_OFF}}))
    assert runs.read_run(run_dir).config == record["config"]
    runs.check_run_dir(spec, run_dir)  # the same training: it may be continued


@pytest.mark.parametrize("option, value", [("reset_at", [1500]), ("critic_fourier_features", 64), ("n_step", 3),
                                           ("policy_encoder_tau", 0.05), ("replay_priority", 0.6),
                                           ("critic_fourier_scale", 10.0)])
def test_a_saved_run_that_used_a_removed_option_fails_to_load_naming_it(tmp_path, option, value):
    from rili.agents.config import REMOVED_OPTIONS

    agent = Agent("circle", "rili", **TINY)
    state = agent.state_dict()
    used = {option: value, **({"critic_fourier_features": 64} if option == "critic_fourier_scale" else {})}
    state["config"] = {**state["config"], **OLD_OFF, **used}
    torch.save(state, tmp_path / "old.pt")
    named = ", ".join(f"{name}={used[name]!r}" for name in REMOVED_OPTIONS if name in used)  # in the table's order
    kind = "options" if len(used) > 1 else "an option"
    expected = f"^the saved configuration uses {re.escape(named)}, {kind} removed after commit 7c8dfa9; load it with " \
               f"that commit's rili$"
    with pytest.raises(ValueError, match=expected) as error:
        Agent.load(tmp_path / "old.pt")
    assert "\n" not in str(error.value)
    spec = runs.RunSpec(env="circle", algorithm="rili", seed=0, interactions=5, config=dict(TINY))
    run_dir = tmp_path / "recorded"
    run_dir.mkdir()
    record = spec.record()
    (run_dir / runs.RUN_FILE).write_text(json.dumps({**record, "config": {**record["config"], **OLD_OFF, **used}}))
    with pytest.raises(ValueError, match=expected):
        runs.read_run(run_dir)
    with pytest.raises(ValueError, match=f"unknown agent parameter.*\\({option}: removed after commit 7c8dfa9\\)"):
        make_config("rili", **{option: value})


def test_reward_feedback_shows_the_policy_the_previous_steps_reward(monkeypatch):
    agent = Agent("circle", "oracle", reward_feedback=True, **TINY)
    assert agent.actor.trunk[0].in_features == agent.obs_dim + 1 + 2 + 1
    seen = []
    predict = agent.predict
    monkeypatch.setattr(agent, "predict", lambda obs, t, z, deterministic, prev_reward: (
        seen.append(prev_reward), predict(obs, t, z, deterministic, prev_reward))[1])
    env = agent.make_env(partner="dynamics1")
    obs, info = env.reset(seed=0)
    record = agent.run_interaction(env, obs, info, agent.latent(None, info), "sample")
    assert seen == [0.0, *record.rewards[:-1]]


def test_transition_inputs_carry_the_previous_reward_and_reset_it_across_the_boundary():
    agent = Agent("circle", "oracle", reward_feedback=True, **TINY)
    agent.learn(TINY["warmup"], progress=False)
    w = agent.buffer.sample(3, 1, agent.rng)
    x, x_next = agent.transition_inputs(w, w.strategy, w.next_strategy)
    h, scale = agent.horizon, agent.reward_scale
    x, x_next = x.view(3, h, -1), x_next.view(3, h, -1)
    rewards = w.rewards * scale
    torch.testing.assert_close(x[:, 0, -1], torch.zeros(3))
    torch.testing.assert_close(x[:, 1:, -1], rewards[:, :-1])
    torch.testing.assert_close(x_next[:, :-1, -1], rewards[:, :-1])
    torch.testing.assert_close(x_next[:, -1, -1], torch.zeros(3))  # s_0 of the next interaction
    torch.testing.assert_close(x_next[:, -1, :2], w.next_first_obs)
    torch.testing.assert_close(x_next[:, -1, 3:5], w.next_strategy)
    # Without feedback the inputs are the same less that column.
    plain = Agent("circle", "oracle", reward_feedback=False, **TINY)
    px, px_next = plain.transition_inputs(w, w.strategy, w.next_strategy)
    torch.testing.assert_close(px, x.reshape(3 * h, -1)[:, :-1])
    torch.testing.assert_close(px_next, x_next.reshape(3 * h, -1)[:, :-1])


def test_a_layer_normed_critic_is_two_mlps_with_layer_norm():
    torch.manual_seed(0)
    critic = TwinCritic(5, 2, 16, layer_norm=True)
    x, a = torch.randn(7, 5), torch.randn(7, 2)
    q = critic(x, a)
    (w0, w1, w2), (b0, b1, b2) = critic.weights, critic.biases
    for e in range(2):
        h = torch.cat([x, a], -1) @ w0[e] + b0[e]
        h = torch.relu(torch.nn.functional.layer_norm(h, (16,)))
        h = torch.relu(torch.nn.functional.layer_norm(h @ w1[e] + b1[e], (16,)))
        torch.testing.assert_close(q[e], (h @ w2[e] + b2[e]).squeeze(-1))
    plain = TwinCritic(5, 2, 16)
    plain.load_state_dict(critic.state_dict())
    assert not torch.allclose(plain(x, a), q)


def test_the_probe_reads_a_linear_latent_and_not_noise():
    rng = np.random.default_rng(0)
    strategies = rng.normal(size=(400, 2))
    latents = np.concatenate([strategies @ rng.normal(size=(2, 6)), rng.normal(size=(400, 4))], axis=1)
    assert probe_r2(latents, strategies) > 0.999
    assert probe_r2(rng.normal(size=(400, 6)), strategies) < 0.1
    assert math.isnan(probe_r2(latents[:5], strategies[:5]))
    with pytest.raises(ValueError, match="differ in length"):
        probe_r2(latents, strategies[:10])


def test_the_buffer_probe_leaves_training_untouched():
    agent = Agent("circle", "rili", **TINY)
    agent.learn(TINY["warmup"] + 2, progress=False)
    before = agent.rng.bit_generator.state
    r2 = buffer_latent_r2(agent, samples=64)
    assert np.isfinite(r2) and agent.rng.bit_generator.state == before
    assert math.isnan(buffer_latent_r2(Agent("circle", "sac", **TINY)))


def test_evaluate_returns_the_latents_and_strategies_it_saw():
    agent = Agent("circle", "oracle", **TINY)
    result = agent.evaluate(partners=["dynamics1"], interactions=5)["dynamics1"]
    assert np.shape(result["latents"]) == (5, 2) and np.shape(result["strategies"]) == (5, 2)
    np.testing.assert_allclose(result["latents"], result["strategies"], atol=1e-6)  # the Oracle is told


def test_training_logs_the_latent_probe(tmp_path, monkeypatch):
    import pandas as pd

    import rili.agents.agent as agent_module

    monkeypatch.setattr(agent_module, "PROBE_EVERY", 5)
    agent = Agent("circle", "rili", **TINY)
    agent.learn(10, progress=False, log_dir=tmp_path)
    log = pd.read_csv(tmp_path / "progress.csv")
    assert log["latent_r2"].notna().tolist() == [i % 5 == 0 for i in range(1, 11)]
    sac = Agent("circle", "sac", **TINY)
    sac.learn(5, progress=False, log_dir=tmp_path / "sac")
    assert pd.read_csv(tmp_path / "sac" / "progress.csv")["latent_r2"].isna().all()


def test_a_per_step_decoder_reads_each_step_alone():
    from rili.agents.networks import Decoder

    torch.manual_seed(0)
    h, obs, act = 4, 2, 3
    decoder = Decoder(h * (obs + act), 5, h, 16, per_step=True, obs_dim=obs)
    states, actions, z = torch.randn(6, h, obs), torch.randn(6, h, act), torch.randn(6, 5)
    rewards = decoder(torch.cat([states.reshape(6, -1), actions.reshape(6, -1)], -1), z)
    assert rewards.shape == (6, h)
    for t in range(h):
        alone = decoder.net(torch.cat([states[:, t], actions[:, t], torch.full((6, 1), t / h), z], -1)).squeeze(-1)
        torch.testing.assert_close(rewards[:, t], alone)
    changed = states.clone()
    changed[:, 2] += 1.0  # another state at step 2 changes that step's reward only
    moved = decoder(torch.cat([changed.reshape(6, -1), actions.reshape(6, -1)], -1), z)
    torch.testing.assert_close(moved[:, [0, 1, 3]], rewards[:, [0, 1, 3]])
    assert not torch.allclose(moved[:, 2], rewards[:, 2])


@pytest.mark.parametrize("per_step", [False, True])
def test_a_decoder_that_does_not_see_the_partner_ignores_its_state_entries(per_step):
    from rili.agents.networks import Decoder

    torch.manual_seed(0)
    h, obs, act = 3, 4, 1
    decoder = Decoder(h * (obs + act), 5, h, 16, per_step=per_step, obs_dim=obs, hidden_obs=(2, 3))
    states, actions, z = torch.randn(6, h, obs), torch.randn(6, h, act), torch.randn(6, 5)
    xi = lambda s: torch.cat([s.reshape(6, -1), actions.reshape(6, -1)], -1)  # noqa: E731
    rewards = decoder(xi(states), z)
    partner_moved, ego_moved = states.clone(), states.clone()
    partner_moved[..., 2:] += 1.0
    ego_moved[..., 0] += 1.0
    torch.testing.assert_close(decoder(xi(partner_moved), z), rewards)
    assert not torch.allclose(decoder(xi(ego_moved), z), rewards)
    assert "keep" not in decoder.state_dict()  # it follows the config: checkpoints are unchanged


def test_on_driving_the_decoder_can_be_kept_from_seeing_the_partner_car(tmp_path):
    agent = Agent("driving", "rili", **TINY)  # the default recipe
    assert agent.env.partner_obs == (2, 3)
    states = agent.decoder.keep[: agent.horizon * 4].view(agent.horizon, 4)  # xi: the H states first, then actions
    assert states.tolist() == [[1, 1, 0, 0]] * agent.horizon and agent.decoder.keep[agent.horizon * 4:].all()
    assert Agent("driving", "rili", recipe="paper", **TINY).decoder.keep is None  # the paper's decoder sees everything
    assert Agent("circle", "rili", **TINY).decoder.keep is None  # Circle shows no partner
    agent.learn(TINY["warmup"] + 2, progress=False)
    agent.save(tmp_path / "run")
    assert Agent.load(tmp_path / "run").decoder.keep is not None


@pytest.mark.parametrize("refine", [False, True])
def test_the_decoder_can_also_predict_the_partners_next_states(refine):
    """partner_prediction_weight: Driving's decoder predicts each next state's partner car (x, y, scaled from the
    observation box to [-1, 1]) besides its reward, and the latent loss adds that squared error at the weight, step
    for step (here against the loss computed by hand from the decoder's two outputs)."""
    agent = Agent("driving", "rili", partner_prediction_weight=0.5, refine_latent=refine, **TINY)
    assert agent.decoder.predicted == 2 and agent.refines == refine
    agent.learn(TINY["warmup"], progress=False)
    w = agent.buffer.sample(6, agent.config.history, agent.rng)
    rewards = w.rewards * agent.reward_scale
    refine_at = torch.full((6,), 3) if refine else None
    loss, z, _ = agent.latent_loss(w.window, w.next_obs, w.actions, rewards, refine_at)
    xi = agent.decoder_input(w.next_obs, w.actions)
    z0 = z[:, 0] if refine else z
    predicted_rewards, predicted_partner = agent.decoder.predict(xi, z0)
    assert predicted_partner.shape == (6, agent.horizon, 2)
    torch.testing.assert_close(predicted_rewards, agent.decoder(xi, z0))  # forward is the reward part
    # the targets: the partner car's x in [-1.5, 1.5] and y in [7, 17], each scaled to [-1, 1]
    partner = (w.next_obs[..., 2:4] - torch.tensor([0.0, 12.0])) / torch.tensor([1.5, 5.0])
    assert partner.abs().max() <= 1
    step_error = (predicted_rewards - rewards) ** 2 + 0.5 * ((predicted_partner - partner) ** 2).mean(-1)
    if not refine:
        torch.testing.assert_close(loss, step_error.mean())
    else:  # z_0 on every step, and z_3 on steps 3 .. H - 1 weighted by H - 1
        h = agent.horizon
        r3, p3 = agent.decoder.predict(xi, z[:, 3])
        later = (r3 - rewards) ** 2 + 0.5 * ((p3 - partner) ** 2).mean(-1)
        expected = (step_error.sum() + (h - 1) * later[:, 3:].sum()) / (6 * h * (h + 1) / 2)
        torch.testing.assert_close(loss, expected)
    # where the environment shows no partner there is nothing more to predict; the decoder must not see what it predicts
    assert Agent("circle", "rili", partner_prediction_weight=0.5, **TINY).decoder.predicted == 0
    with pytest.raises(ValueError, match="set decoder_sees_partner=false or partner_prediction_weight=0"):
        Agent("driving", "rili", recipe="paper", partner_prediction_weight=0.5, **TINY)


def test_short_interactions_get_a_floor_of_updates():
    tower = dict(TINY, warmup=2)
    plain = Agent("tower", "sac", recipe="paper", **tower)  # H = 1: one update per interaction
    floored = Agent("tower", "sac", recipe="paper", min_updates_per_interaction=3, **tower)
    for agent in (plain, floored):
        agent.learn(6, progress=False)
    assert (plain.updates_done, floored.updates_done) == (4, 12)  # 4 interactions after warmup
    circle = Agent("circle", "sac", recipe="paper", min_updates_per_interaction=3, **TINY)
    circle.learn(TINY["warmup"] + 1, progress=False)
    assert circle.updates_done == circle.horizon  # H = 10 updates exceed the floor
    with pytest.raises(ValueError, match="min_updates_per_interaction"):
        make_config("rili", min_updates_per_interaction=-1)


def test_the_discount_per_interaction_is_the_same_whatever_the_interactions_length():
    circle = Agent("circle", "sac", recipe="paper", interaction_discount=0.6, **TINY)  # H = 10
    tower = Agent("tower", "sac", recipe="paper", interaction_discount=0.6, **TINY)  # H = 1
    assert circle.gamma ** circle.horizon == pytest.approx(0.6) and tower.gamma == pytest.approx(0.6)
    assert Agent("tower", "sac", recipe="paper", **TINY).gamma == 0.99  # unset: gamma per step
    # `default` keeps Circle's per-step 0.95 exactly, and looks as few interactions ahead on Tower
    assert Agent("circle", "sac", **TINY).gamma == 0.95
    assert Agent("tower", "sac", **TINY).gamma == pytest.approx(0.95 ** 10)
    # an explicit gamma is the one used, over the recipe's discount per interaction
    assert make_config("rili", gamma=0.98).interaction_discount is None
    assert Agent("tower", "sac", gamma=0.98, **TINY).gamma == 0.98
    with pytest.raises(ValueError, match="interaction_discount must lie in"):
        make_config("rili", interaction_discount=1.0)


def test_a_refined_latent_reads_only_the_steps_before_t_and_starts_as_z():
    agent = Agent("circle", "rili", refine_latent=True, **TINY)
    h, z = agent.horizon, torch.randn(agent.config.latent_dim)
    rng = np.random.default_rng(0)
    next_obs, actions, rewards = rng.normal(size=(h, 2)), rng.normal(size=(h, 2)), rng.normal(size=h) * 100
    # U starts at zero: before any training z_t is z.
    torch.testing.assert_close(agent.refined_latent(z, 3, next_obs, actions, rewards), z)
    with torch.no_grad():
        for p in agent.encoder.refine.parameters():
            p.normal_()
    t = 3
    z_t = agent.refined_latent(z, t, next_obs, actions, rewards)
    assert not torch.allclose(z_t, z)
    later = [a.copy() for a in (next_obs, actions, rewards)]
    for a in later:
        a[t:] += 5.0  # steps t .. H - 1 have not happened yet: they must not matter
    torch.testing.assert_close(agent.refined_latent(z, t, *later), z_t)
    earlier = rewards.copy()
    earlier[t - 1] += 50.0  # the reward of step t - 1 has been seen
    assert not torch.allclose(agent.refined_latent(z, t, next_obs, actions, earlier), z_t)


@pytest.mark.parametrize("sees_partner", [False, True])
def test_a_refined_latent_reads_the_partners_state_only_where_the_decoder_does(sees_partner):
    agent = Agent("driving", "rili", refine_latent=True, decoder_sees_partner=sees_partner,
                  partner_prediction_weight=0.0 if sees_partner else 1.0, **TINY)
    with torch.no_grad():
        for p in agent.encoder.refine.parameters():
            p.normal_()
    h, z = agent.horizon, torch.randn(agent.config.latent_dim)
    rng = np.random.default_rng(0)
    next_obs, actions, rewards = rng.normal(size=(h, agent.obs_dim)), rng.normal(size=(h, 1)), rng.normal(size=h)
    moved = next_obs.copy()
    moved[:, list(agent.env.partner_obs)] += 1.0  # the partner car elsewhere in the steps already seen
    same = torch.allclose(agent.refined_latent(z, 4, moved, actions, rewards),
                          agent.refined_latent(z, 4, next_obs, actions, rewards))
    assert same != sees_partner


def test_algorithms_without_an_encoder_run_with_refine_latent_set():
    for algorithm in ("sac", "oracle"):  # refine_latent is on, but there is no encoder whose z to refine
        agent = Agent("circle", algorithm, refine_latent=True, **TINY).learn(TINY["warmup"] + 2, progress=False)
        assert agent.encoder is None and agent.updates_done > 0


def test_a_latent_is_refined_only_where_an_interaction_has_steps_after_its_first():
    tower = Agent("tower", "rili", refine_latent=True, **TINY).learn(TINY["warmup"] + 2, progress=False)
    assert tower.horizon == 1 and not tower.refines and tower.encoder.refine is None and tower.updates_done > 0
    assert Agent("circle", "rili", refine_latent=True, **TINY).refines


@pytest.mark.parametrize("per_step_decoder", [False, True])
def test_each_refined_latent_is_trained_on_the_rewards_still_to_come(per_step_decoder):
    agent = Agent("circle", "rili", refine_latent=True, per_step_decoder=per_step_decoder, latent_dynamics_weight=0.0,
                  **TINY)  # the loss below is the rewards' alone
    assert agent.decoder.per_step == per_step_decoder
    agent.learn(TINY["warmup"] + 1, progress=False)
    w = agent.buffer.sample(5, agent.config.history, agent.rng)
    scale, h = agent.reward_scale, agent.horizon
    rewards = w.rewards * scale
    with pytest.raises(ValueError, match="refine_at"):
        agent.latent_loss(w.window, w.next_obs, w.actions, rewards)
    # Each window scores z_0 and one drawn z_t: over the draws t = 1 .. H - 1 (the same t in every window,
    # or each window its own), the loss averages to every z_t's error on every reward still to come.
    losses = [agent.latent_loss(w.window, w.next_obs, w.actions, rewards, torch.full((5,), t))[0] for t in range(1, h)]
    mixed = torch.tensor([1, h - 1, 2, 5, 3])
    loss, zs, z_next = agent.latent_loss(w.window, w.next_obs, w.actions, rewards, mixed)
    assert zs.shape == (5, h, agent.config.latent_dim) and z_next.shape == (5, agent.config.latent_dim)
    torch.testing.assert_close(zs[:, 0], agent.encoder(w.history))  # z_0 is the interaction's z
    xi = agent.decoder_input(w.next_obs, w.actions)
    predicted = torch.stack([agent.decoder(xi, zs[:, t]) for t in range(h)], dim=1)  # (B, t, step)
    errors = (predicted - rewards.unsqueeze(1)) ** 2
    expected = sum(errors[:, t, t:].sum() for t in range(h)) / (5 * h * (h + 1) / 2)
    torch.testing.assert_close(torch.stack(losses).mean(), expected)
    drawn = errors[:, 0].sum() + (h - 1) * sum(errors[b, t, t:].sum() for b, t in enumerate(mixed.tolist()))
    torch.testing.assert_close(loss, drawn / (5 * h * (h + 1) / 2))
    assert set(agent.refine_steps(1000).tolist()) == set(range(1, h))  # every refined step, and only those
    # The critics' inputs read z_t at step t and the next interaction's z after the last step.
    x, x_next = agent.transition_inputs(w, zs.detach(), z_next)
    latent = slice(2 + 1, 2 + 1 + agent.config.latent_dim)  # after (x, y) and t / H
    torch.testing.assert_close(x.view(5, h, -1)[:, :, latent], zs.detach())
    torch.testing.assert_close(x_next.view(5, h, -1)[:, :-1, latent], zs.detach()[:, 1:])
    torch.testing.assert_close(x_next.view(5, h, -1)[:, -1, latent], z_next)


def test_a_refined_latent_is_what_the_policy_acts_on_and_it_survives_a_checkpoint(tmp_path):
    agent = Agent("circle", "rili", refine_latent=True, **TINY).learn(TINY["warmup"] + 3, progress=False)
    seen = []
    agent.predict = lambda obs, t, z, deterministic=True, prev_reward=0.0: seen.append(z.clone()) or np.zeros(2)
    env = agent.make_env(partner="dynamics1")
    obs, info = env.reset(seed=1)
    z = agent.latent(torch.zeros(agent.config.history, agent.buffer.feature_dim), info)
    record = agent.run_interaction(env, obs, info, z, policy="mean")
    torch.testing.assert_close(seen[0], z)
    for t in range(1, agent.horizon):
        torch.testing.assert_close(seen[t], agent.refined_latent(z, t, record.next_obs, record.actions, record.rewards))
    loaded = Agent.load(agent.save(tmp_path / "c.pt"))
    assert loaded.config.refine_latent and loaded.encoder.refine is not None
    assert Agent("circle", "rili", recipe="paper", **TINY).encoder.refine is None


@pytest.mark.parametrize("refine", [False, True])
def test_the_latent_dynamics_term_predicts_the_next_latent_from_this_one_and_the_interaction(refine, tmp_path):
    weight = 0.5
    agent = Agent("circle", "rili", refine_latent=refine, latent_dynamics_weight=weight, **TINY)
    plain = Agent("circle", "rili", refine_latent=refine, latent_dynamics_weight=0.0, **TINY)
    assert plain.decoder.dynamics is None and agent.decoder.dynamics is not None
    agent.learn(TINY["warmup"] + 2, progress=False)
    state = {k: v for k, v in agent.decoder.state_dict().items() if not k.startswith("dynamics.")}
    plain.encoder.load_state_dict(agent.encoder.state_dict())
    plain.decoder.load_state_dict(state)
    w = agent.buffer.sample(6, agent.config.history, agent.rng)
    rewards, refine_at = w.rewards * agent.reward_scale, torch.full((6,), 3)
    loss = agent.latent_loss(w.window, w.next_obs, w.actions, rewards, refine_at)[0]
    base = plain.latent_loss(w.window, w.next_obs, w.actions, rewards, refine_at)[0]
    z, z_next = agent.encoder.pair(w.window)
    predicted = agent.decoder.dynamics(torch.cat([z, w.window[:, -1]], dim=-1))  # from z^n and interaction n
    error = (predicted - z_next).square().sum(-1).mean() / z_next.var(0).sum().clamp_min(0.1)
    torch.testing.assert_close(loss, base + weight * error)
    # The term's gradient reaches the encoder (z^n must carry what it predicts), not the target z^{n+1}.
    agent.encoder.zero_grad()
    agent.latent_dynamics_error(z, w.window[:, -1], z_next).backward()
    assert agent.encoder.head.weight.grad.abs().sum() > 0 and not z_next.requires_grad
    # The dynamics network is part of the decoder: in its optimiser and its checkpoint.
    assert any(p is agent.decoder.dynamics[0].weight for p in agent.latent_opt.param_groups[0]["params"])
    loaded = Agent.load(agent.save(tmp_path / "a.pt"))
    torch.testing.assert_close(loaded.decoder.dynamics[0].weight, agent.decoder.dynamics[0].weight)
    with pytest.raises(ValueError, match="latent_dynamics_weight must be >= 0"):
        Agent("circle", "rili", latent_dynamics_weight=-1.0, **TINY)


def angle_moved(before: torch.Tensor, after: torch.Tensor) -> float:
    """How far a Circle partner moved round the circle (radians) between two strategies (x, y)."""
    (x0, y0), (x1, y1) = before.tolist(), after.tolist()
    return abs(math.remainder(math.atan2(y1, x1) - math.atan2(y0, x0), 2 * math.pi))


def test_fresh_history_restarts_the_encoders_history_while_the_partner_carries_on():
    agent = Agent("circle", "rili", fresh_history=0.5, fresh_partner=False, **TINY)
    plain = Agent("circle", "rili", fresh_history=0.0, fresh_partner=False, **TINY)
    strategies = []
    agent.learn(40, progress=False, callback=lambda a, row: strategies.append(a.buffer.strategies[
        (a.buffer.total - 1) % a.buffer.capacity].clone()))
    plain.learn(40, progress=False)
    positions = agent.buffer.position[:40].tolist()
    assert positions[:TINY["warmup"] + 1] == list(range(TINY["warmup"] + 1))  # none during warmup
    restarts = [n for n in range(1, 40) if positions[n] == 0]
    assert 8 <= len(restarts) <= 30 and plain.buffer.position[:40].tolist() == list(range(40))
    # The environment was not reset there: the partner moved on by its rule from where it was (by one of the
    # built-in angle steps, or not at all), not to a new random angle.
    partners, steps = agent.buffer.partners[:40], [0.0, *agent.env.steps.values()]
    for n in restarts:
        if partners[n] == partners[n - 1]:
            moved = angle_moved(strategies[n - 1], strategies[n])
            assert min(abs(moved - step) for step in steps) < 1e-4
    # And the encoder learns from those empty histories: a window whose interaction opens a stream has one.
    w = agent.buffer.sample(64, agent.config.history, np.random.default_rng(0))
    opens = agent.buffer.position[w.index % agent.buffer.capacity] == 0
    assert opens.any() and torch.count_nonzero(w.history[opens]) == 0
    with pytest.raises(ValueError, match="fresh_history must lie in"):
        Agent("circle", "rili", fresh_history=1.5, **TINY)


def test_fresh_partner_meets_a_newly_drawn_partner_where_the_history_restarts():
    agent = Agent("circle", "rili", fresh_history=0.5, fresh_partner=True, **TINY)
    strategies, indices = [], []

    def record(a, row):
        strategies.append(a.buffer.strategies[(a.buffer.total - 1) % a.buffer.capacity].clone())
        indices.append(a.env.interaction_index)

    agent.learn(40, progress=False, callback=record)
    positions = agent.buffer.position[:40].tolist()
    restarts = [n for n in range(1, 40) if positions[n] == 0]
    assert len(restarts) >= 8
    # The environment's stream restarts with the buffer's: a new partner, counted from its first interaction ...
    assert [n for n in range(1, 40) if indices[n] == 0] == restarts
    # ... found at a newly drawn angle, not one rule step (or none) from where the last partner was.
    steps = [0.0, *agent.env.steps.values()]
    jumps = []
    for n in restarts:
        moved = angle_moved(strategies[n - 1], strategies[n])
        jumps.append(min(abs(moved - step) for step in steps) > 1e-3)
    assert sum(jumps) >= len(restarts) - 1
    # Between restarts the partner follows its rule as before.
    for n in range(1, 40):
        if n not in restarts and agent.buffer.partners[n] == agent.buffer.partners[n - 1]:
            moved = angle_moved(strategies[n - 1], strategies[n])
            assert min(abs(moved - step) for step in steps) < 1e-4
    with pytest.raises(ValueError, match="fresh_partner draws a new partner where fresh_history"):
        Agent("circle", "rili", fresh_history=0.0, fresh_partner=True, **TINY)
