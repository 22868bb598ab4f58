"""The fast update learns exactly what the plain one does.

``Agent.update`` runs both critics as one batched ensemble, fused Adam, a shared backward pass
for the actor and the temperature and a simplified log-probability. :meth:`Reference.update`
below is the same update written plainly from the paper's equations, and it must produce the
same losses and weights, step for step, from the same seed.

What the reference writes itself, and so what these tests check in ``Agent.update``: the critics as two
separate ``nn.Linear`` MLPs (from the ensemble's weights), ``F.mse_loss`` per critic, textbook Adam
(``foreach=False, fused=False``), one backward pass per loss, the tanh-squashed Gaussian's log-probability,
the per-step inputs x_t (state, t / H, z_t, the reward feedback) and the crossing into the next interaction,
the n-step targets step by step, SILI's stability term, Equation 1's loss (the refined z_t and the step
drawn for it, the partner-prediction and latent-dynamics terms), the Polyak updates and the order of it all.

What it takes from the agent's own code instead, and so what these tests do NOT check (a bug there is on
both sides): the replay buffer's sampling and window layout (``agent.buffer.sample``) and its
``interaction_features``; the encoder's embedding, head and refinement network U (only their composition
around torch's ``nn.GRU`` is written here; ``test_encoder_is_torchs_gru_and_pair_is_two_histories`` checks
that composition against ``Encoder.forward`` and ``pair``); the decoder's forward pass (``decoder.predict``,
``decoder.dynamics``); the actor's trunk, ``scale`` and ``center``. Those have tests of their own
(tests/test_agents.py: windows, the ring buffer, the actor, the encoder, the decoder).
"""

import copy
import math

import pytest
import torch
import torch.nn.functional as F
from torch import nn

from rili.agents import Agent
from rili.agents.networks import LOG_STD_MAX, LOG_STD_MIN

SMALL = dict(hidden=64, encoder_hidden=32, decoder_hidden=16, batch_size=16, warmup=6, buffer_size=200)


