"""Circle: a pursuit-evasion game in which the ego agent tries to reach a hidden partner.

The ego agent is a point mass that starts every interaction at (0, 0.5) and moves by a
2-D displacement each step. The partner sits on the unit circle; its latent strategy is its
angle there. The reward each step is -100 x the distance from the ego agent to the partner.
Between interactions the partner moves around the circle by its latent dynamics.
"""

from __future__ import annotations

import math
from functools import partial

import numpy as np
from gymnasium import spaces

from rili.envs.core import Dynamics, Interaction, PartnerEnv
from rili.envs.drawing import Canvas

# Angle steps (radians) of the built-in partners: Dynamics 1-3 as the authors' implementation
# has them (pi/10, pi/8, pi/4; docs/results.md, "The authors' implementation, measured here");
# the new partner uses pi/8.
DEFAULT_STEPS = {"dynamics1": math.pi / 10, "dynamics2": math.pi / 8, "dynamics3": math.pi / 4, "new": math.pi / 8}


def ended_outside(interaction: Interaction) -> bool:
    """Whether the ego agent ended the interaction outside the unit circle."""
    return float(np.linalg.norm(interaction.states[-1][:2])) > 1.0


# The partners, in the words of the paper. Angles grow counterclockwise.
def dynamics1(angle: float, interaction: Interaction, rng: np.random.Generator, *, step: float) -> float:
    """Moves clockwise if the ego agent ends outside the circle, counterclockwise otherwise."""
    return angle - step if ended_outside(interaction) else angle + step


def dynamics2(angle: float, interaction: Interaction, rng: np.random.Generator, *, step: float) -> float:
    """Does not move if the ego agent ends outside the circle, moves counterclockwise otherwise."""
    return angle if ended_outside(interaction) else angle + step


def dynamics3(angle: float, interaction: Interaction, rng: np.random.Generator, *, step: float) -> float:
    """Always moves clockwise, whatever the ego agent does."""
    return angle - step


def new_partner(angle: float, interaction: Interaction, rng: np.random.Generator, *, step: float) -> float:
    """Moves counterclockwise if the ego agent ends outside the circle, clockwise otherwise."""
    return angle + step if ended_outside(interaction) else angle - step


RULES = {"dynamics1": dynamics1, "dynamics2": dynamics2, "dynamics3": dynamics3, "new": new_partner}


class CircleEnv(PartnerEnv):
    """The paper's Circle environment (see the module docstring).

    Args:
        steps: angle step (radians) per built-in partner name; missing names keep
            ``DEFAULT_STEPS``.
        max_move: bound of each coordinate of the action (a displacement).
        horizon: steps per interaction (H).
        partners, switch_prob, render_mode: see :class:`rili.envs.core.PartnerEnv`.

    Observation: the ego agent's (x, y). Action: its displacement, in [-max_move, max_move]^2.
    ``info["strategy"]``: the partner's (x, y) on the unit circle.
    """

    start = (0.0, 0.5)
    strategy_dim = 2

    def __init__(
        self,
        partners=None,
        switch_prob: float = 0.01,
        render_mode: str | None = None,
        steps: dict[str, float] | None = None,
        max_move: float = 0.2,
        horizon: int = 10,
    ) -> None:
        if max_move <= 0:
            raise ValueError(f"max_move must be positive, got {max_move}")
        if int(horizon) < 1:
            raise ValueError(f"horizon must be at least 1, got {horizon}")
        unknown = set(steps or {}) - set(RULES)
        if unknown:
            raise ValueError(f"steps names unknown partners {sorted(unknown)}; accepted: {', '.join(RULES)}")
        self.steps = {**DEFAULT_STEPS, **(steps or {})}
        self.horizon = int(horizon)
        self.max_move = float(max_move)
        reach = max(abs(c) for c in self.start) + self.horizon * self.max_move
        self.observation_space = spaces.Box(-reach, reach, shape=(2,), dtype=np.float32)
        self.action_space = spaces.Box(-self.max_move, self.max_move, shape=(2,), dtype=np.float32)
        super().__init__(partners, switch_prob, render_mode)

    def builtin_partners(self) -> dict[str, Dynamics]:
        return {name: partial(rule, step=self.steps[name]) for name, rule in RULES.items()}

    def initial_strategy(self, rng: np.random.Generator) -> float:
        return float(rng.uniform(0.0, 2.0 * math.pi))

    def strategy_vector(self, strategy: float) -> np.ndarray:
        return np.array([math.cos(strategy), math.sin(strategy)])

    def begin_interaction(self) -> np.ndarray:
        self._position = np.array(self.start, dtype=np.float64)
        return self._position.copy()

    def advance(self, action: np.ndarray) -> tuple[np.ndarray, float]:
        self._position = self._position + action
        distance = float(np.linalg.norm(self._position - self.strategy_vector(self._strategy)))
        return self._position.copy(), -100.0 * distance

    def render_frame(self) -> np.ndarray:
        canvas = Canvas(extent=2.2)
        canvas.circle((0.0, 0.0), 1.0, outline=(120, 120, 120))
        canvas.path(self._states[: self._t, :2], start=self.start, color=(40, 160, 70))
        canvas.dot(self.strategy_vector(self._strategy), 0.07, fill=(130, 60, 170))
        canvas.dot(self._position if self._t else self.start, 0.06, fill=(40, 160, 70))
        canvas.text(f"interaction {self.interaction_index}  partner {self._partner}  step {self._t}")
        return canvas.array()


class CircleNEnv(CircleEnv):
    """Circle-N: every partner drawn moves by its own random angle step — an unbounded family.

    The pool names rule kinds (default: Dynamics 1-3); whenever a partner is drawn (at the
    first interaction and at every switch) it gets a fresh step, uniform in ``step_range``.
    ``info["partner"]`` reads like ``"dynamics1@0.412"`` (kind @ step in radians).
    """

    def __init__(self, partners=None, switch_prob: float = 0.01, render_mode: str | None = None,
                 step_range: tuple[float, float] = (math.pi / 10, math.pi / 4), **kwargs) -> None:
        low, high = (float(v) for v in step_range)
        if not 0 < low <= high:
            raise ValueError(f"step_range must satisfy 0 < low <= high, got {step_range}")
        self.step_range = (low, high)
        super().__init__(partners, switch_prob, render_mode, **kwargs)

    def _draw_partner(self, rng: np.random.Generator) -> tuple[str, Dynamics]:
        kind, rule = super()._draw_partner(rng)
        step = float(rng.uniform(*self.step_range))
        base = RULES.get(kind)
        if base is None or not isinstance(rule, partial):
            return kind, rule  # a user-defined rule keeps its own step
        return f"{kind}@{step:.3f}", partial(base, step=step)
