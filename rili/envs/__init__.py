"""Partner environments on the Gymnasium API, registered as ``rili/<Name>-v0``."""

from __future__ import annotations

import gymnasium as gym

from rili.envs.core import Dynamics, Interaction, PartnerEnv

# Short names (used by the CLI and the agents) -> Gymnasium ids and entry points.
ENVIRONMENTS = {
    "circle": ("rili/Circle-v0", "rili.envs.circle:CircleEnv"),
    "circle-n": ("rili/CircleN-v0", "rili.envs.circle:CircleNEnv"),
    "driving": ("rili/Driving-v0", "rili.envs.driving:DrivingEnv"),
    "robot": ("rili/Robot-v0", "rili.envs.robot:RobotEnv"),
    "tower": ("rili/Tower-v0", "rili.envs.tower:TowerEnv"),
}

for _env_id, _entry in ENVIRONMENTS.values():
    if _env_id not in gym.registry:
        gym.register(id=_env_id, entry_point=_entry)


def env_id(name: str) -> str:
    """The Gymnasium id of a short name (``"circle"``) or an id (``"rili/Circle-v0"``)."""
    ids = {env_id for env_id, _ in ENVIRONMENTS.values()}
    if name in ids:
        return name
    key = name.lower()
    if key not in ENVIRONMENTS:
        raise ValueError(f"unknown environment {name!r}; accepted: {', '.join(ENVIRONMENTS)} "
                         f"(or their ids {', '.join(sorted(ids))})")
    return ENVIRONMENTS[key][0]


def make(name: str, **kwargs) -> PartnerEnv:
    """Make an environment by short name or id, *unwrapped* (agents step it in a hot loop).

    ``gymnasium.make("rili/Circle-v0", ...)`` gives the same environment inside Gymnasium's
    checking wrappers.
    """
    return gym.make(env_id(name), disable_env_checker=True, **kwargs).unwrapped


__all__ = ["ENVIRONMENTS", "Dynamics", "Interaction", "PartnerEnv", "env_id", "make"]
