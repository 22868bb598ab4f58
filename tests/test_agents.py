"""The agent: buffer windows, networks, losses, the cross-interaction target, checkpoints, resume."""

import copy

import numpy as np
import pytest
import torch

import rili
from rili.agents import ALGORITHMS, Agent, make_config
from rili.agents.buffer import InteractionBuffer
from rili.agents.networks import Actor, Decoder, Encoder, StepEmbedding, TypeBelief
from rili.envs.core import InteractionRecord

TINY = dict(hidden=32, encoder_hidden=16, decoder_hidden=16, batch_size=8, warmup=3, buffer_size=500)


def fill_buffer(buffer, n, stream_breaks=()):
    """n synthetic interactions whose rewards encode their global index."""
    h = buffer.horizon
    for i in range(n):
        if i in stream_breaks:
            buffer.start_stream()
        obs = np.full((h, buffer.obs_dim), i, dtype=float)
        buffer.add(InteractionRecord(obs, obs + 0.5, np.zeros((h, buffer.act_dim)), np.full(h, float(i)),
                                     np.array([i, -i]), f"p{i % 2}", {}))


# ------------------------------------------------------------------ buffer
def test_windows_are_consecutive_interactions_of_one_stream():
    buf = InteractionBuffer(100, horizon=3, obs_dim=2, act_dim=1, strategy_dim=2, reward_scale=1.0)
    fill_buffer(buf, 60, stream_breaks={30})
    w = buf.sample(256, k=4, rng=np.random.default_rng(0))
    n = w.index.numpy()
    assert not np.any(n == 29), "the last interaction of a stream has no successor to bootstrap into"
    assert np.all(n <= 58)
    reward_col = -1  # the features end with the interaction's (scaled) rewards
    for b, i in enumerate(n):
        stream_start = 0 if i < 30 else 30
        assert w.obs[b, 0, 0] == i
        assert w.next_first_obs[b, 0] == i + 1
        assert w.next_strategy[b, 0] == i + 1
        for j in range(4):  # history of n: n-4 .. n-1, zeros before the stream's start
            src = i - 4 + j
            expected = src if src >= stream_start else 0.0
            assert w.history[b, j, reward_col] == expected
            src_next = src + 1
            expected_next = src_next if src_next >= stream_start else 0.0
            assert w.next_history[b, j, reward_col] == expected_next


def test_ring_buffer_never_mixes_overwritten_history():
    buf = InteractionBuffer(10, horizon=2, obs_dim=1, act_dim=1, strategy_dim=2)
    fill_buffer(buf, 25)
    w = buf.sample(200, k=4, rng=np.random.default_rng(1))
    n = w.index.numpy()
    assert n.min() >= 15 and n.max() <= 23
    for b, i in enumerate(n):
        for j in range(4):
            src = i - 4 + j
            assert w.history[b, j, -1] == (src if src >= 15 else 0.0)


def test_buffer_of_30000_interactions_is_small():
    buf = InteractionBuffer(30_000, horizon=10, obs_dim=3, act_dim=3, strategy_dim=3)
    size = sum(t.element_size() * t.nelement() for t in buf.state_dict().values() if isinstance(t, torch.Tensor))
    assert size < 200 * 2**20


# ---------------------------------------------------------------- networks
def test_actor_samples_inside_the_box_with_finite_log_prob():
    actor = Actor(5, 2, 32, low=[-0.2, -1.0], high=[0.2, 3.0])
    a, logp = actor.sample(torch.randn(64, 5) * 10)
    assert a.shape == (64, 2) and logp.shape == (64,)
    assert torch.all(a[:, 0].abs() <= 0.2) and torch.all((a[:, 1] >= -1) & (a[:, 1] <= 3))
    assert torch.isfinite(logp).all()
    m = actor.mean_action(torch.randn(3, 5))
    assert m.shape == (3, 2)


