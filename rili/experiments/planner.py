"""An upper bound for experiment 1: a planner that knows the partner's true dynamics.

Before each interaction the planner copies the partner's state out of the real environment
(:meth:`~rili.envs.core.PartnerEnv.get_partner_state`: its strategy and rule) into a
simulator — a second environment of the same kind facing that one partner — and searches by
the cross-entropy method (CEM) for the interaction that maximises

    reward of this interaction + V(the partner's next strategy),

where the partner reacts by its true rule, and ``V(s)`` is the best total reward the planner
finds over the following ``lookahead - 1`` interactions from strategy ``s`` (the same search,
one level down; ``V = 0`` at the last level). A partner's strategy is its whole state between
interactions, so ``V`` is cached per strategy and the search stays cheap where strategies
recur (three lanes, three goals, a lattice of angles). It executes the interaction found and
plans again (model-predictive control).

Each interaction's actions are searched as ``segments`` piecewise-constant pieces (fewer
dimensions, so CEM converges with a few hundred samples). No learned agent can do better
than an optimal planner with the true model; CEM only approximates that optimum, so the cost
it reaches is an *achievable* cost that the best influence meets or beats. The simulator's
random stream is reseeded for every candidate, so the planner never foresees a partner's
noise (Dynamics 1-3 have none).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

import rili.envs
from rili.envs.core import PartnerEnv
from rili.experiments.budgets import PlannerSettings


@dataclass
class PlanResult:
    """The planner's interactions with one partner."""

    costs: list[float]
    simulated: int  # interactions simulated in all