class Reference:
    """A plain copy of an agent's learner: the same weights, optimisers and random streams."""

    def __init__(self, agent: Agent) -> None:
        cfg = agent.config
        self.agent, self.cfg = agent, cfg
        # per step: gamma, or the H-th root of the discount per interaction
        self.gamma = cfg.gamma if cfg.interaction_discount is None else cfg.interaction_discount ** (1 / agent.horizon)
        self.actor = copy.deepcopy(agent.actor)
        self.q = [self._mlp(agent.critic, e) for e in range(2)]
        self.q_target = [self._mlp(agent.critic_target, e) for e in range(2)]
        self.encoder = copy.deepcopy(agent.encoder)
        self.decoder = copy.deepcopy(agent.decoder)
        self.log_alpha = agent.log_alpha.detach().clone().requires_grad_(True)
        adam = dict(foreach=False, fused=False)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=cfg.lr, **adam)
        self.critic_opt = torch.optim.Adam([p for q in self.q for p in q.parameters()], lr=cfg.lr, **adam)
        self.alpha_opt = torch.optim.Adam([self.log_alpha], lr=cfg.lr, **adam)
        if self.encoder is not None:
            self.latent_opt = torch.optim.Adam([*self.encoder.parameters(), *self.decoder.parameters()],
                                               lr=cfg.latent_lr, **adam)
        self.rng = copy.deepcopy(agent.rng)
        self.torch_rng = torch.Generator().manual_seed(0)
        self.torch_rng.set_state(agent.torch_rng.get_state())

    @staticmethod
    def _mlp(critic, e: int) -> nn.Sequential:
        """Member e of the ensemble as an ordinary Linear-ReLU MLP."""
        layers = []
        for i, (w, b) in enumerate(zip(critic.weights, critic.biases)):
            linear = nn.Linear(w.shape[1], w.shape[2])
            with torch.no_grad():
                linear.weight.copy_(w[e].t())
                linear.bias.copy_(b[e, 0])
            norm = [nn.LayerNorm(w.shape[2], elementwise_affine=False)] if critic.layer_norm and i < 2 else []
            layers += [linear, *norm, nn.ReLU()] if i < 2 else [linear]
        return nn.Sequential(*layers)

    def encode(self, history):
        """The encoder as the paper's GRU: torch's own nn.GRU over the embedded interactions."""
        _, last = self.encoder.gru(self.encoder.embed(history))
        return self.encoder.head(last[-1])

    def refine(self, z, w):
        """refine_latent, one step at a time: z_0 = z, z_t = z + U(z, the first t steps, t / H)."""
        b, h = z.shape[0], self.agent.horizon
        zs = [z]
        for t in range(1, h):
            seen = [x.clone() for x in (w.next_obs, w.actions, w.rewards)]
            for x in seen:
                x[:, t:] = 0  # steps t .. H - 1 have not happened yet
            if not self.cfg.decoder_sees_partner:  # nor the partner's state entries
                seen[0][:, :, list(self.agent.env.partner_obs)] = 0
            prefix = self.agent.buffer.interaction_features(*seen)
            zs.append(z + self.encoder.refine(torch.cat([z, prefix, torch.full((b, 1), t / h)], dim=-1)))
        return torch.stack(zs, 1)

    def step_errors(self, trajectory, z, rewards, next_obs):
        """The decoder's squared error at each step: its reward's, plus (partner_prediction_weight) the weighted
        mean of its errors on the partner's entries of the next state."""
        predicted_rewards, predicted_partner = self.decoder.predict(trajectory, z)
        errors = (predicted_rewards - rewards) ** 2
        if self.decoder.predicted:
            box, entries = self.agent.env.observation_space, list(self.agent.env.partner_obs)
            low, high = (torch.as_tensor(x[entries]) for x in (box.low, box.high))
            partner = (next_obs[..., entries] - (high + low) / 2) / ((high - low) / 2)  # scaled to [-1, 1]
            errors = errors + self.cfg.partner_prediction_weight * ((predicted_partner - partner) ** 2).mean(-1)
        return errors

    def sample(self, x):
        mean, log_std = self.actor.trunk(x).chunk(2, dim=-1)  # the plain MLP, nn.Linear layers
        log_std = log_std.clamp(LOG_STD_MIN, LOG_STD_MAX)
        std = log_std.exp()
        u = mean + std * torch.randn(mean.shape, generator=self.torch_rng)
        scale, center = self.actor.scale, self.actor.center
        log_prob = (-0.5 * ((u - mean) / std) ** 2 - log_std - 0.5 * math.log(2 * math.pi)
                    - 2 * (math.log(2) - u - F.softplus(-2 * u))  # log(1 - tanh(u)^2), stably
                    ).sum(-1) - torch.log(scale).sum()
        return torch.tanh(u) * scale + center, log_prob

    def update(self) -> dict[str, float]:
        cfg, agent, h = self.cfg, self.agent, self.agent.horizon
        w = agent.buffer.sample(cfg.batch_size, cfg.history, self.rng)
        b = cfg.batch_size
        rewards = w.rewards * agent.reward_scale
        out = {}
        if cfg.latent == "learned":  # Equation 1
            z = self.encode(w.history)
            z_next = self.encode(w.next_history)
            trajectory = torch.cat([w.next_obs.reshape(b, -1), w.actions.reshape(b, -1)], dim=-1)
            if agent.refines:  # z_t from the first t steps must predict the rewards of steps t .. H - 1
                z = self.refine(z, w)
                # each window scores z_0 and one refined z_t of a step drawn in 1 .. H - 1, weighted by H - 1
                drawn = torch.randint(1, h, (b,), generator=self.torch_rng)
                loss = self.step_errors(trajectory, z[:, 0], rewards, w.next_obs).sum()
                for i, t in enumerate(drawn.tolist()):
                    error = self.step_errors(trajectory[i:i + 1], z[i:i + 1, t], rewards[i:i + 1], w.next_obs[i:i + 1])
                    loss = loss + (h - 1) * error[:, t:].sum()
                loss = loss / (b * h * (h + 1) / 2)
            else:
                loss = self.step_errors(trajectory, z, rewards, w.next_obs).mean()
            if cfg.latent_dynamics_weight > 0:  # z^n and interaction n predict z^{n+1}, error over its batch variance
                z_n = z[:, 0] if z.dim() == 3 else z
                target = z_next.detach()  # a target: no gradient into the encoder through z^{n+1}
                predicted = self.decoder.dynamics(torch.cat([z_n, w.window[:, -1]], dim=-1))
                error = ((predicted - target) ** 2).sum(-1).mean() / max(target.var(0).sum().item(), 0.1)
                loss = loss + cfg.latent_dynamics_weight * error
            self.latent_opt.zero_grad()
            loss.backward()
            self.latent_opt.step()
            out["decoder_loss"] = loss.item()
            z, z_next = z.detach(), z_next.detach()
        elif cfg.latent == "oracle":
            z, z_next = w.strategy, w.next_strategy
        else:
            z = z_next = torch.zeros(b, 0)
        zs = z if z.dim() == 3 else z.unsqueeze(1).expand(b, h, z.shape[-1])  # z_t of every step
        if cfg.stability_weight > 0:
            rewards = rewards.clone()
            rewards[:, -1] -= cfg.stability_weight * ((z_next - zs[:, 0]) ** 2).sum(-1)

        # Equation 2, one transition at a time would read: x_t = (s_t, t/H, z), and after the
        # last step of interaction n the next input is (s_0 of n + 1, 0, z of n + 1).
        # With reward feedback x_t also holds r_{t-1} (0 at t = 0, and at the next interaction's start).
        seen = w.rewards * agent.reward_scale
        x, x_next = [], []
        for t in range(h):
            fb = [seen[:, t - 1:t] if t else torch.zeros(b, 1)] if cfg.reward_feedback else []
            x.append(torch.cat([w.obs[:, t], torch.full((b, 1), t / h), zs[:, t], *fb], dim=-1))
            if t < h - 1:
                fb = [seen[:, t:t + 1]] if cfg.reward_feedback else []
                x_next.append(torch.cat([w.next_obs[:, t], torch.full((b, 1), (t + 1) / h), zs[:, t + 1], *fb],
                                        dim=-1))
            else:
                fb = [torch.zeros(b, 1)] if cfg.reward_feedback else []
                x_next.append(torch.cat([w.next_first_obs, torch.zeros(b, 1), z_next, *fb], dim=-1))
        x, x_next = torch.stack(x, 1).reshape(b * h, -1), torch.stack(x_next, 1).reshape(b * h, -1)
        a = w.actions.reshape(b * h, -1)
        alpha = self.log_alpha.exp().detach()

        with torch.no_grad():
            a_next, logp_next = self.sample(x_next)
            xa_next = torch.cat([x_next, a_next], -1)
            q_next = torch.min(self.q_target[0](xa_next), self.q_target[1](xa_next)).squeeze(-1)
            target = rewards.reshape(-1) + self.gamma * (q_next - alpha * logp_next)
        xa = torch.cat([x, a], -1)
        critic_loss = sum(F.mse_loss(q(xa).squeeze(-1), target) for q in self.q)
        self.critic_opt.zero_grad()
        critic_loss.backward()
        self.critic_opt.step()

        a_new, logp = self.sample(x)
        xa_new = torch.cat([x, a_new], -1)
        q_new = torch.min(self.q[0](xa_new), self.q[1](xa_new)).squeeze(-1)
        actor_loss = (alpha * logp - q_new).mean()
        self.actor_opt.zero_grad()
        actor_loss.backward()  # also fills the critics' .grad, which the next critic step clears
        self.actor_opt.step()
        if cfg.autotune_alpha:
            alpha_loss = -(self.log_alpha * (logp.detach() + agent.target_entropy)).mean()
            self.alpha_opt.zero_grad()
            alpha_loss.backward()
            self.alpha_opt.step()

        with torch.no_grad():
            for q, q_target in zip(self.q, self.q_target):
                for p, p_target in zip(q.parameters(), q_target.parameters()):
                    p_target.mul_(1 - cfg.tau).add_(cfg.tau * p)
        out.update(critic_loss=critic_loss.item(), actor_loss=actor_loss.item(), alpha=alpha.item())
        return out

    def assert_same_weights(self, atol: float) -> None:
        agent = self.agent
        for ours, theirs in zip(agent.actor.parameters(), self.actor.parameters()):
            torch.testing.assert_close(ours, theirs, rtol=0, atol=atol)
        for critic, qs in ((agent.critic, self.q), (agent.critic_target, self.q_target)):
            for e, q in enumerate(qs):
                torch.testing.assert_close(self._mlp(critic, e).state_dict(), q.state_dict(), rtol=0, atol=atol)
        torch.testing.assert_close(agent.log_alpha, self.log_alpha, rtol=0, atol=atol)
        if self.encoder is not None:
            for ours, theirs in zip([*agent.encoder.parameters(), *agent.decoder.parameters()],
                                    [*self.encoder.parameters(), *self.decoder.parameters()]):
                torch.testing.assert_close(ours, theirs, rtol=0, atol=atol)