def test_encoder_reads_a_history_into_a_latent():
    enc = Encoder(interaction_dim=7, latent_dim=10, hidden=16)
    z = enc(torch.randn(4, 3, 7))
    assert z.shape == (4, 10)
    # The GRU is order-sensitive: the history is a sequence, not a set.
    h = torch.randn(1, 3, 7)
    assert not torch.allclose(enc(h), enc(h.flip(1)))


def test_a_step_embedding_is_the_mean_of_one_network_over_the_interactions_steps():
    h, obs_dim, act_dim = 4, 3, 2
    embed = StepEmbedding(h, obs_dim, act_dim, hidden=8)
    states, actions, rewards = torch.randn(5, h, obs_dim), torch.randn(5, h, act_dim), torch.randn(5, h)
    x = torch.cat([states.flatten(1), actions.flatten(1), rewards], dim=-1)  # the buffer's feature layout
    by_hand = torch.stack([torch.relu(embed.step(torch.cat([states[:, t], actions[:, t], rewards[:, t, None],
                                                             torch.full((5, 1), t / h)], dim=-1)))
                           for t in range(h)]).mean(0)
    torch.testing.assert_close(embed(x), torch.relu(embed.out(by_hand)))
    assert embed(x.view(5, 1, -1)).shape == (5, 1, 8)  # any leading shape
    # Step t's reward counts only at step t: moving it to another step changes the embedding.
    moved = rewards.clone()
    moved[:, [0, 1]] = moved[:, [1, 0]]
    assert not torch.allclose(embed(x), embed(torch.cat([states.flatten(1), actions.flatten(1), moved], dim=-1)))
    encoder = Encoder(h * (obs_dim + act_dim + 1), latent_dim=6, hidden=8, steps=(h, obs_dim, act_dim))
    z, z_next = encoder.pair(x.view(1, 5, -1))
    assert z.shape == z_next.shape == (1, 6)
    torch.testing.assert_close(z, encoder(x.view(1, 5, -1)[:, :-1]))


def test_the_default_recipe_learns_the_latent_step_by_step_only_where_an_interaction_has_steps():
    circle, tower = Agent("circle", "rili"), Agent("tower", "rili")
    assert circle.config.encoder_per_step and circle.config.per_step_decoder and circle.config.refine_latent
    assert isinstance(circle.encoder.embed, StepEmbedding) and circle.decoder.per_step
    assert circle.refines and circle.encoder.refine is not None  # z_t refined from the interaction's steps so far
    # Tower's interaction is one step, and its builders keep their rule: z is a belief over partner types, from a
    # decoder of the whole interaction (one step); nothing to refine.
    assert tower.horizon == 1 and tower.config.encoder_per_step and tower.config.refine_latent
    assert isinstance(tower.encoder, TypeBelief) and tower.types == 8 and not tower.decoder.per_step
    assert not tower.refines and tower.encoder.refine is None
    gru = Agent("tower", "rili", latent_types=0)  # without the types: the GRU of the whole interaction
    assert not isinstance(gru.encoder.embed, StepEmbedding) and not gru.decoder.per_step and gru.encoder.refine is None
    assert not circle.types and not Agent("driving", "rili").types  # their partners' strategies move
    paper = Agent("circle", "rili", recipe="paper")
    assert not isinstance(paper.encoder.embed, StepEmbedding) and paper.encoder.refine is None
    # Driving's decoder also predicts the partner car's two entries of each next state; Circle shows no partner.
    assert Agent("driving", "rili").decoder.predicted == 2 and circle.decoder.predicted == 0 == tower.decoder.predicted
    assert Agent("driving", "rili", recipe="paper").decoder.predicted == 0


