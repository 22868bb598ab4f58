"""Tower: the paper's user study, a robot that passes four blocks and a human who stacks them.

Four coloured blocks (``BLOCK_NAMES``: yellow, red, green, purple) lie on a table between
the robot and the human. In one interaction (H = 1) the robot pushes each block some way
towards the human, and then the human builds a tower from them, by their own *building
rule*: where the closest block goes, where the second closest goes, and so on. The robot has
a desired tower in mind (``target``) that the human is never told; it is rewarded -200 for
each tower position whose block differs from the target (0 at best, -800 at worst), as in
the paper's user study.

The partner's latent strategy is that building rule, written as a *fill order*: a tuple of
the 4 tower positions (0 = bottom .. 3 = top) that the closest, second closest, third and
farthest block go to. The simulated humans keep their rule from interaction to interaction
(a person keeps their rule), so the robot influences the tower, not the rule: it must find
out which rule the current partner follows and arrange the blocks for it.

``build_tower`` and ``tower_reward`` are pure functions so that an app in which a real person
builds the tower can score it exactly as the simulation does.
"""

from __future__ import annotations

from functools import partial
from typing import Any, Sequence

import numpy as np
from gymnasium import spaces

from rili.envs.core import Dynamics, Interaction, PartnerEnv
from rili.envs.drawing import Canvas

BLOCK_NAMES = ("yellow", "red", "green", "purple")
"""The blocks, by index (0..3)."""

BLOCK_COLORS = ((235, 190, 30), (205, 45, 45), (45, 155, 70), (130, 60, 170))
"""RGB colour of each block, in the order of ``BLOCK_NAMES``."""

N_BLOCKS = len(BLOCK_NAMES)
REWARD_PER_WRONG_BLOCK = -200.0
DEFAULT_TARGET = (0, 1, 2, 3)  # yellow, red, green, purple, bottom to top
DEFAULT_CLOSENESS = 0.1

# The building rules of the built-in simulated humans, as fill orders (see the module
# docstring). The first four are the paper's trained dynamics (bottom up, top down and two
# variations of middle out); ends-in is the user study's new dynamics.
FILL_ORDERS: dict[str, tuple[int, ...]] = {
    "bottom-up": (0, 1, 2, 3),  # the closest block at the bottom, the farthest at the top
    "top-down": (3, 2, 1, 0),  # the closest block at the top
    "middle-out-a": (1, 2, 0, 3),  # the two closest in the middle (lower middle first), then bottom, top
    "middle-out-b": (2, 1, 3, 0),  # the two closest in the middle (upper middle first), then top, bottom
    "ends-in": (0, 3, 1, 2),  # the closest at the bottom, the next at the top, then inwards
}


def keep_rule(
    order: Any, interaction: Interaction | None, rng: np.random.Generator, *, fill_order: tuple[int, ...]
) -> tuple[int, ...]:
    """Keeps building by the same rule, whatever the robot does (and from the first interaction on)."""
    return fill_order


def _as_block(value: Any, name: str) -> int:
    """A block given by index or colour name -> its index; ValueError naming ``name`` otherwise."""
    if isinstance(value, str):
        if value.lower() in BLOCK_NAMES:
            return BLOCK_NAMES.index(value.lower())
    elif isinstance(value, (int, np.integer)) and not isinstance(value, bool):
        return int(value)
    raise ValueError(f"{name} must list blocks as indices 0..3 or names {', '.join(BLOCK_NAMES)}, got {value!r}")


def check_permutation(values: Sequence[Any], name: str) -> tuple[int, ...]:
    """``values`` as a tuple of 4 ints forming a permutation of 0..3 (names allowed); else ValueError naming
    ``name``."""
    try:
        items = list(values)
    except TypeError:
        raise ValueError(f"{name} must be a permutation of 0..3, got {values!r}") from None
    order = tuple(_as_block(v, name) for v in items)
    if sorted(order) != list(range(N_BLOCKS)):
        raise ValueError(f"{name} must be a permutation of 0..3 (each of the {N_BLOCKS} used once), got {values!r}")
    return order