VARIANTS = {"paper": dict(recipe="paper"), "default": dict(recipe="default"),
            "every-option": dict(recipe="paper", reward_feedback=True, critic_layer_norm=True,
                                 per_step_decoder=True, encoder_per_step=True, entropy_target="normalized",
                                 interaction_discount=0.5),
            "unrefined": dict(recipe="default", refine_latent=False)}


# Every algorithm and variant on Circle (a latent unrefined concerns RILI alone); and Driving, whose state shows the
# partner car (under default hidden from the decoder and from the refinement, and predicted by the decoder).
CASES = [("circle", algorithm, variant) for variant in ("paper", "default", "every-option")
         for algorithm in ("rili", "sac", "oracle", "sili")]
CASES += [("circle", "rili", "unrefined"), ("driving", "rili", "default")]


@pytest.mark.parametrize("env,algorithm,variant", CASES)
def test_fast_update_matches_the_plain_reference(env, algorithm, variant):
    agent = Agent(env, algorithm, seed=3, **VARIANTS[variant], **SMALL)
    agent.learn(SMALL["warmup"], progress=False)  # a buffer of random interactions; no update yet
    reference = Reference(agent)
    reference.assert_same_weights(atol=0)
    for step in range(8):
        ours = {k: float(v) for k, v in agent.update().items()}
        theirs = reference.update()
        assert ours.keys() == theirs.keys()
        for key in ours:
            assert ours[key] == pytest.approx(theirs[key], rel=1e-4, abs=1e-6), (step, key)
    # Adam turns float noise in a near-zero gradient into a step of up to lr: LayerNorm's
    # gradients (every-option) have more of those, hence a looser bound there.
    reference.assert_same_weights(atol=1e-4 if agent.config.critic_layer_norm else 1e-5)


