"""The repeated-interaction contract that every partner environment shares.

One Gymnasium episode is one *interaction* of ``horizon`` steps. Between interactions the
partner reacts to what the ego agent did: ``reset()`` first (with probability
``switch_prob``) redraws which partner the ego agent faces, then applies that partner's
*latent dynamics* to the interaction that just finished, which yields the partner's latent
strategy for the next interaction. The ego agent never observes the strategy; ``info``
exposes it (``info["strategy"]``, ``info["partner"]``) for the Oracle baseline and for
evaluation only.

A partner's dynamics is a small rule ``(strategy, interaction, rng) -> next strategy``.
"""

from __future__ import annotations

import inspect
from dataclasses import dataclass
from typing import Any, Callable, Mapping, Sequence, Union

import gymnasium as gym
import numpy as np


@dataclass(frozen=True)
class Interaction:
    """One finished interaction, as the partner sees it.

    Attributes:
        states: ``(H, obs_dim)`` — the observation after each step, so ``states[-1]`` is
            where the ego agent ended.
        actions: ``(H, act_dim)`` — the (clipped) actions the ego agent took.
        rewards: ``(H,)`` — the ego agent's rewards.
    """

    states: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray


@dataclass(frozen=True)
class InteractionRecord:
    """One finished interaction, as the ego agent recorded it: what it stores and learns from.

    :class:`Interaction` is the partner's view (what its dynamics react to); this is the ego
    agent's, with the observations before each step and the partner it was played with.
    ``Agent.run_interaction`` makes one; ``InteractionBuffer.add``, RILI-Transfer and the
    app's learners take it.

    Attributes:
        obs: ``(H, obs_dim)`` — the observation before each step.
        next_obs: ``(H, obs_dim)`` — the observation after each step (``Interaction.states``).
        actions: ``(H, act_dim)`` — the (clipped) actions taken.
        rewards: ``(H,)`` — the ego agent's rewards.
        strategy: ``(strategy_dim,)`` — the partner's true strategy during it (from ``info``
            at its start; for the Oracle and for evaluation only, never observed).
        partner: the name of the partner it was played with.
        info: the environment's ``info`` after the last step (e.g. Tower's ``"tower"``).
    """

    obs: np.ndarray
    next_obs: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    strategy: np.ndarray
    partner: str
    info: dict

    @property
    def total_reward(self) -> float:
        """The interaction's total reward."""
        return float(self.rewards.sum())

    @property
    def cost(self) -> float:
        """The interaction's cost, as the paper reports it: its negative total reward."""
        return -float(self.rewards.sum())


Dynamics = Callable[[Any, Interaction, np.random.Generator], Any]
"""A partner's latent dynamics: ``(strategy, finished interaction, rng) -> next strategy``."""

PartnerSpec = Union[str, Sequence[str], Mapping[str, Dynamics], None]


