"""The networks of the paper's Implementation paragraph.

- :class:`Encoder` E: a GRU over the last k interactions that predicts the latent strategy z.
- :class:`Decoder` D: an MLP (2 x 64) that reconstructs an interaction's H rewards from its
  states, actions and z.
- :class:`TypeBelief`: with the ``latent_types`` option, z is a belief over K partner types computed
  from a decoder of types instead of an encoder's output.
- :class:`Actor` pi(a | s, z) and :class:`TwinCritic` Q1, Q2 (s, z, a): SAC's MLPs (2 x 256).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import nn

LOG_STD_MIN, LOG_STD_MAX = -5.0, 2.0


def mlp(in_dim: int, hidden: int, out_dim: int, layers: int = 2) -> nn.Sequential:
    """``layers`` hidden layers of width ``hidden`` with ReLU, then a linear output."""
    modules: list[nn.Module] = []
    for i in range(layers):
        modules += [nn.Linear(in_dim if i == 0 else hidden, hidden), nn.ReLU()]
    modules.append(nn.Linear(hidden, out_dim))
    return nn.Sequential(*modules)


def narrow_input_mlp(net: nn.Sequential, x: torch.Tensor) -> torch.Tensor:
    """``net(x)`` for an :func:`mlp` that reads few inputs (a step's, the policy's), with its first layer
    computed as x @ W^T, W^T made contiguous: the weight gradient is then x^T g, (in, hidden), rather
    than g^T x, (hidden, in), a shape with a long reduction and a short side that MKL runs 1.3-4x slower
    (a step embedding's 2 500 x 6 inputs: 0.38 against 1.22 ms, forward and backward; docs/performance.md)."""
    first, *rest = net
    lead = x.shape[:-1]
    h = torch.addmm(first.bias, x.reshape(-1, x.shape[-1]), first.weight.t().contiguous())
    h = h.view(*lead, h.shape[-1])
    for layer in rest:
        h = layer(h)
    return h


class StepEmbedding(nn.Module):
    """An interaction's embedding as the mean over its H steps of one small MLP of each step,
    phi(s_{t+1}, a_t, r_t, t / H), then a linear layer and ReLU (the ``encoder_per_step`` option).

    Every step shows the partner alike (Circle: each reward is the distance to it), so one network
    of a step learns that once, where an MLP of the flattened interaction must learn it for each of
    its H positions. The input is :meth:`~rili.agents.buffer.InteractionBuffer.interaction_features`'
    layout: H states, H actions, H rewards.
    """

    def __init__(self, horizon: int, obs_dim: int, act_dim: int, hidden: int, step_hidden: int = 128) -> None:
        super().__init__()
        self.horizon, self.obs_dim, self.act_dim = horizon, obs_dim, act_dim
        # A step has few inputs (Circle: 6): 128 units held the offline probe's R^2 of 256 (docs/recipes.md)
        # at a quarter of the cost, which is run on all k + 1 interactions' H steps of every window.
        self.step = mlp(obs_dim + act_dim + 2, step_hidden, step_hidden, layers=1)
        self.out = nn.Linear(step_hidden, hidden)
        self.register_buffer("time", torch.arange(horizon, dtype=torch.float32).view(horizon, 1) / horizon,
                             persistent=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h, lead = self.horizon, x.shape[:-1]
        states, actions, rewards = x.split([h * self.obs_dim, h * self.act_dim, h], dim=-1)
        steps = torch.cat([states.reshape(*lead, h, self.obs_dim), actions.reshape(*lead, h, self.act_dim),
                           rewards.unsqueeze(-1), self.time.expand(*lead, h, 1)], dim=-1)
        # The mean over the steps as sum / H: equal to the bit in float32, and in bfloat16 it skips the float32
        # copy of the whole (..., H, hidden) tensor that torch's CPU mean of a bfloat16 tensor makes first.
        return torch.relu(self.out(torch.relu(narrow_input_mlp(self.step, steps)).sum(-2) / h))


class Encoder(nn.Module):
    """E(tau^{i-k}, ..., tau^{i-1}) -> z^i.

    Each interaction enters the GRU as one step: its states, actions and (scaled) rewards
    flattened into a vector, so the recurrence runs over the k interactions of the history
    (with ``steps`` = (H, obs_dim, act_dim), embedded step by step first: :class:`StepEmbedding`).
    Interactions missing at the start of a stream enter as zeros.

    The GRU's weights live in ``self.gru`` (an ``nn.GRU``, so checkpoints keep its names), but its
    recurrence is written out (the same equations as ``nn.GRU``): the input side of every step is
    one matmul for the whole sequence, which :meth:`pair` shares between the two overlapping
    histories an update needs.

    With ``refine``, :meth:`refined` also updates z within an interaction from its first t steps
    (the ``refine_latent`` option): z_t = z + U(z, prefix_t, t / H), U an MLP (2 x ``hidden``).
    """

    def __init__(self, interaction_dim: int, latent_dim: int, hidden: int = 128, refine: bool = False,
                 steps: tuple[int, int, int] | None = None) -> None:
        super().__init__()
        # steps = (H, obs_dim, act_dim): each interaction embedded step by step (StepEmbedding)
        self.embed = (StepEmbedding(*steps, hidden) if steps is not None
                      else nn.Sequential(nn.Linear(interaction_dim, hidden), nn.ReLU()))
        self.gru = nn.GRU(hidden, hidden, batch_first=True)
        self.head = nn.Linear(hidden, latent_dim)
        self.refine = mlp(latent_dim + interaction_dim + 1, hidden, latent_dim) if refine else None
        if refine:  # U starts at 0: z_t = z until the decoder teaches it otherwise
            nn.init.zeros_(self.refine[-1].weight)
            nn.init.zeros_(self.refine[-1].bias)

    def refined(self, z: torch.Tensor, prefix: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        """z_t = z + U(z, prefix, t) for z (..., latent), ``prefix`` (..., F): the interaction's features
        with every step from t on zeroed, and ``t`` (..., 1): t / H. At t = 0 nothing is known yet:
        callers use z itself there."""
        return z + self.refine(torch.cat([z, prefix, t], dim=-1))

    def forward(self, history: torch.Tensor) -> torch.Tensor:
        """``history``: (B, k, interaction_dim), oldest first. Returns z: (B, latent_dim)."""
        return self._recur(self._inputs(history))

    def pair(self, window: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """z of interactions n and n + 1 from ``window`` (B, k + 1, interaction_dim): the features
        of n - k .. n, whose first k are n's history and last k are n + 1's. The first z carries
        gradients; the second, a bootstrap target, does not."""
        gates = self._inputs(window)
        z = self._recur(gates[:, :-1])
        with torch.no_grad():
            z_next = self._recur(gates[:, 1:])
        return z, z_next

    def _inputs(self, x: torch.Tensor) -> torch.Tensor:
        """The input side of the GRU's gates for every step, (B, T, 3 * hidden): W_i x_t + b_i."""
        return nn.functional.linear(self.embed(x), self.gru.weight_ih_l0, self.gru.bias_ih_l0)

    def _recur(self, gates: torch.Tensor) -> torch.Tensor:
        """``nn.GRU``'s recurrence from h_0 = 0 over input gates (B, T, 3 * hidden); z from h_T:
        r, u = sigmoid(gi + gh) on the first two thirds, n = tanh(gi_n + r * gh_n), h = (1 - u) n + u h."""
        g, size = self.gru, self.gru.hidden_size
        h = None
        # Under bfloat16 autocast only the matmuls run in bfloat16: the gates and the state h are float32 (.float() is
        # a no-op in float32), so that the state does not lose 8 bits at every one of the k steps it is carried over.
        for gi in gates.float().unbind(1):
            gh = g.bias_hh_l0 if h is None else nn.functional.linear(h, g.weight_hh_l0, g.bias_hh_l0).float()
            gi_ru, gi_n = gi.split([2 * size, size], dim=-1)
            gh_ru, gh_n = gh.split([2 * size, size], dim=-1)
            r, u = torch.sigmoid(gi_ru + gh_ru).chunk(2, dim=-1)
            n = torch.tanh(gi_n + r * gh_n)
            h = (1 - u) * n if h is None else n + u * (h - n)
        return self.head(h)


class Decoder(nn.Module):
    """D(xi^i, z^i) -> (r_1, ..., r_H): rewards of an interaction from its states, actions and z.

    ``trajectory`` is xi flattened, (B, H * obs_dim) next states then (B, H * act_dim) actions.
    The paper's decoder reads all of xi at once. With ``per_step`` one smaller MLP predicts each
    step's reward from that step alone, r_t = D(s_{t+1}, a_t, t / H, z): the rewards of every rili
    environment are per-step functions of the state, the action and the partner's strategy, and
    a decoder that sees the whole trajectory can memorise a replay buffer's rewards instead of
    reading them from z (measured: training error 0.03, held-out 0.12, on 3 000 interactions).

    With ``predicted_obs`` (state entries, e.g. the partner's), the same network also predicts those
    entries of each next state, :meth:`predict`: what the partner did, which z must then carry.

    With ``dynamics_in`` (the size of an interaction's features), a second MLP, :meth:`next_latent`, predicts z^{i+1}
    from z^i and interaction i's features: the partner's latent dynamics, how its strategy moves in response to what
    the robot did, which z must then carry too.
    """

    def __init__(self, trajectory_dim: int, latent_dim: int, horizon: int, hidden: int = 64,
                 per_step: bool = False, obs_dim: int | None = None, hidden_obs: Sequence[int] = (),
                 predicted_obs: Sequence[int] = (), types: int = 0, dynamics_in: int = 0) -> None:
        super().__init__()
        self.horizon, self.per_step = horizon, per_step
        self.predicted = len(predicted_obs)  # state entries predicted per step, besides the reward
        # types: one reward head per partner type, mixed by z (a belief over the types), which the net does not read
        self.types = types
        if types and self.predicted:
            raise ValueError("a decoder of partner types predicts rewards only (no partner entries)")
        outputs = types if types else 1 + self.predicted
        net_latent = 0 if types else latent_dim
        # hidden_obs: state entries zeroed in every step of xi (the partner's, which z must carry instead).
        keep = None
        if hidden_obs:
            if obs_dim is None:
                raise ValueError("hiding state entries needs obs_dim")
            keep = torch.ones(trajectory_dim)
            for t in range(horizon):
                keep[[t * obs_dim + i for i in hidden_obs]] = 0.0
        self.register_buffer("keep", keep, persistent=False)  # not in checkpoints: it follows the config
        if per_step:
            if obs_dim is None:
                raise ValueError("a per-step decoder needs obs_dim")
            self.obs_dim, self.act_dim = obs_dim, trajectory_dim // horizon - obs_dim
            self.net = mlp(self.obs_dim + self.act_dim + 1 + net_latent, hidden, outputs)
            self.register_buffer("time", torch.arange(horizon, dtype=torch.float32).view(1, horizon, 1) / horizon)
        else:
            self.net = mlp(trajectory_dim + net_latent, hidden, horizon * outputs)
        self.dynamics = mlp(latent_dim + dynamics_in, hidden, latent_dim) if dynamics_in else None

    def next_latent(self, z: torch.Tensor, features: torch.Tensor) -> torch.Tensor:
        """The predicted z^{i+1}, (B, latent), from z^i (B, latent) and interaction i's features (B, F)."""
        return self.dynamics(torch.cat([z, features], dim=-1))

    def forward(self, trajectory: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """The H rewards, (..., H), of trajectories (..., H * (obs + act)) under z (..., latent)."""
        return self.predict(trajectory, z)[0]

    def predict(self, trajectory: torch.Tensor, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The H rewards (..., H) and the predicted state entries of each next state (..., H, predicted).
        With partner types, the rewards are each type's, weighted by the belief z (..., types)."""
        if self.types:
            rewards = (self.type_rewards(trajectory) * z.unsqueeze(-2)).sum(-1)
            return rewards, rewards.new_zeros(*rewards.shape, 0)
        if self.keep is not None:
            trajectory = trajectory * self.keep
        h = self.horizon
        if not self.per_step:
            out = self.net(torch.cat([trajectory, z], dim=-1))
            return out[..., :h], out[..., h:].unflatten(-1, (h, self.predicted))
        out = narrow_input_mlp(self.net, self._steps(trajectory, z))
        return out[..., 0], out[..., 1:]

    def _steps(self, trajectory: torch.Tensor, z: torch.Tensor | None) -> torch.Tensor:
        """The per-step decoder's input, (..., H, obs + act + 1 [+ latent]): each step's next state, action,
        t / H [and z]. ``trajectory`` may have any leading shape: (B,), or (B, H) for one z per step."""
        h, lead = self.horizon, trajectory.shape[:-1]
        states, actions = trajectory.split([h * self.obs_dim, h * self.act_dim], dim=-1)
        parts = [states.reshape(*lead, h, self.obs_dim), actions.reshape(*lead, h, self.act_dim),
                 self.time.view(h, 1).expand(*lead, h, 1)]
        if z is not None:
            parts.append(z.unsqueeze(-2).expand(*lead, h, z.shape[-1]))
        return torch.cat(parts, dim=-1)

    def type_rewards(self, trajectory: torch.Tensor) -> torch.Tensor:
        """Each partner type's H rewards, (..., H, types), of trajectories (..., H * (obs + act))."""
        if self.keep is not None:
            trajectory = trajectory * self.keep
        if not self.per_step:
            return self.net(trajectory).unflatten(-1, (self.horizon, self.types))
        return narrow_input_mlp(self.net, self._steps(trajectory, None))


class TypeBelief(nn.Module):
    """The encoder of the ``latent_types`` option: z^i is the posterior over K partner types given the
    last k interactions, computed (not learned) from the decoder of types, one reward model per type.

    Each type c explains an interaction's rewards as its decoder head D_c(xi) plus Gaussian noise of
    standard deviation ``noise`` (scaled reward units); from a uniform prior, the belief after the
    history is softmax_c of the sum over its interactions of log N(r; D_c(xi), noise^2). The decoder is
    trained on the windows' marginal likelihood (:meth:`window_nll`), a mixture of regressions: a type
    is a reward function shared by every window it explains, so z cannot become a key of one window
    the decoder memorises (what the GRU encoder and its decoder do on Tower, docs/recipes.md).

    It has no parameters: the decoder's are the model. Interactions missing at the start of a stream
    (all-zero feature rows) count for nothing.
    """

    def __init__(self, decoder: Decoder, obs_dim: int, act_dim: int, noise: float = 1.0) -> None:
        super().__init__()
        object.__setattr__(self, "decoder", decoder)  # not a submodule: its weights are the decoder's
        h = decoder.horizon
        self.split = (h * (obs_dim + act_dim), h)  # features: states and actions (xi), then the H rewards
        self.noise = noise
        self.refine = None  # nothing to refine within an interaction

    def log_likelihoods(self, features: torch.Tensor) -> torch.Tensor:
        """(..., T, types): log N(rewards; each type's rewards, noise^2) of each interaction (up to a
        constant), 0 for a missing one."""
        xi, rewards = features.split(self.split, dim=-1)
        error = self.decoder.type_rewards(xi) - rewards.unsqueeze(-1)  # (..., T, H, types)
        ll = -0.5 * (error / self.noise).square().sum(-2)
        present = features.abs().sum(-1, keepdim=True) > 0
        return ll * present

    def forward(self, history: torch.Tensor) -> torch.Tensor:
        """``history``: (B, k, F), oldest first. Returns the belief over the types, (B, types)."""
        return self.log_likelihoods(history).sum(-2).softmax(-1)

    def pair(self, window: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The beliefs of interactions n and n + 1 from ``window`` (B, k + 1, F), without gradients
        (the decoder learns from :meth:`window_nll`, not through the policy's input)."""
        with torch.no_grad():
            ll = self.log_likelihoods(window)
            return ll[:, :-1].sum(-2).softmax(-1), ll[:, 1:].sum(-2).softmax(-1)

    def window_nll(self, window: torch.Tensor) -> torch.Tensor:
        """The mean negative log marginal likelihood of the windows' rewards, -log sum_c (1 / K) prod_j
        N(r_j; D_c(xi_j), noise^2), per reward (missing interactions excluded)."""
        return self.nll_and_pair(window)[0]

    def nll_and_pair(self, window: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """:meth:`window_nll` and :meth:`pair` from one pass of the decoder over the window (the update's)."""
        ll = self.log_likelihoods(window)  # (B, k + 1, types)
        rewards = (window.abs().sum(-1) > 0).sum() * self.split[1]
        total = ll.sum(-2)
        nll = -(torch.logsumexp(total, -1) - math.log(total.shape[-1])).sum() / rewards.clamp_min(1)
        seen = ll.detach()
        return nll, seen[:, :-1].sum(-2).softmax(-1), seen[:, 1:].sum(-2).softmax(-1)


class Actor(nn.Module):
    """A tanh-squashed Gaussian policy, rescaled to the action box."""

    def __init__(self, in_dim: int, act_dim: int, hidden: int, low, high) -> None:
        super().__init__()
        self.trunk = mlp(in_dim, hidden, 2 * act_dim)
        low = torch.as_tensor(low, dtype=torch.float32)
        high = torch.as_tensor(high, dtype=torch.float32)
        self.register_buffer("scale", (high - low) / 2)
        self.register_buffer("center", (high + low) / 2)
        # The constant part of log_prob: sum over dims of log(2 pi)/2 + 2 log 2 + log scale.
        self._log_prob_offset = float(len(low) * (0.5 * math.log(2 * math.pi) + 2 * math.log(2.0))
                                      + torch.log(self.scale).sum())

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        h = narrow_input_mlp(self.trunk, x).float()  # bfloat16 under autocast: the log-probability stays float32
        mean, log_std = h.chunk(2, dim=-1)
        return mean, log_std.clamp(LOG_STD_MIN, LOG_STD_MAX)

    def sample(self, x: torch.Tensor, generator: torch.Generator | None = None,
               noise: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """A reparameterised action and its log-probability (B,); ``noise`` (B, act), the standard
        normal draw, is taken from ``generator`` unless given."""
        mean, log_std = self(x)
        if noise is None:
            noise = torch.randn(mean.shape, generator=generator, dtype=mean.dtype,
                                device=generator.device if generator is not None else mean.device).to(mean.device)
        u = torch.addcmul(mean, log_std.exp(), noise)  # mean + std * noise
        # log N(u; mean, std) - log |d tanh(u)/du| - log |scale|, summed over action dims, with
        # (u - mean) / std = noise and log(1 - tanh(u)^2) = 2 (log 2 - u - softplus(-2u)):
        # per dim -noise^2/2 - log_std - log(2 pi)/2 - 2 log 2 + 2 (u + softplus(-2u)).
        log_prob = (2.0 * (u + nn.functional.softplus(-2.0 * u)) - 0.5 * noise.square() - log_std).sum(-1)
        return torch.addcmul(self.center, torch.tanh(u), self.scale), log_prob - self._log_prob_offset

    def mean_action(self, x: torch.Tensor) -> torch.Tensor:
        mean, _ = self(x)
        return torch.tanh(mean) * self.scale + self.center


class TwinCritic(nn.Module):
    """Two Q-networks Q(s, z, a) trained together; the target takes their minimum.

    The two are one ensemble: each layer holds both members' weights, shaped (2, in, out), and
    runs as one batched matmul (``baddbmm``) instead of two. Member e is exactly the MLP
    ``x -> relu(x W0[e] + b0[e]) -> relu(. W1[e] + b1[e]) -> . W2[e] + b2[e]``, initialised as two
    ``nn.Linear`` MLPs q1 and q2 would be (the same random draws in the same order).
    """

    members = 2

    def __init__(self, in_dim: int, act_dim: int, hidden: int, layer_norm: bool = False) -> None:
        super().__init__()
        self.layer_norm = layer_norm
        nets = [[m for m in mlp(in_dim + act_dim, hidden, 1) if isinstance(m, nn.Linear)] for _ in range(self.members)]
        self.weights = nn.ParameterList(
            nn.Parameter(torch.stack([net[i].weight.detach().t() for net in nets]).contiguous()) for i in range(3))
        self.biases = nn.ParameterList(
            nn.Parameter(torch.stack([net[i].bias.detach() for net in nets]).unsqueeze(1)) for i in range(3))

    def forward(self, x: torch.Tensor, a: torch.Tensor, grad_weights: bool = True) -> torch.Tensor:
        """Q of both members for a batch (B, in) of inputs and (B, act) of actions: (2, B).

        With ``grad_weights=False`` gradients reach only the inputs (the actor's step).
        (Unpacks as ``q1, q2 = critic(x, a)``.)"""
        xa = torch.cat([x, a], dim=-1)
        h = xa.unsqueeze(0).expand(self.members, *xa.shape)
        (w0, w1, w2), (b0, b1, b2) = self.weights, self.biases
        if not grad_weights:
            w0, w1, w2, b0, b1, b2 = (p.detach() for p in (w0, w1, w2, b0, b1, b2))
        h = torch.baddbmm(b0, h, w0)
        if self.layer_norm:  # its mean and variance in float32 (a no-op cast in float32; bfloat16 under autocast)
            h = nn.functional.layer_norm(h.float(), h.shape[-1:])
        h = torch.baddbmm(b1, h.relu_(), w1)
        if self.layer_norm:
            h = nn.functional.layer_norm(h.float(), h.shape[-1:])
        h = h.relu_()
        # One output: a multiply-and-sum, not a matmul (its K = 1 backward matmuls run at ~1 GFLOP/s: 0.56 against
        # 1.33 ms forward and backward on 2 x 500 x 256, AMD EPYC, one thread). Under bfloat16 autocast it multiplies
        # the bfloat16 activations by the float32 weights and sums in float32, so Q leaves in float32: a bfloat16
        # matmul here is faster (2.6 against 3.8 ms, both critics forward and backward) but rounds Q to 8 significant
        # bits: steps of 0.03 at |Q| = 4-8 (the shipped Circle critic's Q: -3 to -12), an eighth of a step's reward.
        return (h * w2.transpose(1, 2)).sum(-1) + b2.squeeze(-1)
