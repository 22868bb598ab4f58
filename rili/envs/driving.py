"""Driving: the ego car must pass a partner car that cuts into a lane it chose in advance.

Geometry (one lane width is the unit of length; x is lateral, y is along the road):

* Three lanes centred at x = -1 (left), 0 (middle) and +1 (right); the road spans
  x in [-1.5, 1.5]. Cars are ``car_width`` wide (0.8) and 1.5 long.
* The ego car starts every interaction at (0, 0), in the middle lane, and drives forward
  2 per step; the partner starts 7 ahead in the middle lane and drives forward 1 per
  step, so the gap closes by 1 per step: it is 7 - t after step t.
* The ego car steers: its action is its lateral velocity (displacement per step) in
  [-max_steer, max_steer]; its centre stays on the road (|x| <= 1.5 - car_width / 2).

Timing (H = 10 steps):

* Steps 6, 7 and 8 are *alongside*: the cars overlap lengthwise (|gap| < 1.5). On each
  of them the cars collide if their centres are less than ``car_width`` apart laterally;
  a collision costs ``collision_penalty`` (100) once per interaction.
* At step 7 the cars are level: the ego car *passes* the partner in the lane nearest its x
  then. By step 9 it is clear ahead.
* The partner cuts in suddenly as the ego car comes alongside: it drives straight in the
  middle lane through step 5 and is in its merge lane (its latent strategy) from step 6 on.
  The first observation that shows the merge is the one after step 6, when the first
  collision check has already happened, so seeing the merge is too late: the ego car
  must be clear of the merge lane by then, which means predicting (or influencing) it.
  No hedge works either: because car_width > 1/2 lane, every point of the road is within
  car_width of some lane centre.

Reward each step: ``-cost_scale`` x the lateral distance the ego car moved that step,
minus ``collision_penalty`` at the first colliding step. Passing costs nothing when the
partner merges into a side lane (stay in the middle), and about 0.8 x 30 = 24 when it
stays in the middle (dodge by car_width); a crash costs 100 or more. Measured over 300
interactions per default partner: an ego car told the lane that dodges only when it must
costs 8-12 per interaction (one that influences Dynamics 2 or the new partner by moving
0.3 early costs 9), staying in the middle 33-100, random steering 95-127.

Between interactions the partner picks its next merge lane by its latent dynamics, from
where the ego car passed (its lane at step 7) and where it went *early* (its lateral
displacement after ``early_steps`` steps, compared with ``early_threshold``). Where the
paper is silent (Dynamics 2 when the ego car did not move left early) the partner merges
into the ego car's lane, as the new partner does "otherwise": a fixed side lane would let
the ego car pass for free, leaving nothing to influence.

``info["strategy"]`` is the merge lane one-hot (left, middle, right): the partners treat
lanes as categories, and a one-hot gives the Oracle no false notion of distance between
them.
"""

from __future__ import annotations

import math
from functools import partial

import numpy as np
from gymnasium import spaces

from rili.envs.core import Dynamics, Interaction, PartnerEnv
from rili.envs.drawing import Canvas

LEFT, MIDDLE, RIGHT = -1, 0, 1
LANES = (LEFT, MIDDLE, RIGHT)
LANE_NAMES = {LEFT: "left", MIDDLE: "middle", RIGHT: "right"}
LANE_WIDTH = 1.0
ROAD_HALF_WIDTH = 1.5 * LANE_WIDTH
CAR_LENGTH = 1.5
EGO_SPEED = 2.0
PARTNER_SPEED = 1.0
START_GAP = 7.0  # partner's lead over the ego car at the start
HORIZON = 10
MERGE_STEP = 6  # first step the partner is in its merge lane (and the first alongside)
PASS_STEP = 7  # the cars are level
ALONGSIDE = (6, 7, 8)  # steps whose states overlap lengthwise: |START_GAP - t| < CAR_LENGTH


def lane_of(x: float) -> int:
    """The lane whose centre is nearest the lateral position ``x``."""
    return int(min(max(round(x / LANE_WIDTH), LEFT), RIGHT))


def passing_lane(interaction: Interaction) -> int:
    """The lane the ego car was in when it drew level with the partner (step 7)."""
    return lane_of(float(interaction.states[PASS_STEP - 1, 0]))


def early_shift(interaction: Interaction, early_steps: int) -> float:
    """The ego car's lateral displacement after ``early_steps`` steps (it starts at x = 0)."""
    return float(interaction.states[early_steps - 1, 0])


# The partners, in the words of the paper. A strategy is a lane: LEFT, MIDDLE or RIGHT.
def dynamics1(lane: int, interaction: Interaction, rng: np.random.Generator) -> int:
    """Merges into the lane where the ego agent most recently passed."""
    return passing_lane(interaction)


