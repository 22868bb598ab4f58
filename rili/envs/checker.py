"""``check_partner_env``: tests an environment against the :class:`~rili.envs.core.PartnerEnv` contract.

As Gymnasium's ``check_env`` does for its own contract (and it runs that one too): each check plays the
environment a little and, at the first failure, raises :class:`PartnerEnvError` naming the method at fault
and what was expected. ``rili check ENV`` prints the same.
"""

from __future__ import annotations

import copy
import pickle
import warnings
from typing import Any, Callable

import numpy as np
from gymnasium import spaces

from rili.envs.core import PartnerEnv


class PartnerEnvError(ValueError):
    """An environment breaks the PartnerEnv contract; the message names the method and what was expected."""


def _fail(method: str, expected: str, got: Any = None) -> PartnerEnvError:
    tail = "" if got is None else f", got {got}"
    return PartnerEnvError(f"{method}: expected {expected}{tail}")


def _remake(env: PartnerEnv, **changes: Any) -> PartnerEnv:
    kwargs = {**env.init_kwargs(), **changes}
    try:
        return type(env)(**kwargs)
    except Exception as exc:
        raise _fail(f"{type(env).__name__}(**init_kwargs())",
                    "the environment to be made again from the keyword arguments it was made with "
                    "(run directories and checkpoints remake it that way)", f"{type(exc).__name__}: {exc}") from None


def _play(env: PartnerEnv, seed: int, interactions: int, actions: np.ndarray) -> list[tuple]:
    """(obs, reward, strategy, partner) of every step of ``interactions`` interactions with fixed actions."""
    out = []
    obs, info = env.reset(seed=seed)
    for i in range(interactions):
        if i:
            obs, info = env.reset()
        out.append(("reset", np.asarray(obs).copy(), np.asarray(info["strategy"]).copy(), info["partner"]))
        for t in range(env.horizon):
            obs, reward, _, _, info = env.step(actions[i, t])
            out.append(("step", np.asarray(obs).copy(), float(reward)))
    return out


def _same(a: list[tuple], b: list[tuple]) -> bool:
    if len(a) != len(b):
        return False
    for x, y in zip(a, b):
        if len(x) != len(y):
            return False
        for u, v in zip(x, y):
            if isinstance(u, np.ndarray):
                if u.shape != np.shape(v) or not np.array_equal(u, v):
                    return False
            elif u != v:
                return False
    return True