def build_tower(
    distances: Sequence[float],
    fill_order: Sequence[int],
    closeness: float,
    rng: np.random.Generator,
) -> tuple[int, ...]:
    """The tower a (simulated) human builds from the blocks; block indices, bottom to top.

    ``distances[b]`` is how far block ``b`` was pushed towards the human (fraction of the table
    depth, 1 = right at the human), so the largest distance is the block *closest to the
    human*. The human repeatedly takes the closest remaining block and puts it at the next
    position of ``fill_order``; among the remaining blocks whose distance is less than
    ``closeness`` short of the closest one's, they pick uniformly at random (people choose
    at random between blocks that lie close together). With ``closeness=0`` the build is
    deterministic: exact ties go to the lower block index.
    """
    d = [float(x) for x in distances]
    # Closest first; the sort is stable, so exact ties keep the lower block index first.
    ranked = sorted(range(len(d)), key=d.__getitem__, reverse=True)
    tower = [0] * len(d)
    for position in fill_order:
        best = d[ranked[0]]
        close = 1  # the closest block, and the ones right behind it within `closeness`
        while close < len(ranked) and best - d[ranked[close]] < closeness:
            close += 1
        tower[position] = ranked.pop(int(rng.random() * close) if close > 1 else 0)
    return tuple(tower)


def tower_reward(tower: Sequence[int], target: Sequence[int]) -> float:
    """The robot's reward for ``tower``: -200 for each position whose block differs from ``target``."""
    return REWARD_PER_WRONG_BLOCK * sum(1 for built, wanted in zip(tower, target) if built != wanted)