def dynamics2(lane: int, interaction: Interaction, rng: np.random.Generator, *,
              early_steps: int, threshold: float) -> int:
    """Merges to the far right lane if the ego agent moved to the left early in the interaction."""
    # The paper is silent otherwise; like the new partner, it then merges into the ego's lane
    # (where it passed). A fixed side lane would let the ego car stay in the middle for free,
    # and there would be nothing to influence.
    if early_shift(interaction, early_steps) <= -threshold:
        return RIGHT
    return passing_lane(interaction)


def dynamics3(lane: int, interaction: Interaction, rng: np.random.Generator) -> int:
    """Cycles through the lanes (left, middle, right, left, ...) without reacting to the ego agent."""
    return LEFT if lane == RIGHT else lane + 1


def new_partner(lane: int, interaction: Interaction, rng: np.random.Generator, *,
                early_steps: int, threshold: float) -> int:
    """Merges to the far left lane if the ego agent moves to the right early; otherwise into the ego's lane."""
    if early_shift(interaction, early_steps) >= threshold:
        return LEFT
    return passing_lane(interaction)


RULES = {"dynamics1": dynamics1, "dynamics2": dynamics2, "dynamics3": dynamics3, "new": new_partner}

_ROAD = (70, 70, 76)
_GRASS = (196, 214, 184)
_EGO = (40, 160, 70)
_PARTNER = (130, 60, 170)
_WHITE = (235, 235, 235)


