"""Robot: a simulated Franka Panda reaches for the goal its hidden partner has chosen.

Frame (metres): the robot's base sits at the origin on the table top (``z = 0``); ``+x``
points forward, away from the robot and across the table, ``+y`` to the robot's left,
``+z`` up. Three goals lie on the table in a row in front of the robot:

    ===========  =====  ====================
    index        name   position (x, y, z)
    ===========  =====  ====================
    0            left   (0.55,  0.25, 0.05)
    1            middle (0.55,  0.00, 0.05)
    2            right  (0.55, -0.25, 0.05)
    ===========  =====  ====================

"Left" and "right" are as seen from the robot (``+y`` is left). The ego agent commands its
end effector (EE, the point between the fingertips: the URDF's ``panda_grasptarget``) by a
3-D displacement per step, in ``[-max_speed, max_speed]^3``; the EE target is clamped to
the workspace box ``WORKSPACE_LOW .. WORKSPACE_HIGH`` above the table, and every
interaction starts at ``HOME = (0.45, 0, 0.35)``.

The arm is driven kinematically, not simulated: each step runs pybullet's inverse
kinematics to the EE target and sets the joints there (``resetJointState``), so a step is
cheap, deterministic and needs no ``stepSimulation``. The observation is the EE position
the arm actually reached (forward kinematics; within about a millimetre of the target).

The partner's latent strategy is the index of its chosen goal. The reward each step is
``-100 x`` the distance from the EE to the partner's goal, plus ``bonus`` whenever the
partner's goal is its *bonus goal*: the right goal for Dynamics 1-3, the middle one for the
new partner (the paper's Simulations section). Between interactions the partner picks its
next goal by its latent dynamics; the cycling partners go left -> middle -> right -> left.
"""

from __future__ import annotations

import math
from functools import partial
from typing import Mapping, Union

import numpy as np
import pybullet
import pybullet_data
from gymnasium import spaces
from PIL import Image, ImageDraw

from rili.envs.core import Dynamics, Interaction, PartnerEnv

GOAL_NAMES = ("left", "middle", "right")
LEFT, MIDDLE, RIGHT = 0, 1, 2
GOALS = np.array([[0.55, 0.25, 0.05], [0.55, 0.0, 0.05], [0.55, -0.25, 0.05]])
HOME = (0.45, 0.0, 0.35)
WORKSPACE_LOW = (0.3, -0.4, 0.05)  # z = 0.05: the EE stays above the table top
WORKSPACE_HIGH = (0.7, 0.4, 0.6)

# The goal that earns the bonus, per built-in partner (the paper: right for Dynamics 1-3,
# middle for the new partner). Partners of your own default to the right goal.
DEFAULT_BONUS_GOALS = {"dynamics1": RIGHT, "dynamics2": RIGHT, "dynamics3": RIGHT, "new": MIDDLE}

PANDA_URDF = "franka_panda/panda.urdf"
EE_LINK = 11  # panda_grasptarget
ARM_JOINTS = tuple(range(7))
# The posture IK starts from when it finds the home configuration: elbow up, hand down.
SEED_POSTURE = (0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.785)
FINGER_OPENING = 0.04
IK_ITERATIONS = 50  # measured: < 1 mm from the target over the workspace, ~0.25 ms
IK_THRESHOLD = 1e-5
OBS_MARGIN = 0.01  # the observation box is the workspace plus room for IK's small error
TIE = 1e-3  # metres: distances this close count as equal (IK is good to about a millimetre)

GoalSpec = Union[int, str]


def next_goal(goal: int) -> int:
    """The next goal in the cycle left -> middle -> right -> left."""
    return (goal + 1) % len(GOAL_NAMES)


# The partners, in the words of the paper. ``interaction.states[-1]`` is where the EE ended.
def dynamics1(goal: int, interaction: Interaction, rng: np.random.Generator, *, goals: np.ndarray) -> int:
    """Changes its goal to move away from the robot's end effector: the goal farthest from where it ended."""
    distances = np.linalg.norm(goals - interaction.states[-1][:3], axis=1)
    farthest = np.flatnonzero(distances >= distances.max() - TIE)
    # A tie (the EE ended midway) keeps the current goal if it is among the farthest, else
    # the leftmost of them: the partner has no reason to move.
    return goal if goal in farthest else int(farthest[0])


def dynamics2(goal: int, interaction: Interaction, rng: np.random.Generator, *, goals: np.ndarray) -> int:
    """Keeps the same goal if the robot moves to the left of that goal (ends with a larger y), else the next goal."""
    return goal if interaction.states[-1][1] > goals[goal][1] else next_goal(goal)