def test_decoder_given_the_true_strategy_fits_the_rewards():
    """If z carries the partner's location, D(xi, z) can reconstruct Circle's rewards."""
    env = rili.make("circle", switch_prob=0.0)
    rng = np.random.default_rng(0)
    trajs, strategies, rewards = [], [], []
    for i in range(300):
        env.reset(seed=i)
        info_strategy = env.strategy_vector(env.strategy)
        s, a, r = [], [], []
        for _ in range(env.horizon):
            action = rng.uniform(-0.2, 0.2, size=2)
            obs, rew, *_ = env.step(action)
            s.append(obs), a.append(action), r.append(rew)
        trajs.append(np.concatenate([np.ravel(s), np.ravel(a)]))
        strategies.append(info_strategy)
        rewards.append(np.array(r) * 0.01)
    x, z, y = (torch.tensor(np.array(v), dtype=torch.float32) for v in (trajs, strategies, rewards))
    torch.manual_seed(0)
    dec = Decoder(x.shape[1], 2, env.horizon, hidden=64)
    opt = torch.optim.Adam(dec.parameters(), lr=1e-2)
    for _ in range(400):
        loss = torch.nn.functional.mse_loss(dec(x, z), y)
        opt.zero_grad(), loss.backward(), opt.step()
    blind = Decoder(x.shape[1], 2, env.horizon, hidden=64)  # same data, but the strategy hidden
    opt = torch.optim.Adam(blind.parameters(), lr=1e-2)
    for _ in range(400):
        blind_loss = torch.nn.functional.mse_loss(blind(x, torch.zeros_like(z)), y)
        opt.zero_grad(), blind_loss.backward(), opt.step()
    assert loss.item() < 0.15 * y.var().item()
    assert loss.item() < 0.3 * blind_loss.item()


# --------------------------------------------------------------- configs
def test_every_algorithm_is_a_configuration_of_one_agent():
    assert set(ALGORITHMS) == {"sac", "oracle", "lili", "sili", "rili"}
    assert make_config("sac").latent == "none"
    assert make_config("oracle").latent == "oracle"
    assert make_config("lili").history == 1 and make_config("lili").stability_weight == 0
    assert make_config("sili").history == 1 and make_config("sili").stability_weight > 0
    assert make_config("rili").history == 4 and make_config("rili").latent_dim == 10


@pytest.mark.parametrize("bad, match", [
    ({"gamma": 1.5}, "gamma"), ({"batch_size": 0}, "batch_size"), ({"history": 0}, "history"),
    ({"latent": "psychic"}, "latent must be one of"), ({"bogus": 1}, "unknown agent parameter"),
    ({"device": "tpu"}, "device"),
])
def test_impossible_config_values_are_refused(bad, match):
    with pytest.raises(ValueError, match=match):
        make_config("rili", **bad)


def test_unknown_algorithm_and_environment():
    with pytest.raises(ValueError, match="unknown algorithm 'dqn'.*rili"):
        Agent("circle", "dqn")
    with pytest.raises(ValueError, match="unknown environment"):
        Agent("chess", "rili")


def test_cuda_without_a_gpu_is_a_clear_error():
    if torch.cuda.is_available():
        pytest.skip("a GPU is present")
    with pytest.raises(ValueError, match="CUDA"):
        Agent("circle", "rili", device="cuda")


# ------------------------------------------------------- the update itself
@pytest.mark.parametrize("algorithm", list(ALGORITHMS))
def test_every_algorithm_learns_a_few_interactions(algorithm):
    agent = Agent("circle", algorithm, seed=0, **TINY)
    before = [p.detach().clone() for p in agent.actor.parameters()]
    rows = []
    agent.learn(8, progress=False, callback=lambda a, row: rows.append(row))
    assert agent.updates_done == (8 - TINY["warmup"]) * agent.horizon
    assert any(not torch.equal(b, p) for b, p in zip(before, agent.actor.parameters()))
    assert "critic_loss" in rows[-1] and np.isfinite(rows[-1]["critic_loss"])
    assert ("decoder_loss" in rows[-1]) == (agent.config.latent == "learned")