class PartnerEnv(gym.Env):
    """Base class of every rili environment: a partner pool, switching, seeding and checks.

    Subclasses set ``horizon``, ``observation_space``, ``action_space``, ``strategy_dim`` and
    write the hooks below; everything about partners and the interaction contract lives here.

    Args:
        partners: the pool of partners. A name or list of names of this environment's
            built-in partners (see ``builtin_partners()``), or a dict ``name -> dynamics``
            for partners of your own (values may also be built-in names). Default: the
            environment's ``default_partners``.
        switch_prob: after each interaction the current partner is redrawn uniformly from
            the pool with this probability (the paper uses 0.01).
        render_mode: ``None`` or ``"rgb_array"``.

    Actions outside the action space are clipped to it; an action of the wrong shape, or
    with a NaN or infinite entry, raises ``ValueError``.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}
    horizon: int
    strategy_dim: int
    # The observation's entries that show the partner (Driving: the partner car's position); a decoder
    # that does not see them must learn the partner from z (``AgentConfig.decoder_sees_partner``).
    partner_obs: tuple[int, ...] = ()
    # Whether each partner keeps one strategy, a rule among a few, from interaction to interaction (Tower's builders):
    # the strategies are then types, and a belief over types can stand for z (``AgentConfig.latent_types``).
    fixed_strategies: bool = False
    default_partners: tuple[str, ...] = ("dynamics1", "dynamics2", "dynamics3")

    def __new__(cls, *args: Any, **kwargs: Any) -> "PartnerEnv":
        # The arguments it was made with, so that a run trained on an instance can make its environment again
        # (``init_kwargs``; recorded in run.json and checkpoints).
        env = super().__new__(cls)
        env._init_arguments = (args, kwargs)
        return env

    def init_kwargs(self) -> dict[str, Any]:
        """The keyword arguments that make this environment again: ``type(env)(**env.init_kwargs())``."""
        args, kwargs = getattr(self, "_init_arguments", ((), {}))
        if not args:
            return dict(kwargs)
        bound = inspect.signature(type(self)).bind(*args, **kwargs)
        named = dict(bound.arguments)
        for name, param in inspect.signature(type(self)).parameters.items():
            if param.kind is param.VAR_KEYWORD and name in named:
                named.update(named.pop(name))
            elif param.kind is param.VAR_POSITIONAL and name in named:
                raise ValueError(f"{type(self).__name__} was made with positional *{name}; rili can only remake "
                                 "an environment from keyword arguments")
        return named

    def __init__(
        self,
        partners: PartnerSpec = None,
        switch_prob: float = 0.01,
        render_mode: str | None = None,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"unknown render_mode {render_mode!r}; accepted: None, "
                + ", ".join(repr(m) for m in self.metadata["render_modes"])
            )
        switch_prob = float(switch_prob)
        if not 0.0 <= switch_prob <= 1.0:
            raise ValueError(f"switch_prob must lie in [0, 1], got {switch_prob}")
        self.render_mode = render_mode
        self.switch_prob = switch_prob
        self.partners: dict[str, Dynamics] = self._resolve_partners(partners)
        self._partner: str | None = None  # name of the current partner
        self._rule: Dynamics | None = None  # and its dynamics
        self._strategy: Any = None
        self._finished: Interaction | None = None
        self._t = self.horizon  # no interaction in progress until reset()
        self.interaction_index = -1

    # ------------------------------------------------------------------ hooks
    # What a new environment writes (docs/your-own-task.md; ``rili.envs.check_partner_env`` tests it). Besides these
    # methods it sets ``horizon``, ``strategy_dim``, ``observation_space`` and ``action_space`` (1-D Boxes) before
    # calling ``PartnerEnv.__init__``, and may set the two properties that change what the recipe does:
    # ``partner_obs`` and ``fixed_strategies`` (above).
    def builtin_partners(self) -> dict[str, Dynamics]:
        """The partners this environment knows by name: ``{name: dynamics}``, each dynamics a callable
        ``(strategy, finished Interaction, rng) -> next strategy``. ``default_partners`` must name some of them."""
        raise NotImplementedError

    def initial_strategy(self, rng: np.random.Generator) -> Any:
        """The partner's strategy at the very first interaction (drawn with ``rng`` only, so a seed repeats it)."""
        raise NotImplementedError

    def strategy_vector(self, strategy: Any) -> np.ndarray:
        """``strategy`` as a finite float vector of exactly ``strategy_dim`` entries: what the Oracle sees
        and what evaluation reports (``info["strategy"]``)."""
        raise NotImplementedError

    def begin_interaction(self) -> np.ndarray:
        """Put the ego agent at its start for a new interaction (``self.strategy`` is already the partner's
        strategy for it); return the first observation, a vector in ``observation_space``."""
        raise NotImplementedError

    def advance(self, action: np.ndarray) -> tuple[np.ndarray, float]:
        """Apply one action (already checked: the right shape, finite, clipped to ``action_space``) and
        return ``(observation, reward)``: the observation after it, in ``observation_space``, and a finite
        float reward of the ego agent. The interaction ends after ``horizon`` calls; the base class counts."""
        raise NotImplementedError

    def render_frame(self) -> np.ndarray:
        """An ``(height, width, 3)`` uint8 picture of the interaction so far (only for ``render_mode="rgb_array"``;
        an environment that does not render leaves this out and lists no render modes in ``metadata``)."""
        raise NotImplementedError

    def _draw_partner(self, rng: np.random.Generator) -> tuple[str, Dynamics]:
        """Which partner the ego agent faces after a switch: uniform over the pool."""
        names = list(self.partners)
        name = names[int(rng.integers(len(names)))]
        return name, self.partners[name]

    # -------------------------------------------------------------- Gym API
    @property
    def partner(self) -> str | None:
        """Name of the current partner's dynamics (for evaluation; never observed)."""
        return self._partner

    @property
    def strategy(self) -> Any:
        """The partner's current latent strategy (for evaluation; never observed)."""
        return self._strategy

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        fresh = seed is not None or self._strategy is None
        super().reset(seed=seed)
        rng = self.np_random
        if fresh:
            self._partner, self._rule = self._draw_partner(rng)
            self._strategy = self.initial_strategy(rng)
            self.interaction_index = 0
        elif self._finished is not None:
            # The paper's order: the partner may change first, then (new or not) it reacts.
            if self.switch_prob > 0 and rng.random() < self.switch_prob:
                self._partner, self._rule = self._draw_partner(rng)
            self._strategy = self._rule(self._strategy, self._finished, rng)
            self.interaction_index += 1
        # A reset in the middle of an interaction discards it: the partner reacts only to
        # finished interactions.
        self._finished = None
        self._t = 0
        obs_dim = self.observation_space.shape[0]
        act_dim = self.action_space.shape[0]
        self._states = np.zeros((self.horizon, obs_dim), dtype=np.float64)
        self._actions = np.zeros((self.horizon, act_dim), dtype=np.float64)
        self._rewards = np.zeros(self.horizon, dtype=np.float64)
        obs = self.begin_interaction()
        return np.asarray(obs, dtype=np.float32), self._info()

    def step(self, action):
        if self._t >= self.horizon:
            raise RuntimeError("the interaction is over (or never began): call reset() first")
        action = self._check_action(action)
        obs, reward = self.advance(action)
        self._states[self._t] = obs
        self._actions[self._t] = action
        self._rewards[self._t] = reward
        self._t += 1
        truncated = self._t == self.horizon
        if truncated:
            self._finished = Interaction(self._states.copy(), self._actions.copy(), self._rewards.copy())
        return np.asarray(obs, dtype=np.float32), float(reward), False, truncated, self._info()

    def get_partner_state(self) -> dict:
        """What the partner carries between interactions (for checkpoints; picklable for built-ins)."""
        return {
            "partner": self._partner,
            # A partner outside the pool (Circle-N draws fresh ones) is saved with its rule.
            "rule": None if self._partner in self.partners else self._rule,
            "strategy": self._strategy,
            "finished": self._finished,
            "interaction_index": self.interaction_index,
            "rng": self.np_random.bit_generator.state,
        }

    def set_partner_state(self, state: dict) -> None:
        """Restore :meth:`get_partner_state`; the next ``reset()`` continues that stream exactly."""
        self._partner = state["partner"]
        self._rule = state["rule"] if state["rule"] is not None else self.partners[state["partner"]]
        self._strategy = state["strategy"]
        self._finished = state["finished"]
        self.interaction_index = state["interaction_index"]
        self.np_random.bit_generator.state = state["rng"]
        self._t = self.horizon

    def render(self):
        if self.render_mode == "rgb_array":
            return self.render_frame()
        return None

    # -------------------------------------------------------------- helpers
    def _info(self) -> dict:
        return {
            "strategy": np.asarray(self.strategy_vector(self._strategy), dtype=np.float32),
            "partner": self._partner,
            "interaction": self.interaction_index,
        }

    def _check_action(self, action) -> np.ndarray:
        a = np.asarray(action, dtype=np.float64)
        shape = self.action_space.shape
        if a.shape != shape:
            raise ValueError(f"action must have shape {shape}, got shape {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action must be finite, got {a.tolist()} (NaN or infinite entries)")
        return np.clip(a, self.action_space.low, self.action_space.high)

    def _resolve_partners(self, partners: PartnerSpec) -> dict[str, Dynamics]:
        builtin = self.builtin_partners()
        if not isinstance(builtin, Mapping) or not all(callable(rule) for rule in builtin.values()):
            raise ValueError(f"{type(self).__name__}.builtin_partners() must return a dict name -> dynamics "
                             f"(callables), got {builtin!r}")
        if partners is None:
            partners = list(self.default_partners)
            missing = [name for name in partners if name not in builtin]
            if missing:
                raise ValueError(f"{type(self).__name__}.default_partners names {', '.join(missing)}, which "
                                 f"builtin_partners() does not have (it has: {', '.join(builtin) or 'none'})")
        if isinstance(partners, str):
            partners = [partners]
        if isinstance(partners, Mapping):
            items = list(partners.items())
        else:
            items = [(name, name) for name in partners]
        if not items:
            raise ValueError("partners must name at least one partner")
        pool: dict[str, Dynamics] = {}
        for name, rule in items:
            if not isinstance(name, str):
                raise ValueError(f"partner names must be strings, got {name!r}")
            if isinstance(rule, str):
                if rule not in builtin:
                    raise ValueError(
                        f"unknown partner {rule!r} for {type(self).__name__}; "
                        f"accepted: {', '.join(builtin)} (or a dict name -> dynamics of your own)"
                    )
                rule = builtin[rule]
            elif not callable(rule):
                raise ValueError(
                    f"partner {name!r} must be a built-in name or a callable "
                    f"(strategy, interaction, rng) -> next strategy, got {type(rule).__name__}"
                )
            pool[name] = rule
        return pool