def dynamics3(goal: int, interaction: Interaction, rng: np.random.Generator) -> int:
    """Cycles through the goals (left, middle, right) without responding to the robot."""
    return next_goal(goal)


def new_partner(goal: int, interaction: Interaction, rng: np.random.Generator, *, height: float) -> int:
    """Keeps the same goal if the robot ends the interaction with its end effector below ``height``, else the next
    goal."""
    return goal if interaction.states[-1][2] < height else next_goal(goal)


RULES = {"dynamics1": dynamics1, "dynamics2": dynamics2, "dynamics3": dynamics3, "new": new_partner}


def _goal_index(value: GoalSpec, where: str) -> int:
    if isinstance(value, str) and value in GOAL_NAMES:
        return GOAL_NAMES.index(value)
    if isinstance(value, (int, np.integer)) and not isinstance(value, bool) and 0 <= value < len(GOAL_NAMES):
        return int(value)
    raise ValueError(f"{where} must be a goal index 0, 1, 2 or one of {', '.join(GOAL_NAMES)}; got {value!r}")


class RobotEnv(PartnerEnv):
    """The paper's Robot environment (see the module docstring).

    Args:
        max_speed: bound of each coordinate of the action, the EE displacement per step (m).
        horizon: steps per interaction (H).
        bonus: reward added each step while the partner's goal is its bonus goal; the default
            20 equals the cost of being 0.2 m from the goal, enough that steering the partner
            to its bonus goal beats merely following it (0 turns the bonus off).
        bonus_goals: the bonus goal (index or ``"left"``/``"middle"``/``"right"``) per partner
            name, built-in or in the pool; missing names keep ``DEFAULT_BONUS_GOALS``. A pool
            entry that names a built-in rule takes that rule's bonus goal; partners of your
            own default to the right goal.
        height_threshold: the new partner keeps its goal when the EE ends below this height
            (m); it must lie strictly inside the workspace's z range.
        partners, switch_prob, render_mode: see :class:`rili.envs.core.PartnerEnv`.

    Observation: the EE position (x, y, z). Action: the EE displacement, in
    ``[-max_speed, max_speed]^3``. ``info["strategy"]``: the position of the partner's goal.
    A partner rule of your own maps a goal index (0, 1, 2) to the next one.

    Each environment owns its own pybullet physics client (DIRECT mode), so several can live
    in one process; ``close()`` disconnects it.
    """

    strategy_dim = 3
    goals = GOALS
    home = HOME

    def __init__(
        self,
        partners=None,
        switch_prob: float = 0.01,
        render_mode: str | None = None,
        max_speed: float = 0.1,
        horizon: int = 10,
        bonus: float = 20.0,
        bonus_goals: Mapping[str, GoalSpec] | None = None,
        height_threshold: float = 0.2,
    ) -> None:
        max_speed = float(max_speed)
        if not (math.isfinite(max_speed) and max_speed > 0):
            raise ValueError(f"max_speed must be positive and finite (m per step), got {max_speed}")
        if int(horizon) < 1:
            raise ValueError(f"horizon must be at least 1, got {horizon}")
        bonus = float(bonus)
        if not math.isfinite(bonus):
            raise ValueError(f"bonus must be a finite number, got {bonus}")
        height_threshold = float(height_threshold)
        if not WORKSPACE_LOW[2] < height_threshold < WORKSPACE_HIGH[2]:
            raise ValueError(
                f"height_threshold must lie strictly between {WORKSPACE_LOW[2]} and {WORKSPACE_HIGH[2]} "
                f"(the workspace's z range), got {height_threshold}"
            )
        if bonus_goals is not None and not isinstance(bonus_goals, Mapping):
            raise ValueError(f"bonus_goals must be a dict partner name -> goal, got {type(bonus_goals).__name__}")
        user_bonus = {name: _goal_index(g, f"bonus_goals[{name!r}]") for name, g in (bonus_goals or {}).items()}

        self.max_speed = max_speed
        self.horizon = int(horizon)
        self.bonus = bonus
        self.height_threshold = height_threshold
        self._low = np.array(WORKSPACE_LOW)
        self._high = np.array(WORKSPACE_HIGH)
        self.observation_space = spaces.Box(
            (self._low - OBS_MARGIN).astype(np.float32), (self._high + OBS_MARGIN).astype(np.float32), dtype=np.float32
        )
        self._obs_low = self.observation_space.low.astype(np.float64)
        self._obs_high = self.observation_space.high.astype(np.float64)
        self.action_space = spaces.Box(-max_speed, max_speed, shape=(3,), dtype=np.float32)
        # Made once, so the pool's built-in entries are these very objects (see below).
        self._builtin: dict[str, Dynamics] = {
            "dynamics1": partial(dynamics1, goals=self.goals),
            "dynamics2": partial(dynamics2, goals=self.goals),
            "dynamics3": dynamics3,
            "new": partial(new_partner, height=height_threshold),
        }
        super().__init__(partners, switch_prob, render_mode)

        unknown = set(user_bonus) - set(RULES) - set(self.partners)
        if unknown:
            raise ValueError(
                f"bonus_goals names unknown partners {sorted(unknown)}; accepted: the built-in "
                f"{', '.join(RULES)} and the pool's {', '.join(self.partners)}"
            )
        merged = {**DEFAULT_BONUS_GOALS, **user_bonus}
        builtin_name = {id(rule): name for name, rule in self._builtin.items()}
        self._bonus_goals = {
            name: merged.get(name, merged.get(builtin_name.get(id(rule)), RIGHT))
            for name, rule in self.partners.items()
        }

        self._client: int | None = pybullet.connect(pybullet.DIRECT)
        # Without a renderer the arm needs neither meshes nor collision shapes: loading then
        # takes ~4 ms instead of ~100 ms, and the kinematics are the same.
        flags = pybullet.URDF_IGNORE_COLLISION_SHAPES
        if render_mode is None:
            flags |= pybullet.URDF_IGNORE_VISUAL_SHAPES
        self._robot = pybullet.loadURDF(
            f"{pybullet_data.getDataPath()}/{PANDA_URDF}", useFixedBase=True, flags=flags, physicsClientId=self._client
        )
        for joint in (9, 10):  # fingers open, for the look of it
            pybullet.resetJointState(self._robot, joint, FINGER_OPENING, physicsClientId=self._client)
        self._home_q = self._solve_home()
        self._target = np.array(HOME)
        self._goal_xyz = tuple(self.goals[0])
        self._bonus_now = 0.0
        self._ee = HOME
        self._scene: dict | None = None  # render-only bodies, made at the first render

    # ---------------------------------------------------------------- hooks
    def builtin_partners(self) -> dict[str, Dynamics]:
        return dict(self._builtin)

    def initial_strategy(self, rng: np.random.Generator) -> int:
        return int(rng.integers(len(GOAL_NAMES)))

    def strategy_vector(self, strategy: int) -> np.ndarray:
        return self.goals[strategy]

    def begin_interaction(self) -> np.ndarray:
        if self._client is None:
            raise RuntimeError("this RobotEnv is closed; make a new one")
        goal = self._strategy
        if not isinstance(goal, (int, np.integer)) or isinstance(goal, bool) or not 0 <= goal < len(GOAL_NAMES):
            raise ValueError(f"partner {self._partner!r} chose goal {goal!r}; goals are the indices 0, 1, 2")
        self._strategy = goal = int(goal)
        self._goal_xyz = tuple(self.goals[goal])
        self._bonus_now = self.bonus if goal == self.bonus_goal else 0.0
        for joint, q in zip(ARM_JOINTS, self._home_q):
            pybullet.resetJointState(self._robot, joint, q, physicsClientId=self._client)
        self._target = np.array(HOME)
        return self._measure()

    def advance(self, action: np.ndarray) -> tuple[np.ndarray, float]:
        target = self._target
        np.clip(target + action, self._low, self._high, out=target)
        client, robot = self._client, self._robot
        q = pybullet.calculateInverseKinematics(
            robot, EE_LINK, target.tolist(),
            maxNumIterations=IK_ITERATIONS, residualThreshold=IK_THRESHOLD, physicsClientId=client,
        )
        for joint in ARM_JOINTS:
            pybullet.resetJointState(robot, joint, q[joint], physicsClientId=client)
        obs = self._measure()
        gx, gy, gz = self._goal_xyz
        distance = math.sqrt((obs[0] - gx) ** 2 + (obs[1] - gy) ** 2 + (obs[2] - gz) ** 2)
        return obs, -100.0 * distance + self._bonus_now

    def render_frame(self) -> np.ndarray:
        client = self._client
        if client is None:
            raise RuntimeError("this RobotEnv is closed; make a new one")
        if self._scene is None:
            self._scene = self._build_scene()
        scene = self._scene
        for index, body in enumerate(scene["goals"]):
            color = (0.55, 0.25, 0.7, 1.0) if index == self._strategy else (0.72, 0.72, 0.72, 1.0)
            pybullet.changeVisualShape(body, -1, rgbaColor=color, physicsClientId=client)
        pybullet.resetBasePositionAndOrientation(scene["ee"], self._ee, (0, 0, 0, 1), physicsClientId=client)
        size = scene["size"]
        _, _, rgba, _, _ = pybullet.getCameraImage(
            size, size, scene["view"], scene["projection"], renderer=pybullet.ER_TINY_RENDERER,
            lightDirection=(-1.0, 1.0, 2.0), physicsClientId=client,
        )
        frame = np.asarray(rgba, dtype=np.uint8).reshape(size, size, 4)[:, :, :3]
        image = Image.fromarray(np.ascontiguousarray(frame))
        bonus = GOAL_NAMES[self.bonus_goal] if self._partner is not None else "-"
        ImageDraw.Draw(image).text(
            (4, 3), f"interaction {self.interaction_index}  {self._partner}  step {self._t}\nbonus goal: {bonus}",
            fill=(30, 30, 30),
        )
        return np.asarray(image)

    # --------------------------------------------------------------- public
    @property
    def bonus_goal(self) -> int:
        """Index of the current partner's bonus goal (for evaluation; never observed)."""
        return self._bonus_goals.get(self._partner, RIGHT)

    @property
    def bonus_goals(self) -> dict[str, int]:
        """The bonus goal of every partner in the pool (name -> goal index)."""
        return dict(self._bonus_goals)

    @property
    def ee_target(self) -> np.ndarray:
        """Where the EE is commanded to be: the clamped sum of this interaction's actions."""
        return self._target.copy()

    def close(self) -> None:
        """Disconnect this environment's pybullet client (safe to call twice)."""
        client, self._client = getattr(self, "_client", None), None
        if client is not None:
            try:
                pybullet.disconnect(physicsClientId=client)
            except pybullet.error:
                pass  # already gone (e.g. at interpreter exit)
        self._t = self.horizon  # step() now asks for reset(), which refuses
        super().close()

    def __del__(self) -> None:
        # Envs dropped without close() would otherwise hold their physics client forever.
        try:
            self.close()
        except Exception:
            pass

    # -------------------------------------------------------------- helpers
    def _measure(self) -> np.ndarray:
        """The EE position the arm reached, clipped into the observation box."""
        ee = pybullet.getLinkState(self._robot, EE_LINK, computeForwardKinematics=True, physicsClientId=self._client)[4]
        self._ee = ee
        obs = np.array(ee)
        return np.clip(obs, self._obs_low, self._obs_high, out=obs)

    def _solve_home(self) -> tuple[float, ...]:
        """The arm's joint angles with the EE at HOME, found once from SEED_POSTURE."""
        for joint, q in zip(ARM_JOINTS, SEED_POSTURE):
            pybullet.resetJointState(self._robot, joint, q, physicsClientId=self._client)
        q = pybullet.calculateInverseKinematics(
            self._robot, EE_LINK, HOME, maxNumIterations=200, residualThreshold=1e-8, physicsClientId=self._client
        )
        return tuple(q[joint] for joint in ARM_JOINTS)

    def _build_scene(self) -> dict:
        """The table, the three goals and an EE marker (visual only), and the camera."""
        client = self._client

        def visual(shape: int, position, **kwargs) -> int:
            vis = pybullet.createVisualShape(shape, physicsClientId=client, **kwargs)
            return pybullet.createMultiBody(0, -1, vis, basePosition=position, physicsClientId=client)

        visual(pybullet.GEOM_BOX, (0.35, 0.0, -0.01), halfExtents=(0.45, 0.6, 0.01), rgbaColor=(0.8, 0.7, 0.55, 1))
        goals = [visual(pybullet.GEOM_SPHERE, tuple(g), radius=0.045, rgbaColor=(0.72, 0.72, 0.72, 1))
                 for g in self.goals]
        ee = visual(pybullet.GEOM_SPHERE, HOME, radius=0.02, rgbaColor=(0.2, 0.65, 0.3, 1))
        # From behind the robot's right shoulder, so the robot's left is the image's left.
        view = pybullet.computeViewMatrixFromYawPitchRoll((0.4, 0.0, 0.25), 1.6, -60, -35, 0, 2, physicsClientId=client)
        projection = pybullet.computeProjectionMatrixFOV(50, 1.0, 0.1, 5.0, physicsClientId=client)
        return {"goals": goals, "ee": ee, "view": view, "projection": projection, "size": 240}