class DrivingEnv(PartnerEnv):
    """The paper's Driving environment (see the module docstring for geometry and timing).

    Args:
        partners, switch_prob, render_mode: see :class:`rili.envs.core.PartnerEnv`.
        max_steer: bound of the action, the lateral velocity (lane widths per step).
        cost_scale: cost per lane width of lateral travel.
        collision_penalty: extra cost of a collision (once per interaction).
        car_width: width of both cars, in (0.5, 1] lane widths: narrower, the ego car could
            straddle a lane line and never collide; wider, cars in neighbouring lanes would.
        early_steps: how many steps count as "early" for Dynamics 2 and the new partner
            (1-5: before the merge).
        early_threshold: lateral displacement after ``early_steps`` that counts as having
            moved left (or right); it must be reachable, at most early_steps x max_steer.

    Observation: (ego x, ego y, partner x, partner y). The partner's x is 0 (middle lane)
    until the merge at step 6, so the strategy is not observable before it matters.
    Action: the ego car's lateral velocity, in [-max_steer, max_steer].
    ``info["strategy"]``: one-hot of the merge lane (left, middle, right);
    ``info["collision"]``: whether the ego car has collided in this interaction.
    """

    strategy_dim = 3
    partner_obs = (2, 3)  # the partner car's x and y

    def __init__(
        self,
        partners=None,
        switch_prob: float = 0.01,
        render_mode: str | None = None,
        max_steer: float = 0.25,
        cost_scale: float = 30.0,
        collision_penalty: float = 100.0,
        car_width: float = 0.8,
        early_steps: int = 3,
        early_threshold: float = 0.3,
    ) -> None:
        max_steer, cost_scale, collision_penalty = float(max_steer), float(cost_scale), float(collision_penalty)
        car_width, early_threshold = float(car_width), float(early_threshold)
        if not 0 < max_steer < math.inf:
            raise ValueError(f"max_steer must be positive and finite, got {max_steer}")
        if not 0 <= cost_scale < math.inf:
            raise ValueError(f"cost_scale must be non-negative and finite, got {cost_scale}")
        if not 0 <= collision_penalty < math.inf:
            raise ValueError(f"collision_penalty must be non-negative and finite, got {collision_penalty}")
        if not 0.5 < car_width <= 1.0:
            raise ValueError(
                f"car_width must lie in (0.5, 1] lane widths, got {car_width}: narrower, the ego car "
                "could straddle a lane line and never collide; wider, neighbouring lanes would collide"
            )
        if int(early_steps) != early_steps or not 1 <= early_steps < MERGE_STEP:
            raise ValueError(
                f"early_steps must be an integer in 1..{MERGE_STEP - 1} (before the merge), got {early_steps}"
            )
        early_steps = int(early_steps)
        if not 0 < early_threshold <= early_steps * max_steer:
            raise ValueError(
                f"early_threshold must lie in (0, early_steps x max_steer] = (0, {early_steps * max_steer:g}] "
                f"(reachable early), got {early_threshold}"
            )
        self.max_steer = max_steer
        self.cost_scale = cost_scale
        self.collision_penalty = collision_penalty
        self.car_width = car_width
        self.early_steps = early_steps
        self.early_threshold = early_threshold
        self.x_max = ROAD_HALF_WIDTH - car_width / 2  # the ego car's centre keeps it on the road
        self.horizon = HORIZON
        low = np.array([-ROAD_HALF_WIDTH, 0.0, -ROAD_HALF_WIDTH, START_GAP], dtype=np.float32)
        high = np.array([ROAD_HALF_WIDTH, EGO_SPEED * HORIZON, ROAD_HALF_WIDTH,
                         START_GAP + PARTNER_SPEED * HORIZON], dtype=np.float32)
        self.observation_space = spaces.Box(low, high, dtype=np.float32)
        self.action_space = spaces.Box(-max_steer, max_steer, shape=(1,), dtype=np.float32)
        self._obs = np.zeros(4, dtype=np.float64)  # reused: the base class copies what it keeps
        self._x = 0.0
        self._partner_x = 0.0
        self._crashed = False
        super().__init__(partners, switch_prob, render_mode)

    def builtin_partners(self) -> dict[str, Dynamics]:
        early = {"early_steps": self.early_steps, "threshold": self.early_threshold}
        return {
            "dynamics1": dynamics1,
            "dynamics2": partial(dynamics2, **early),
            "dynamics3": dynamics3,
            "new": partial(new_partner, **early),
        }

    def initial_strategy(self, rng: np.random.Generator) -> int:
        return LANES[int(rng.integers(len(LANES)))]

    def strategy_vector(self, strategy: int) -> np.ndarray:
        vector = np.zeros(3)
        vector[strategy - LEFT] = 1.0
        return vector

    def begin_interaction(self) -> np.ndarray:
        self._x = 0.0
        self._partner_x = MIDDLE * LANE_WIDTH
        self._crashed = False
        self._obs[:] = (0.0, 0.0, self._partner_x, START_GAP)
        return self._obs

    def advance(self, action: np.ndarray) -> tuple[np.ndarray, float]:
        t = self._t + 1  # the step being taken, 1..H
        before = self._x
        x = min(max(before + float(action[0]), -self.x_max), self.x_max)
        self._x = x
        # The cost is the distance actually travelled: pushing against the road edge is free.
        reward = 0.0 - self.cost_scale * abs(x - before)  # 0.0 - ...: no -0.0 rewards
        if t == MERGE_STEP:
            self._partner_x = self._strategy * LANE_WIDTH
        if ALONGSIDE[0] <= t <= ALONGSIDE[-1] and not self._crashed and abs(x - self._partner_x) < self.car_width:
            self._crashed = True
            reward -= self.collision_penalty
        obs = self._obs
        obs[0] = x
        obs[1] = EGO_SPEED * t
        obs[2] = self._partner_x
        obs[3] = START_GAP + PARTNER_SPEED * t
        return obs, reward

    def _info(self) -> dict:
        info = super()._info()
        info["collision"] = self._crashed
        return info

    def render_frame(self) -> np.ndarray:
        # The road runs left to right; the driver's left (negative x) is drawn at the top.
        length = EGO_SPEED * HORIZON
        canvas = Canvas(size=640, xlim=(-1.5, length + 1.5), ylim=(-1.9, 2.3), background=_GRASS)
        canvas.rect((-1.5, -ROAD_HALF_WIDTH), (length + 1.5, ROAD_HALF_WIDTH), fill=_ROAD)
        for edge in (-ROAD_HALF_WIDTH, ROAD_HALF_WIDTH):
            canvas.line((-1.5, edge), (length + 1.5, edge), _WHITE)
        for divider in (-0.5 * LANE_WIDTH, 0.5 * LANE_WIDTH):
            for start in np.arange(-1.5, length + 1.5, 1.0):
                canvas.line((start, divider), (start + 0.5, divider), _WHITE, width=1)
        obs = self._obs
        canvas.path([(s[1], -s[0]) for s in self._states[: self._t]], start=(0.0, 0.0), color=_EGO)
        self._draw_car(canvas, obs[2], obs[3], _PARTNER)
        self._draw_car(canvas, obs[0], obs[1], _EGO)
        caption = (f"interaction {self.interaction_index}  partner {self._partner}  step {self._t}  "
                   f"merges {LANE_NAMES[self._strategy]}")
        canvas.text(caption + ("  COLLISION" if self._crashed else ""))
        return canvas.array()

    def _draw_car(self, canvas: Canvas, x: float, y: float, color: tuple[int, int, int]) -> None:
        half_w = self.car_width / 2
        canvas.rect((y - CAR_LENGTH / 2, -x - half_w), (y + CAR_LENGTH / 2, -x + half_w), fill=color)
