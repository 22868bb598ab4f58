"""Partner environments on the Gymnasium API, registered as ``rili/<Name>-v0``.

An environment is named, everywhere rili takes one (``Agent``, the CLI, run directories, checkpoints), by:

- a built-in short name (``"circle"``) or its Gymnasium id (``"rili/Circle-v0"``);
- the Gymnasium id of any registered environment whose unwrapped env is a :class:`PartnerEnv`;
- an entry point ``"package.module:Class"`` of a :class:`PartnerEnv` subclass of your own.

:func:`env_id` turns any of these into the one name that run directories record, :func:`make` makes it.
"""

from __future__ import annotations

import importlib
import inspect
from typing import Any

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

ACCEPTED = (f"{', '.join(ENVIRONMENTS)}, a registered Gymnasium id of a PartnerEnv, "
            "or an entry point 'package.module:Class'")


def _is_entry_point(name: str) -> bool:
    module, sep, attr = name.partition(":")
    return bool(sep) and bool(module) and all(part.isidentifier() for part in [*module.split("."), *attr.split(".")])


def _load_entry_point(name: str) -> type:
    module_name, _, attr = name.partition(":")
    try:
        module = importlib.import_module(module_name)
    except Exception as exc:  # any import error of the user's module is the user's to read, in one line
        raise ValueError(f"environment {name!r}: module {module_name!r} does not import "
                         f"({type(exc).__name__}: {exc})") from None
    obj: Any = module
    for part in attr.split("."):
        if not hasattr(obj, part):
            raise ValueError(f"environment {name!r}: module {module_name!r} has no {attr!r}")
        obj = getattr(obj, part)
    if not (inspect.isclass(obj) and issubclass(obj, PartnerEnv)):
        raise ValueError(f"environment {name!r} is not a PartnerEnv subclass (got {obj!r}); "
                         "a partner environment subclasses rili.envs.PartnerEnv (docs/your-own-task.md)")
    return obj


def entry_point(cls: type) -> str:
    """The entry point ``"module:Class"`` of an environment class."""
    return f"{cls.__module__}:{cls.__qualname__}"


def env_id(env: str | PartnerEnv) -> str:
    """The name a run records for ``env``: the Gymnasium id of a built-in (from its short name, id or entry
    point), the id of another registered environment, or the entry point of a class (or of an instance's class)."""
    if isinstance(env, gym.Env):
        return env_id(entry_point(type(env.unwrapped)))
    if not isinstance(env, str):
        raise ValueError(f"an environment is a name or a PartnerEnv, got {type(env).__name__}; accepted: {ACCEPTED}")
    builtin = {key: ids for key, ids in ENVIRONMENTS.items()}
    if env.lower() in builtin:
        return builtin[env.lower()][0]
    for env_name, entry in builtin.values():
        if env in (env_name, entry):
            return env_name
    if _is_entry_point(env):
        _load_entry_point(env)
        return env
    if env in gym.registry:
        return env
    raise ValueError(f"unknown environment {env!r}; accepted: {ACCEPTED}")


def environment_class(name: str) -> type:
    """The :class:`PartnerEnv` subclass that ``name`` (any name :func:`env_id` takes) makes."""
    name = env_id(name)
    if _is_entry_point(name):
        return _load_entry_point(name)
    spec = gym.spec(name)
    if callable(spec.entry_point):
        cls = spec.entry_point
    else:
        cls = _load_entry_point(spec.entry_point)
    if not (inspect.isclass(cls) and issubclass(cls, PartnerEnv)):
        raise ValueError(f"environment {name!r} is not a PartnerEnv (its entry point is {spec.entry_point!r})")
    return cls


def make(name: str, **kwargs: Any) -> PartnerEnv:
    """Make an environment by any name :func:`env_id` takes, *unwrapped* (agents step it in a hot loop).

    Keyword arguments that the environment does not take are a ``ValueError`` naming the ones it does.
    ``gymnasium.make("rili/Circle-v0", ...)`` gives a built-in inside Gymnasium's checking wrappers.
    """
    name = env_id(name)
    cls = environment_class(name)
    try:
        inspect.signature(cls).bind(**kwargs)
    except TypeError as exc:
        params = [p for p in inspect.signature(cls).parameters.values()
                  if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)]
        raise ValueError(f"environment {name!r} does not take these arguments ({exc}); accepted: "
                         f"{', '.join(p.name for p in params) or 'none'}") from None
    if _is_entry_point(name):
        return cls(**kwargs)
    env = gym.make(name, disable_env_checker=True, **kwargs).unwrapped
    if not isinstance(env, PartnerEnv):
        raise ValueError(f"environment {name!r} is not a PartnerEnv (got {type(env).__name__})")
    return env


def short_name(name: str) -> str:
    """A built-in's short name (``"circle"``) for its id; any other name as it is."""
    for key, (env_name, _) in ENVIRONMENTS.items():
        if name == env_name:
            return key
    return name


from rili.envs.checker import check_partner_env  # noqa: E402  (it makes environments with make())

__all__ = ["ACCEPTED", "ENVIRONMENTS", "Dynamics", "Interaction", "PartnerEnv", "check_partner_env", "entry_point",
           "env_id", "environment_class", "make", "short_name"]