@pytest.mark.parametrize("algorithm", ["sac", "oracle"])
def test_an_agent_without_a_learned_latent_trains_the_same_whatever_its_latent_widths(algorithm):
    """SAC and the Oracle build no encoder or decoder, so their widths cannot change what they learn: an
    experiment may keep their runs when only those widths change."""
    def trained(width: int) -> Agent:
        agent = Agent("circle", algorithm, seed=0, **{**TINY, "encoder_hidden": width, "decoder_hidden": width})
        agent.learn(8, progress=False)
        return agent

    narrow, wide = trained(8), trained(24)
    assert narrow.encoder is None and narrow.decoder is None and narrow.updates_done > 0
    for a, b in ((narrow.actor, wide.actor), (narrow.critic, wide.critic)):
        assert all(torch.equal(p, q) for p, q in zip(a.parameters(), b.parameters()))


def test_critic_target_crosses_the_interaction_boundary_with_the_next_latent():
    """Eq. 2's discount runs across interactions: after the last step the critic bootstraps
    into s_0 of interaction n + 1 with z^{n+1}."""
    agent = Agent("circle", "oracle", seed=0, recipe="paper", **TINY)  # one-step targets, no reward feedback
    agent.learn(6, progress=False)
    seen = {}
    sample = agent.buffer.sample

    def capture_sample(*args, **kwargs):
        seen["w"] = sample(*args, **kwargs)
        return seen["w"]

    agent.buffer.sample = capture_sample
    def capture_input(module, args):
        seen.setdefault("x_next", args[0].clone())

    hook = agent.critic_target.register_forward_pre_hook(capture_input)
    agent.update()
    hook.remove()
    w, x_next = seen["w"], seen["x_next"]
    b, h, d = w.obs.shape[0], agent.horizon, agent.obs_dim
    x_next = x_next.reshape(b, h, -1)
    # Inside the interaction: s_{t+1}, time (t+1)/H, the same latent z^n.
    torch.testing.assert_close(x_next[:, :-1, :d], w.next_obs[:, :-1])
    torch.testing.assert_close(x_next[:, :-1, d], torch.arange(1, h).float().expand(b, h - 1) / h)
    torch.testing.assert_close(x_next[:, :-1, d + 1:], w.strategy.unsqueeze(1).expand(b, h - 1, 2))
    # Across the boundary: s_0 of n + 1, time 0, the latent of n + 1.
    torch.testing.assert_close(x_next[:, -1, :d], w.next_first_obs)
    assert torch.all(x_next[:, -1, d] == 0)
    torch.testing.assert_close(x_next[:, -1, d + 1:], w.next_strategy)


# ------------------------------------------------------------ checkpoints
def test_checkpoint_round_trip_reproduces_the_same_actions(tmp_path):
    agent = Agent("circle", "rili", seed=1, **TINY)
    agent.learn(10, progress=False)
    agent.save(tmp_path / "ck.pt")
    loaded = Agent.load(tmp_path / "ck.pt")
    assert loaded.interactions_done == 10 and loaded.buffer.total == 10
    for a, b in zip(agent.actor.parameters(), loaded.actor.parameters()):
        assert torch.equal(a, b)
    r1 = agent.evaluate(interactions=4)
    r2 = loaded.evaluate(interactions=4)
    assert r1 == r2


def test_a_killed_run_resumes_and_ends_where_an_uninterrupted_run_would(tmp_path):
    straight = Agent("circle", "rili", seed=3, **TINY)
    straight.learn(20, progress=False)

    class Killed(Exception):
        pass

    def kill_at_13(agent, row):
        if row["interaction"] == 13:
            raise Killed

    run = tmp_path / "run"
    killed = Agent("circle", "rili", seed=3, **TINY)
    with pytest.raises(Killed):
        killed.learn(20, progress=False, log_dir=run, checkpoint_every=5, callback=kill_at_13)
    resumed = Agent.load(run / "checkpoint.pt")
    assert resumed.interactions_done == 10  # the last checkpoint before the kill
    resumed.learn(10, progress=False, log_dir=run, checkpoint_every=5)
    for a, b in zip(straight.modules().values(), resumed.modules().values()):
        for (ka, va), (kb, vb) in zip(a.state_dict().items(), b.state_dict().items()):
            if isinstance(va, torch.Tensor):
                torch.testing.assert_close(va, vb, rtol=0, atol=0, msg=f"{ka} differs")
    assert torch.equal(straight.buffer.rewards[:20], resumed.buffer.rewards[:20])
    rows = (run / "progress.csv").read_text().strip().splitlines()
    assert [int(r.split(",")[0]) for r in rows[1:]] == list(range(1, 21))  # nothing lost, nothing twice