def test_ensemble_critic_is_two_ordinary_mlps():
    agent = Agent("circle", "sac", seed=0, recipe="paper", **SMALL)
    x, a = torch.randn(7, agent.obs_dim + 1), torch.randn(7, agent.act_dim)
    q1, q2 = agent.critic(x, a)
    for e, q in enumerate((q1, q2)):
        torch.testing.assert_close(q, Reference._mlp(agent.critic, e)(torch.cat([x, a], -1)).squeeze(-1))


def test_encoder_is_torchs_gru_and_pair_is_two_histories():
    agent = Agent("circle", "rili", seed=0, **SMALL)
    agent.learn(SMALL["warmup"], progress=False)
    w = agent.buffer.sample(32, agent.config.history, agent.rng)
    reference = Reference(agent)
    torch.testing.assert_close(agent.encoder(w.history), reference.encode(w.history))
    z, z_next = agent.encoder.pair(w.window)
    torch.testing.assert_close(z, reference.encode(w.history))
    torch.testing.assert_close(z_next, reference.encode(w.next_history))
    assert z.requires_grad and not z_next.requires_grad


def test_cuda_without_a_gpu_is_a_clear_error(tmp_path):
    if torch.cuda.is_available():
        pytest.skip("a GPU is present")
    with pytest.raises(ValueError, match="CUDA"):
        Agent("circle", "rili", device="cuda")
    agent = Agent("circle", "rili", seed=0, **SMALL)
    path = agent.save(tmp_path / "checkpoint.pt")
    with pytest.raises(ValueError, match="CUDA"):
        Agent.load(path, device="cuda")
    from rili.cli import main

    assert main(["train", "circle", "rili", "--device", "cuda", "--interactions", "1", "--out",
                 str(tmp_path / "run"), "--no-progress"]) != 0
    assert not (tmp_path / "run" / "checkpoint.pt").exists()