class CEMPlanner:
    """Cross-entropy-method planner over whole interactions of ``env_name``'s environment.

    Args:
        env_name: short name or id of the environment.
        partner: the partner's built-in name; real and simulated environments face it alone.
        settings: population, iterations, elites, lookahead (levels), segments.
        env_kwargs: further environment arguments (as the agents were trained with).
        seed: the planner's own sampling stream.
    """

    def __init__(self, env_name: str, partner: str, settings: PlannerSettings,
                 env_kwargs: dict | None = None, seed: int = 0) -> None:
        if settings.lookahead < 1 or settings.elites < 1 or settings.grid < 2:
            raise ValueError(f"planner settings must be positive: {settings}")
        self.env_name = env_name
        self.env_kwargs = {**(env_kwargs or {}), "partners": [partner], "switch_prob": 0.0}
        self.sim: PartnerEnv = rili.envs.make(env_name, **self.env_kwargs)
        self.settings = settings
        self.rng = np.random.default_rng(seed)
        self.horizon = self.sim.horizon
        self.segments = max(1, min(settings.segments or self.horizon, self.horizon))
        act_low = self.sim.action_space.low.astype(np.float64)
        act_high = self.sim.action_space.high.astype(np.float64)
        self._act = act_low.shape[0]
        self.low, self.high = np.tile(act_low, self.segments), np.tile(act_high, self.segments)
        self._steps_of = np.minimum(np.arange(self.horizon) * self.segments // self.horizon, self.segments - 1)
        levels = [np.linspace(lo, hi, settings.grid) for lo, hi in zip(act_low, act_high)]
        self._grid = np.array(np.meshgrid(*levels, indexing="ij")).reshape(self._act, -1).T  # (grid^act, act)
        self._act_low, self._act_high = act_low, act_high
        self._offsets_grid = self._grid - (act_low + act_high) / 2  # the grid centred on 0
        self._values: dict[tuple, float] = {}
        self._warm: np.ndarray | None = None
        self.simulated = 0

    def close(self) -> None:
        self.sim.close()

    def actions(self, x: np.ndarray) -> np.ndarray:
        """A search vector (segments x act) -> the interaction's actions, (H, act)."""
        return x.reshape(self.segments, self._act)[self._steps_of]

    def _key(self, state: dict) -> tuple:
        vector = np.round(np.asarray(self.sim.strategy_vector(state["strategy"]), dtype=float), 6) + 0.0
        return (state["partner"], vector.tobytes())

    def simulate(self, state: dict, x: np.ndarray) -> tuple[float, dict]:
        """Reward of the interaction ``x`` from partner state ``state``, and the partner's next state."""
        sim = self.sim
        sim.set_partner_state(state)
        sim.np_random = np.random.default_rng(int(self.rng.integers(2**63)))  # the rule, not the dice
        sim.reset()  # no finished interaction in `state`: the strategy stays
        total = 0.0
        for action in self.actions(x):
            total += sim.step(action)[1]
        sim.reset()  # the partner reacts by its rule
        self.simulated += 1
        return total, sim.get_partner_state()

    def value(self, state: dict, levels: int) -> float:
        """The best total reward found over ``levels`` interactions from ``state`` (cached)."""
        if levels <= 0:
            return 0.0
        key = (self._key(state), levels)
        if key not in self._values:
            self._values[key] = self.search(state, levels)[1]
        return self._values[key]

    def search(self, state: dict, levels: int) -> tuple[np.ndarray, float]:
        """The interaction maximising its reward + ``value(next, levels - 1)`` from ``state``.

        Coordinate ascent over time steps on a grid of actions (each step in turn, and each
        block of ``blocks`` steps from it, tries every grid action, the rest of the plan held;
        each later sweep on a grid half as wide around the current actions), then CEM around
        the result to refine it.
        """
        s = self.settings

        def score(x: np.ndarray) -> float:
            reward, after = self.simulate(state, x)
            return reward + self.value(after, levels - 1)

        # From the neutral plan (the middle of the action box), step by step: the first sweep is
        # a greedy pass. (Starting from the last plan instead gets stuck when the partner moved.)
        x = (self.low + self.high) / 2
        best_score = score(x)
        for sweep in range(s.sweeps):
            # The first sweep tries the whole grid; later ones a grid around the current action,
            # half as wide each time (so the plan is not stuck at the grid's resolution).
            scale = 0.5 ** sweep
            improved = False
            for piece in range(self.segments):
                here = x[piece * self._act:(piece + 1) * self._act]
                actions = self._grid if sweep == 0 else np.clip(here + scale * self._offsets_grid,
                                                                 self._act_low, self._act_high)
                step_best, step_score = None, best_score + 1e-9  # the best move at this step
                for length in s.blocks:  # hold the action for a block of pieces: a lane change
                    stop = min(piece + length, self.segments)  # needs several steps
                    for action in actions:
                        y = x.reshape(self.segments, self._act).copy()
                        y[piece:stop] = action
                        y = y.reshape(-1)
                        if np.array_equal(y, x):
                            continue
                        value = score(y)
                        if value > step_score:
                            step_best, step_score = y, value
                if step_best is not None:
                    x, best_score, improved = step_best, step_score, True
            if not improved and sweep > 0:
                break
        if self._warm is not None:  # the previous decision's plan, as a candidate
            warm_score = score(self._warm)
            if warm_score > best_score:
                x, best_score = self._warm.copy(), warm_score
        span = self.high - self.low
        mean, std = x.copy(), span / 8
        kept, kept_scores = x[None], np.array([best_score])  # elites carried over, as in iCEM
        for _ in range(s.iterations):
            fresh = np.clip(mean + std * self.rng.standard_normal((s.population, mean.size)), self.low, self.high)
            samples = np.concatenate([fresh, kept])
            scores = np.concatenate([[score(y) for y in fresh], kept_scores])
            order = np.argsort(scores)[::-1][: s.elites]
            kept, kept_scores = samples[order], scores[order]
            mean = kept.mean(axis=0)
            std = np.maximum(kept.std(axis=0), 0.01 * span)
        return kept[0].copy(), float(kept_scores[0])

    def plan(self, state: dict) -> np.ndarray:
        """The interaction to execute from ``state``: its actions, (H, act)."""
        best, _ = self.search(state, self.settings.lookahead)
        self._warm = best  # the next decision starts from this one
        return self.actions(best)

    def play(self, interactions: int, seed: int = 12345) -> PlanResult:
        """Plan and act for ``interactions`` interactions against a fresh real environment."""
        real = rili.envs.make(self.env_name, **self.env_kwargs)
        costs = []
        real.reset(seed=seed)
        self._warm = None
        try:
            for i in range(interactions):
                if i:
                    real.reset()
                reward = 0.0
                for action in self.plan(real.get_partner_state()):
                    reward += real.step(action)[1]
                costs.append(-reward)
        finally:
            real.close()
        return PlanResult(costs, self.simulated)


def plan_costs(env_name: str, partner: str, settings: PlannerSettings, env_kwargs: dict | None = None,
               seed: int = 12345, planner_seed: int = 0) -> list[float]:
    """The planner's cost per interaction over ``settings.interactions`` interactions with ``partner``.

    ``seed`` seeds the real environment like the agents' evaluation, so the planner starts
    where every agent's evaluation starts.
    """
    planner = CEMPlanner(env_name, partner, settings, env_kwargs, planner_seed)
    try:
        return planner.play(settings.interactions, seed=seed).costs
    finally:
        planner.close()