def test_a_log_left_empty_by_a_killed_run_is_started_again(tmp_path):
    """A run killed before its log's first flush leaves an empty progress.csv (the header still buffered):
    resuming writes the header and the rows from the checkpoint on."""
    from rili.logs import COLUMNS, RunLog

    (tmp_path / "progress.csv").write_text("")
    log = RunLog(tmp_path, resume_at=0, tensorboard=False)
    log.write({"interaction": 1, "partner": "dynamics1", "cost": 5.0, "seconds": 0.1})
    log.close()
    rows = (tmp_path / "progress.csv").read_text().splitlines()
    assert rows[0] == ",".join(COLUMNS) and rows[1].startswith("1,dynamics1,5.0,0.1")
    assert len(rows) == 2
    # a new log has its header on disk before any row is flushed, so a run killed that early leaves a readable log
    fresh = RunLog(tmp_path / "fresh", tensorboard=False)
    assert (tmp_path / "fresh" / "progress.csv").read_text().strip() == ",".join(COLUMNS)
    fresh.close()


def _same_weights(a, b) -> bool:
    return all(torch.equal(x, y) for m, n in zip(a.modules().values(), b.modules().values())
               for x, y in zip(m.state_dict().values(), n.state_dict().values()) if isinstance(x, torch.Tensor))


def test_learn_is_the_public_cycle_in_a_loop():
    """reset, next_latent, run_interaction (acting through act), observe: exactly what learn does."""
    looped = Agent("circle", "rili", seed=4, **TINY)
    rows = []
    looped.learn(8, progress=False, callback=lambda _agent, row: rows.append(row))
    by_hand = Agent("circle", "rili", seed=4, **TINY)
    all_losses = []
    for _ in range(8):
        obs, info = by_hand.reset()
        record = by_hand.run_interaction(by_hand.env, obs, info, by_hand.next_latent(info))
        assert isinstance(record, InteractionRecord) and record.partner == info["partner"]
        assert record.cost == -record.rewards.sum() and record.next_obs.shape == (by_hand.horizon, by_hand.obs_dim)
        all_losses.append(by_hand.observe(record))
    assert _same_weights(looped, by_hand)
    assert torch.equal(looped.buffer.rewards[:8], by_hand.buffer.rewards[:8])
    assert by_hand.interactions_done == 8 and by_hand.updates_done == looped.updates_done > 0
    # observe returns the mean of each loss over the updates it took (none during warmup).
    assert all_losses[:TINY["warmup"]] == [{}] * TINY["warmup"]
    for row, losses in zip(rows, all_losses):
        assert {k: row[k] for k in losses} == losses
    assert {"critic_loss", "actor_loss", "alpha", "decoder_loss"} <= set(all_losses[-1])


def test_act_is_the_one_way_to_act():
    agent = Agent("circle", "rili", seed=0, **TINY)
    obs, info = agent.reset()
    z = agent.next_latent(info)
    assert agent.training_policy() == "random"  # warmup
    a = agent.act(obs, 0, z)
    assert agent.env.action_space.contains(a.astype(np.float32))
    np.testing.assert_array_equal(agent.act(obs, 0, z, "mean"), agent.predict(obs, 0, z, deterministic=True))
    with pytest.raises(ValueError, match="sample, mean, random"):
        agent.act(obs, 0, z, "greedy")
    agent.interactions_done = TINY["warmup"]
    assert agent.training_policy() == "sample"


