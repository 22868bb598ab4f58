"""The off-the-shelf bar for the Oracle: Stable-Baselines3's SAC, default settings, told the partner's strategy.

    python benchmarks/sb3_oracle.py driving 3000 --seed 0

trains ``stable_baselines3.SAC("MlpPolicy", ...)`` with its defaults (batch 256 drawn uniformly, one update per
step, 2 x 256 networks, temperature tuned from 1.0) on ``rili/<Env>-v0``, whose observation gets the partner's
true strategy and the time within the interaction appended, as rili's Oracle sees them. Rewards are scaled by
rili's ``reward_scale`` (0.01), and 50 interactions make one SB3 episode, so that its critic bootstraps across the
interaction boundary as rili's agents do. It is then evaluated as ``rili evaluate`` evaluates (the mean action, one
partner at a time with no switching, 190 interactions from ``reset(seed=12345)``) and prints one JSON line: the
cost per partner, their mean and the training's seconds. This is issue 13's reference for the Oracle targets
(docs/results.md); Stable-Baselines3 is not a dependency of rili: ``pip install stable-baselines3`` beside it.
"""

from __future__ import annotations

import argparse
import json
import time

import gymnasium as gym
import numpy as np

import rili
from rili.agents.config import AgentConfig
from rili.experiments.learning_curves import EVAL_SEED

REWARD_SCALE = AgentConfig.reward_scale  # rili scales the built-ins' rewards so (paper: fixed; default: derived, the same 0.01)


class StrategyObservation(gym.Wrapper):
    """Appends (t / H, the partner's strategy) to each observation and chains interactions into one episode.

    An interaction's end (the base env's truncation) starts the next interaction in place, so a Q-value bootstraps
    into the next interaction; the episode is truncated after ``per_episode`` interactions.
    """

    def __init__(self, env: gym.Env, per_episode: int = 50):
        super().__init__(env)
        base = env.unwrapped
        self.horizon = base.horizon
        size = env.observation_space.shape[0] + 1 + base.strategy_dim
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (size,), np.float32)
        self.per_episode = per_episode
        self.t = self.played = 0
        self.strategy = np.zeros(base.strategy_dim, dtype=np.float32)

    def observe(self, obs: np.ndarray) -> np.ndarray:
        return np.concatenate([obs, [self.t / self.horizon], self.strategy]).astype(np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        self.t, self.played, self.strategy = 0, 0, np.ravel(info["strategy"])
        return self.observe(obs), info

    def step(self, action):
        obs, reward, _, interaction_over, info = self.env.step(action)
        self.t += 1
        if interaction_over:
            self.played += 1
            obs, info = self.env.reset()
            self.t, self.strategy = 0, np.ravel(info["strategy"])
        return self.observe(obs), reward * REWARD_SCALE, False, self.played >= self.per_episode, info


def evaluate(model, env_name: str, partner: str, interactions: int) -> float:
    """Mean cost per interaction against ``partner`` alone, as ``Agent.evaluate`` plays it."""
    env = StrategyObservation(gym.make(rili.envs.env_id(env_name), partners=[partner], switch_prob=0.0),
                              per_episode=interactions)
    obs, _ = env.reset(seed=EVAL_SEED)
    costs, cost = [], 0.0
    while len(costs) < interactions:
        action, _ = model.predict(obs, deterministic=True)
        obs, reward, _, _, _ = env.step(action)
        cost -= reward / REWARD_SCALE
        if env.t == 0:  # an interaction just ended
            costs.append(cost)
            cost = 0.0
    env.close()
    return float(np.mean(costs))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("env", help="circle, driving or robot")
    parser.add_argument("interactions", type=int, help="training interactions")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--eval-interactions", type=int, default=190)
    args = parser.parse_args()
    from stable_baselines3 import SAC

    import torch
    torch.set_num_threads(1)
    env = StrategyObservation(gym.make(rili.envs.env_id(args.env)))
    model = SAC("MlpPolicy", env, learning_starts=20 * env.horizon, seed=args.seed, verbose=0, device="cpu")
    start = time.perf_counter()
    model.learn(total_timesteps=args.interactions * env.horizon)
    seconds = time.perf_counter() - start
    costs = {p: evaluate(model, args.env, p, args.eval_interactions) for p in env.unwrapped.partners}
    print(json.dumps({"env": args.env, "interactions": args.interactions, "seed": args.seed, "costs": costs,
                      "mean": float(np.mean(list(costs.values()))), "train_s": round(seconds, 1)}), flush=True)


if __name__ == "__main__":
    main()