cuda = pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")


@cuda
@pytest.mark.parametrize("algorithm", ["rili", "sac"])
def test_cuda_updates_match_the_cpus(algorithm):
    """The same updates on the same buffer give the same losses on a GPU, up to float noise
    (the policy's noise is drawn on the CPU on every device)."""
    cpu = Agent("circle", algorithm, seed=0, **SMALL)
    cpu.learn(SMALL["warmup"] + 1, progress=False)
    gpu = Agent("circle", algorithm, seed=0, device="cuda", **SMALL)
    state = cpu.state_dict()
    gpu.load_state_dict(state)
    for _ in range(8):
        ours, theirs = cpu.update(), gpu.update()
        for key in ours:
            torch.testing.assert_close(theirs[key].cpu(), ours[key], rtol=1e-3, atol=1e-4)


@cuda
def test_a_checkpoint_moves_between_cpu_and_cuda(tmp_path):
    agent = Agent("circle", "rili", seed=0, device="cuda", **SMALL)
    agent.learn(SMALL["warmup"] + 2, progress=False)
    on_cpu = Agent.load(agent.save(tmp_path / "gpu.pt"), device="cpu")
    on_cpu.learn(2, progress=False)
    back = Agent.load(on_cpu.save(tmp_path / "cpu.pt"), device="cuda")
    back.learn(2, progress=False)
    assert back.interactions_done == SMALL["warmup"] + 6


@pytest.mark.slow
def test_the_speed_benchmark_runs_and_reports_every_part(tmp_path):
    """benchmarks/update_speed.py at its smallest: every part measured, ratios that make sense."""
    import json
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parents[1] / "benchmarks" / "update_speed.py"
    out = tmp_path / "speed.json"
    subprocess.run([sys.executable, str(script), "--quick", "--no-memory", "--threads", "1", "--json", str(out)],
                   check=True, capture_output=True, text=True, timeout=600)
    result = json.loads(out.read_text())
    assert result["updates"]["matmul_gflops"] > 0
    for name in ("rili", "sac", "lili"):
        row = result["updates"]["algorithms"][name]
        assert row["gflop_per_update"] > 0.5  # paper sizes: about 1.1-1.3 GFLOP
        assert row["ratio_to_floor"] > 1.0 and row["matmuls_per_update"] > 10
    assert (result["updates"]["algorithms"]["rili"]["gflop_per_update"]
            > result["updates"]["algorithms"]["sac"]["gflop_per_update"])
    own = result["updates"]["algorithms"]["rili (default's sizes)"]  # what `rili train circle rili` runs: wider
    assert own["gflop_per_update"] > result["updates"]["algorithms"]["rili"]["gflop_per_update"]
    assert own["updates_per_interaction"] == 10 and own["ratio_to_floor"] > 1.0
    for env in ("circle", "driving", "robot", "tower"):
        assert result["loop"][env]["loop_over_updates"] >= 1.0


@pytest.mark.slow
def test_the_population_benchmark_runs_at_its_smallest(tmp_path):
    """update_speed.py --population at its smallest: a table per thread count with ratios that make sense."""
    import json
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parents[1] / "benchmarks" / "update_speed.py"
    out = tmp_path / "population.json"
    subprocess.run([sys.executable, str(script), "--quick", "--only-population", "--population", "1", "2",
                    "--population-threads", "1", "--no-memory", "--json", str(out)],
                   check=True, capture_output=True, text=True, timeout=600)
    result = json.loads(out.read_text())["population"]
    sizes = result["updates"]["threads"]["1"]["sizes"]
    assert set(sizes) == {"1", "2"}
    assert all(row["over_floor"] > 1.0 and row["ms_per_member"] > 0 for row in sizes.values())
    assert all(t["population_over_alone"] > 1.0 for t in result["training"])  # S members cost more than one