def test_random_interactions_are_drawn_per_interaction_after_warmup():
    """``random_interactions``: after warmup a share of the training interactions is played with uniform
    actions, each decided as it starts; 0 (the paper's) draws nothing from the agent's random stream."""
    def policies(p, n=400):
        agent = Agent("tower", "oracle", seed=0, random_interactions=p, **TINY)
        seen = []
        for _ in range(n):
            obs, info = agent.reset()
            seen.append(agent.training_policy())
            record = agent.run_interaction(agent.env, obs, info, agent.next_latent(info))
            agent.interactions_done += 1  # counted as store() would, without the updates
            if seen[-1] == "random":  # every action of a random interaction is uniform, not the policy's
                assert not np.allclose(record.actions, agent.predict(obs, 0, agent.next_latent(info)))
        return seen

    seen = policies(0.25)
    assert seen[:TINY["warmup"]] == ["random"] * TINY["warmup"]
    share = seen[TINY["warmup"]:].count("random") / len(seen[TINY["warmup"]:])
    assert 0.18 < share < 0.32
    never = policies(0.0, n=50)
    assert never[TINY["warmup"]:] == ["sample"] * (50 - TINY["warmup"])
    # nothing drawn for it with 0 (the paper's): a reset after warmup leaves the agent's random stream as it was
    for p, draws in ((0.0, False), (0.25, True)):
        agent = Agent("tower", "oracle", seed=0, random_interactions=p, **TINY)
        agent.interactions_done = TINY["warmup"]
        before = agent.rng.bit_generator.state
        agent.reset()
        assert (agent.rng.bit_generator.state != before) == draws
    with pytest.raises(ValueError, match="random_interactions must lie in"):
        make_config("rili", random_interactions=1.5)


def test_action_values_are_the_smaller_of_the_twin_critics_values():
    """``action_values`` (benchmarks/tower_failures.py ranks orders by it): each action's value by the twin critics
    at the policy's input, the smaller of the two."""
    target = torch.tensor([0.9, 0.1, 0.6, 0.3])

    class Prefers(torch.nn.Module):  # twin critics that value an action by its closeness to `target`
        def forward(self, x, a, grad_weights=True):
            return -(a - target).square().sum(-1).expand(2, -1) - torch.tensor([[0.0], [1.0]])

    agent = Agent("tower", "oracle", seed=0, **TINY)
    obs, info = agent.reset()
    z = agent.next_latent(info)
    x = agent._policy_input(torch.as_tensor(obs, dtype=torch.float32), 0, z, 0.0)
    np.testing.assert_allclose(agent.predict(obs, 0, z), agent.actor.mean_action(x)[0].detach().numpy(), rtol=1e-6)
    agent.critic = Prefers()
    options = torch.rand(16, 4)
    values = agent.action_values(obs, 0, z, options)  # the smaller of the twins' values: Prefers' second, -1
    np.testing.assert_allclose(values.numpy(), -(options - target).square().sum(-1).numpy() - 1.0, rtol=1e-6)


def test_begin_starts_a_new_stream_with_its_own_seed():
    """A new partner or person: the same seed gives the same stream, another seed another one."""
    base = Agent("circle", "rili", seed=0, **TINY)
    base.learn(6, progress=False)

    def session(seed):
        agent = copy.deepcopy(base)
        env = agent.make_env(partner="new", switch_prob=0.0)
        agent.begin(env, seed)
        assert agent.buffer.recent_history(agent.config.history).abs().sum() == 0  # no history leaks in
        agent.learn(5, progress=False)
        assert agent.env is env and agent.buffer.partner_names[-1] == "new"
        return agent.buffer.actions[6:11].clone()

    assert torch.equal(session(7), session(7))
    assert not torch.equal(session(7), session(8))
    # And begin's stream survives a checkpoint: the seed it was begun with is saved.
    agent = copy.deepcopy(base)
    agent.begin(seed=9)
    restored = Agent("circle", "rili", seed=0, **TINY)
    restored.load_state_dict(copy.deepcopy(agent.state_dict()))
    assert restored.reset()[1]["strategy"].tolist() == agent.reset()[1]["strategy"].tolist()