def check_partner_env(env: PartnerEnv, seed: int = 0, interactions: int = 3,
                      report: Callable[[str], None] | None = None) -> list[str]:
    """Test ``env`` against the PartnerEnv contract; return the checks passed, one line each.

    Raises :class:`PartnerEnvError` at the first failure. ``env`` is used as it is for the first checks and
    remade from its ``init_kwargs()`` for the others (so it must be remakeable, as run directories need).
    ``report`` is told each check as it passes.
    """
    passed: list[str] = []

    def ok(line: str) -> None:
        passed.append(line)
        if report is not None:
            report(line)

    if not isinstance(env, PartnerEnv):
        raise PartnerEnvError(f"expected a rili.envs.PartnerEnv subclass instance, got {type(env).__name__}")
    name = type(env).__name__

    # --- the class's attributes
    horizon = getattr(env, "horizon", None)
    if not isinstance(horizon, (int, np.integer)) or isinstance(horizon, bool) or horizon < 1:
        raise _fail(f"{name}.horizon", "an int >= 1 (steps per interaction), set before PartnerEnv.__init__",
                    repr(horizon))
    strategy_dim = getattr(env, "strategy_dim", None)
    if not isinstance(strategy_dim, (int, np.integer)) or isinstance(strategy_dim, bool) or strategy_dim < 1:
        raise _fail(f"{name}.strategy_dim", "an int >= 1 (the size of strategy_vector)", repr(strategy_dim))
    for attr in ("observation_space", "action_space"):
        space = getattr(env, attr, None)
        if not isinstance(space, spaces.Box) or len(space.shape) != 1:
            raise _fail(f"{name}.{attr}", "a 1-D gymnasium.spaces.Box", repr(space))
    box = env.action_space
    if not (np.all(np.isfinite(box.low)) and np.all(np.isfinite(box.high)) and np.all(box.low < box.high)):
        raise _fail(f"{name}.action_space", "finite bounds with low < high (the agent squashes its actions into them)",
                    f"low {box.low}, high {box.high}")
    obs_dim = env.observation_space.shape[0]
    partner_obs = tuple(env.partner_obs)
    if not all(isinstance(i, (int, np.integer)) and 0 <= i < obs_dim for i in partner_obs):
        raise _fail(f"{name}.partner_obs", f"indices of observation entries in [0, {obs_dim})", partner_obs)
    if not isinstance(env.fixed_strategies, bool):
        raise _fail(f"{name}.fixed_strategies", "a bool", repr(env.fixed_strategies))
    ok(f"attributes: horizon {horizon}, strategy_dim {strategy_dim}, observation {env.observation_space.shape}, "
       f"action {box.shape} in [{box.low.min():g}, {box.high.max():g}], partner_obs {partner_obs}, "
       f"fixed_strategies {env.fixed_strategies}")

    # --- partners
    builtin = env.builtin_partners()
    if not isinstance(builtin, dict) or not builtin or not all(
            isinstance(k, str) and callable(v) for k, v in builtin.items()):
        raise _fail(f"{name}.builtin_partners()", "a non-empty dict {name: callable dynamics}", repr(builtin)[:200])
    missing = [p for p in env.default_partners if p not in builtin]
    if missing:
        raise _fail(f"{name}.default_partners", f"names among builtin_partners() ({', '.join(builtin)})", missing)
    ok(f"partners: {', '.join(builtin)} (default {', '.join(env.default_partners)})")

    # --- one seeded stream: reset, steps, truncation at H
    fresh = _remake(env)
    rng = np.random.default_rng(seed)
    actions = rng.uniform(box.low, box.high, size=(interactions, horizon, box.shape[0]))
    obs, info = fresh.reset(seed=seed)
    for i in range(interactions):
        if i:
            obs, info = fresh.reset()
        _check_obs(fresh, obs, "reset() (begin_interaction())")
        vector = np.asarray(info.get("strategy"))
        if vector.shape != (strategy_dim,) or not np.all(np.isfinite(vector)):
            raise _fail(f"{name}.strategy_vector()", f"a finite vector of strategy_dim = {strategy_dim} entries",
                        f"shape {vector.shape}, {vector.tolist()}")
        for t in range(horizon):
            obs, reward, terminated, truncated, _ = fresh.step(actions[i, t])
            _check_obs(fresh, obs, "step() (advance())")
            if not np.isfinite(reward):
                raise _fail(f"{name}.advance()", "a finite float reward", reward)
            if terminated:
                raise _fail(f"{name}.step()", "terminated False (an interaction always lasts horizon steps)")
            if truncated != (t == horizon - 1):
                raise _fail(f"{name}.step()", f"truncated exactly at step {horizon} (horizon)",
                            f"truncated={truncated} at step {t + 1}")
        try:
            fresh.step(actions[i, 0])
        except RuntimeError:
            pass
        else:
            raise _fail(f"{name}.step()", "a RuntimeError for a step after the interaction's horizon")
    ok(f"interactions: reset, {horizon} steps each, truncated at H, finite rewards and strategies "
       f"({interactions} interactions)")

    # --- the same stream under the same seed
    first, second = _play(_remake(env), seed, interactions, actions), _play(_remake(env), seed, interactions, actions)
    if not _same(first, second):
        raise _fail(f"{name}.initial_strategy() / dynamics / advance()",
                    "the same observations, rewards and strategies under the same seed and actions "
                    "(draw randomness only from the rng passed in, or self.np_random)")
    ok("determinism: the same seed and actions give the same stream")

    # --- the partner's state round trip (checkpoints)
    played = _remake(env)
    _play(played, seed, 1, actions)
    state = played.get_partner_state()
    try:
        pickle.dumps(state)
    except Exception as exc:
        raise _fail(f"{name}.get_partner_state()", "a picklable state (strategies and partner rules that pickle: "
                    "module-level functions or functools.partial of them, not lambdas)",
                    f"{type(exc).__name__}: {exc}") from None
    after = _continue(played, 2, actions)
    restored = _remake(env)
    restored.reset(seed=seed + 1)  # another stream, overwritten by the saved state
    restored.set_partner_state(copy.deepcopy(state))
    if not _same(after, _continue(restored, 2, actions)):
        raise _fail(f"{name}.get_partner_state() / set_partner_state()",
                    "the saved partner state to continue the same stream (override both if the environment "
                    "carries more than the strategy between interactions)")
    ok("partner state: saved, restored and continued exactly")

    # --- bad actions
    bad = _remake(env)
    bad.reset(seed=seed)
    for action, what in ((np.zeros(box.shape[0] + 1), "an action of the wrong shape"),
                         (np.full(box.shape[0], np.nan), "a NaN action")):
        try:
            bad.step(action)
        except ValueError:
            continue
        raise _fail(f"{name}.step()", f"a ValueError for {what} (do not override step(); write advance())")
    ok("bad actions: the wrong shape and NaN are refused")

    # --- rendering
    if "rgb_array" in env.metadata.get("render_modes", []):
        shown = _remake(env, render_mode="rgb_array")
        shown.reset(seed=seed)
        shown.step(actions[0, 0])
        frame = shown.render()
        frame = np.asarray(frame) if frame is not None else None
        if frame is None or frame.ndim != 3 or frame.shape[2] != 3 or frame.dtype != np.uint8:
            raise _fail(f"{name}.render_frame()", "an (height, width, 3) uint8 array",
                        None if frame is None else f"{frame.shape} {frame.dtype}")
        ok(f"render_frame: {frame.shape[1]} x {frame.shape[0]} RGB")
    else:
        ok("render_frame: not rendered (metadata lists no 'rgb_array')")

    # --- Gymnasium's own checker
    from gymnasium.utils.env_checker import check_env

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            check_env(_remake(env), skip_render_check=True)
            verdict = "passed"
        except AssertionError as exc:
            # Gymnasium takes an episode that truncates after its first step for a broken one; an interaction
            # of one step (Tower's) is exactly that, and everything that check_env tests before it has passed.
            if horizon != 1 or "truncates after 1 step" not in str(exc):
                raise PartnerEnvError(f"gymnasium.utils.env_checker.check_env: {exc}") from None
            verdict = "passed up to its step-determinism check, which refuses interactions of one step (H = 1)"
        except Exception as exc:
            raise PartnerEnvError(f"gymnasium.utils.env_checker.check_env: {type(exc).__name__}: {exc}") from None
    notes = sorted({str(w.message).split("\n")[0] for w in caught})
    ok(f"gymnasium check_env: {verdict}" + (f" ({len(notes)} warning(s): {'; '.join(notes)})" if notes else ""))
    return passed


def _check_obs(env: PartnerEnv, obs: Any, method: str) -> None:
    space = env.observation_space
    obs = np.asarray(obs)
    if obs.shape != space.shape or not np.all(np.isfinite(obs)):
        raise _fail(f"{type(env).__name__}.{method}", f"a finite observation of shape {space.shape}",
                    f"shape {obs.shape}")
    if not space.contains(obs.astype(space.dtype)):
        raise _fail(f"{type(env).__name__}.{method}", f"an observation inside observation_space "
                    f"[{space.low.min():g}, {space.high.max():g}]", obs.tolist())


def _continue(env: PartnerEnv, interactions: int, actions: np.ndarray) -> list[tuple]:
    out = []
    for i in range(interactions):
        obs, info = env.reset()
        out.append(("reset", np.asarray(obs).copy(), np.asarray(info["strategy"]).copy(), info["partner"]))
        for t in range(env.horizon):
            obs, reward, _, _, info = env.step(actions[i % len(actions), t])
            out.append(("step", np.asarray(obs).copy(), float(reward)))
    return out


__all__ = ["PartnerEnvError", "check_partner_env"]