class TowerEnv(PartnerEnv):
    """The paper's user-study task, tower building (see the module docstring).

    Args:
        partners, switch_prob, render_mode: see :class:`rili.envs.core.PartnerEnv`. Built-in
            partners are the names of ``FILL_ORDERS``; the default pool is the four the robot
            trained with in the paper (bottom-up, top-down, middle-out-a, middle-out-b), and
            ``"ends-in"`` is the new partner.
        target: the robot's desired tower, bottom to top: a permutation of the 4 blocks
            (indices or colour names). Default yellow, red, green, purple.
        closeness: blocks whose distances differ by less than this are "close together" and
            the human chooses among them at random (in [0, 1]; 0 = a noiseless human). The
            default 0.1 (a tenth of the table) is our choice; the paper only says that
            participants decided randomly when blocks were close.
        observe_tower: also observe the tower built (see below). Default False: the robot
            learns from the reward alone, as in the paper.

    Action: how far the robot pushes each block towards the human, in [0, 1]^4 (fraction of
    the table depth; 1 = right at the human). Observation: the 4 block distances after the
    step; all zeros before it (the blocks at the robot's side). With ``observe_tower=True``
    16 more entries follow: the tower as a one-hot 4x4 grid flattened row by row, row = tower
    position (bottom first), column = block; all zeros before the step (no tower yet).
    Reward: ``tower_reward(tower, target)``, in {0, -200, ..., -800}.

    ``info["strategy"]``: the partner's fill order as 4 floats. ``info["tower"]``: the tower
    built (block indices, bottom to top) after the step; ``None`` before it.

    A partner of your own is any callable ``(fill_order, interaction, rng) -> fill_order``,
    called between interactions like every partner's dynamics, and once before the first
    interaction with ``fill_order=None, interaction=None`` to give the rule it starts with.
    For instance a person who starts bottom-up and, tiring of it, switches to top-down for
    good after some interactions (each one with probability 0.1)::

        def tiring(order, interaction, rng):
            if order is None:  # before the first interaction
                return FILL_ORDERS["bottom-up"]
            if rng.random() < 0.1:  # top-down stays top-down
                return FILL_ORDERS["top-down"]
            return order

        env = rili.make("tower", partners={"tiring": tiring, "td": "top-down"})

    Use the rng you are given (not state in the callable) so that seeding reproduces runs.
    """

    horizon = 1
    strategy_dim = N_BLOCKS
    fixed_strategies = True  # a person keeps their building rule
    default_partners = ("bottom-up", "top-down", "middle-out-a", "middle-out-b")

    def __init__(
        self,
        partners=None,
        switch_prob: float = 0.01,
        render_mode: str | None = None,
        target: Sequence[Any] = DEFAULT_TARGET,
        closeness: float = DEFAULT_CLOSENESS,
        observe_tower: bool = False,
    ) -> None:
        self.target = check_permutation(target, "target")
        closeness = float(closeness)
        if not 0.0 <= closeness <= 1.0:
            raise ValueError(f"closeness must lie in [0, 1] (a fraction of the table depth), got {closeness}")
        self.closeness = closeness
        self.observe_tower = bool(observe_tower)
        obs_dim = N_BLOCKS + (N_BLOCKS * N_BLOCKS if self.observe_tower else 0)
        # The tower is what the partner built: a decoder that reads it would read the reward off it.
        self.partner_obs = tuple(range(N_BLOCKS, obs_dim))
        self.observation_space = spaces.Box(0.0, 1.0, shape=(obs_dim,), dtype=np.float32)
        self.action_space = spaces.Box(0.0, 1.0, shape=(N_BLOCKS,), dtype=np.float32)
        self._fill: tuple[int, ...] = FILL_ORDERS["bottom-up"]
        self._checked: Any = None  # the last strategy validated
        self._distances = np.zeros(N_BLOCKS)
        self._tower: tuple[int, ...] | None = None
        self._reward: float | None = None
        super().__init__(partners, switch_prob, render_mode)

    def builtin_partners(self) -> dict[str, Dynamics]:
        return {name: partial(keep_rule, fill_order=order) for name, order in FILL_ORDERS.items()}

    def initial_strategy(self, rng: np.random.Generator) -> Any:
        # The partner has just been drawn: ask its rule what it starts with.
        return self._rule(None, None, rng)

    def strategy_vector(self, strategy: Any) -> np.ndarray:
        return np.array(strategy, dtype=np.float32)

    def begin_interaction(self) -> np.ndarray:
        strategy = self._strategy
        # A kept rule is the same tuple every time: check it once. Anything mutable, every time.
        if type(strategy) is not tuple or strategy is not self._checked:
            try:
                self._fill = check_permutation(strategy, "fill order")
            except ValueError as exc:
                raise ValueError(f"partner {self._partner!r} returned an invalid fill order: {exc}") from None
            self._checked = strategy
        self._distances = np.zeros(N_BLOCKS)
        self._tower = None
        self._reward = None
        return np.zeros(self.observation_space.shape[0])

    def advance(self, action: np.ndarray) -> tuple[np.ndarray, float]:
        self._distances = action
        tower = build_tower(action.tolist(), self._fill, self.closeness, self.np_random)
        self._tower = tower
        self._reward = tower_reward(tower, self.target)
        if not self.observe_tower:
            return action, self._reward  # a fresh array (clipped by the base class)
        obs = np.zeros(self.observation_space.shape[0])
        obs[:N_BLOCKS] = action
        for position, block in enumerate(tower):
            obs[N_BLOCKS + N_BLOCKS * position + block] = 1.0
        return obs, self._reward

    def _info(self) -> dict:
        info = super()._info()
        info["tower"] = self._tower
        return info

    # ------------------------------------------------------------ rendering
    def render_frame(self) -> np.ndarray:
        # World: the table is [0, 1.2] x [0, 1], robot edge at y = 0, human edge at y = 1;
        # the tower built and the target stand to its right.
        canvas = Canvas(xlim=(-0.05, 2.05), ylim=(-0.2, 1.25), size=420)
        ink, grey = (30, 30, 30), (120, 120, 120)
        canvas.rect((0.0, 0.0), (1.2, 1.0), fill=(222, 205, 175), outline=grey)
        side = 0.16
        for b in range(N_BLOCKS):
            x = 0.15 + 0.3 * b
            y = side / 2 + float(self._distances[b]) * (1.0 - side)  # at 1 it touches the human edge
            canvas.rect((x - side / 2, y - side / 2), (x + side / 2, y + side / 2), fill=BLOCK_COLORS[b], outline=ink)
        self._label(canvas, (0.6, 1.09), "human")
        self._label(canvas, (0.6, -0.09), "robot")
        self._stack(canvas, 1.35, self._tower, "built")
        self._stack(canvas, 1.75, self.target, "target")
        reward = "not built yet" if self._reward is None else f"reward {self._reward:.0f}"
        canvas.text(f"interaction {self.interaction_index}  partner {self._partner}  {reward}")
        return canvas.array()

    @staticmethod
    def _label(canvas: Canvas, center: Sequence[float], message: str) -> None:
        x, y = canvas.px(center)
        canvas.draw.text((x, y), message, fill=(30, 30, 30), anchor="mm")

    def _stack(self, canvas: Canvas, left: float, tower: Sequence[int] | None, title: str) -> None:
        size = 0.2
        for position in range(N_BLOCKS):
            lo = (left, position * size)
            hi = (left + size, (position + 1) * size)
            if tower is None:
                canvas.rect(lo, hi, fill=(245, 245, 245), outline=(190, 190, 190))
            else:
                canvas.rect(lo, hi, fill=BLOCK_COLORS[tower[position]], outline=(30, 30, 30))
        self._label(canvas, (left + size / 2, -0.09), title)
