"""Handover: a robot hands an object to a person whose hand moves in response to the last handover.

A partner environment written as a user of rili writes one (docs/your-own-task.md walks through it). The
robot's gripper starts every interaction at (0, 0) and moves by a 2-D displacement each step; the person's
hand waits on the line y = 1 at a position x in [-1, 1], the partner's latent strategy, which the robot never
sees. Each step's reward is minus the gripper's distance to the hand (times ``reward_unit``). After each
handover the person moves their hand for the next one by their own rule:

- ``reach``: half-way towards where the gripper ended (the robot can lead the hand where it likes);
- ``shy``: 0.4 away from where the gripper ended, on the side the hand already is (a robot that ends just
  beside the hand pushes it away; one that ends on the hand's far side pulls it back);
- ``sweep``: 0.3 to the right each time whatever the robot does, from the right end back to the left;
- ``mirror`` (held out of training, for RILI-Transfer): to the mirror image of where the gripper ended.

Try it::

    rili check examples.handover:HandoverEnv
    rili train examples.handover:HandoverEnv rili --interactions 3000 --out runs/handover-rili
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from rili.envs import Interaction, PartnerEnv

START = np.array([0.0, 0.0])
HAND_Y = 1.0


def _bounce(x: float) -> float:
    """x folded back into [-1, 1] at its ends, as a hand that reaches an end turns back."""
    x = (x + 1.0) % 4.0 - 1.0
    return 2.0 - x if x > 1.0 else x


def reach(x: float, interaction: Interaction, rng: np.random.Generator) -> float:
    """Moves half-way towards where the gripper ended."""
    end = float(np.clip(interaction.states[-1][0], -1.0, 1.0))
    return x + 0.5 * (end - x)


def shy(x: float, interaction: Interaction, rng: np.random.Generator) -> float:
    """Moves 0.4 away from where the gripper ended (turning back at the ends of the line)."""
    end = float(interaction.states[-1][0])
    return _bounce(x + 0.4 if x >= end else x - 0.4)


def sweep(x: float, interaction: Interaction, rng: np.random.Generator) -> float:
    """Moves 0.3 to the right whatever the robot does; past the right end it starts again at the left."""
    return x + 0.3 if x + 0.3 <= 1.0 else x + 0.3 - 2.0


def mirror(x: float, interaction: Interaction, rng: np.random.Generator) -> float:
    """Moves to the mirror image of where the gripper ended."""
    return -float(np.clip(interaction.states[-1][0], -1.0, 1.0))


class HandoverEnv(PartnerEnv):
    """The handover task (see the module docstring).

    Args:
        horizon: steps per handover (H).
        max_move: bound of each coordinate of the gripper's displacement per step.
        reward_unit: multiplies every reward (1: a reward of minus the distance, about -1 a step); rili's
            default recipe learns the same at any unit, which ``reward_unit`` lets you check.
        partners, switch_prob, render_mode: see :class:`rili.envs.PartnerEnv`.

    Observation: the gripper's (x, y). Action: its displacement. ``info["strategy"]``: the hand's x.
    """

    strategy_dim = 1
    default_partners = ("reach", "shy", "sweep")
    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(self, partners=None, switch_prob: float = 0.01, render_mode: str | None = None,
                 horizon: int = 5, max_move: float = 0.3, reward_unit: float = 1.0) -> None:
        if int(horizon) < 1 or max_move <= 0 or reward_unit <= 0:
            raise ValueError(f"horizon >= 1, max_move > 0 and reward_unit > 0, got {horizon}, {max_move}, "
                             f"{reward_unit}")
        self.horizon = int(horizon)
        self.reward_unit = float(reward_unit)
        reach_far = self.horizon * float(max_move)
        self.observation_space = spaces.Box(-reach_far, reach_far, shape=(2,), dtype=np.float32)
        self.action_space = spaces.Box(-max_move, max_move, shape=(2,), dtype=np.float32)
        super().__init__(partners, switch_prob, render_mode)

    def builtin_partners(self):
        return {"reach": reach, "shy": shy, "sweep": sweep, "mirror": mirror}

    def initial_strategy(self, rng: np.random.Generator) -> float:
        return float(rng.uniform(-1.0, 1.0))

    def strategy_vector(self, x: float) -> np.ndarray:
        return np.array([x])

    def begin_interaction(self) -> np.ndarray:
        self._gripper = START.copy()
        return self._gripper.copy()

    def advance(self, action: np.ndarray) -> tuple[np.ndarray, float]:
        self._gripper = self._gripper + action
        distance = float(np.hypot(self._gripper[0] - self.strategy, self._gripper[1] - HAND_Y))
        return self._gripper.copy(), -self.reward_unit * distance

    def render_frame(self) -> np.ndarray:
        from rili.envs.drawing import Canvas

        canvas = Canvas(extent=1.6)
        canvas.line((-1.0, HAND_Y), (1.0, HAND_Y), color=(150, 150, 150))
        canvas.path(self._states[: self._t], start=tuple(START), color=(40, 160, 70))
        canvas.dot((self.strategy, HAND_Y), 0.08, fill=(200, 120, 60))
        canvas.dot(self._gripper if self._t else START, 0.06, fill=(40, 160, 70))
        canvas.text(f"handover {self.interaction_index}  person {self.partner}  step {self._t}")
        return canvas.array()