def test_corrupt_missing_and_foreign_checkpoints(tmp_path):
    with pytest.raises(FileNotFoundError, match="no checkpoint"):
        Agent.load(tmp_path / "nothing.pt")
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint at all")
    with pytest.raises(ValueError, match="not a readable rili checkpoint"):
        Agent.load(bad)
    agent = Agent("circle", "sac", seed=0, **TINY)
    agent.save(tmp_path / "sac.pt")
    truncated = tmp_path / "truncated.pt"
    truncated.write_bytes((tmp_path / "sac.pt").read_bytes()[:500])
    with pytest.raises(ValueError, match="not a readable"):
        Agent.load(truncated)
    other = Agent("driving", "sac", seed=0, **TINY)
    with pytest.raises(ValueError, match="checkpoint is for"):
        other.load_state_dict(torch.load(tmp_path / "sac.pt", weights_only=False))
    rili_agent = Agent("circle", "rili", seed=0, **TINY)
    with pytest.raises(ValueError, match="another algorithm"):
        rili_agent.load_state_dict(torch.load(tmp_path / "sac.pt", weights_only=False))


def test_user_defined_partner_trains_and_saves(tmp_path):
    def half_turn(angle, interaction, rng):
        return angle + np.pi

    agent = Agent("circle", "lili", seed=0, env_kwargs={"partners": {"mine": half_turn}}, **TINY)
    agent.learn(5, progress=False)
    agent.save(tmp_path / "ck.pt")
    loaded = Agent.load(tmp_path / "ck.pt", partners={"mine": half_turn})
    assert list(loaded.evaluate(interactions=2)) == ["mine"]


def test_files_written_atomically_get_the_usual_mode(tmp_path):
    import os
    import stat

    from rili.io import atomic_write_text

    path = atomic_write_text(tmp_path / "result.csv", "a,b\n")
    mask = os.umask(0)
    os.umask(mask)
    assert stat.S_IMODE(os.stat(path).st_mode) == 0o666 & ~mask
    assert path.read_text() == "a,b\n" and not list(tmp_path.glob(".*.tmp"))


def test_a_rollout_returns_the_actions_it_played():
    """``rollout`` returns, per interaction, the (H, act) actions played with its costs (what
    benchmarks/tower_failures.py reads): replaying them open loop from the same seed gives the same costs."""
    agent = Agent("circle", "rili", seed=0, **TINY)
    result = agent.rollout(agent.make_env("dynamics1"), 3, seed=7)
    assert [a.shape for a in result["actions"]] == [(agent.horizon, agent.act_dim)] * 3
    env, replayed = agent.make_env("dynamics1"), []
    obs, info = env.reset(seed=7)
    for i, actions in enumerate(result["actions"]):
        if i:
            obs, info = env.reset()
        replayed.append(agent.run_interaction(env, obs, info, None, lambda o, t, a=actions: a[t]).cost)
    np.testing.assert_allclose(replayed, result["costs"])


@pytest.mark.slow
def test_the_tower_failures_benchmark_reports_every_builder(tmp_path):
    """benchmarks/tower_failures.py on a briefly trained Tower agent: the buffer, the evaluation and the orders'
    ranks, a line for every trained builder in each."""
    import subprocess
    import sys
    from pathlib import Path

    agent = Agent("tower", "rili", seed=0, latent_types=4, **TINY).learn(12, progress=False)
    agent.save(tmp_path / "tower.pt")
    script = Path(__file__).resolve().parents[1] / "benchmarks" / "tower_failures.py"
    out = subprocess.run([sys.executable, str(script), str(tmp_path / "tower.pt"), "--orders"],
                         check=True, capture_output=True, text=True, timeout=600).stdout
    for builder in agent.env.default_partners:
        lines = [line for line in out.splitlines() if line.startswith(builder)]
        assert len(lines) == 2 + (builder in agent.buffer.partner_names), out  # the buffer's (if met), evaluation's
        assert "cost" in lines[-2] and "ranks" in lines[-1] and "by the critics" in lines[-1]  # and the orders'
