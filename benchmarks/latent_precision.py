"""How precisely can the encoder learn the partner's strategy from a fixed buffer, with no policy?

    python benchmarks/latent_precision.py --updates 6000 --set per_step_decoder=true
    python benchmarks/latent_precision.py --env tower --recipe default

fills one buffer with 3 000 interactions (Circle unless ``--env``) of random actions (seed 0) and another (seed 1),
trains only RILI's encoder and decoder on the first (50 windows per update), and prints every 2 000
updates the decoder's loss and the held-out linear probe's R^2 (z -> the partner's true position, on
1 000 windows of the second buffer; on Tower, the builder's fill order); at the end the k-NN and MLP probes' R^2 and the
decoder's held-out reward error (and a constant prediction's, the mean reward, for scale). docs/recipes.md (the latent
learned step by step) quotes its held-out reward error.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import torch

from rili.agents import Agent
from rili.agents.diagnostics import probe_r2
from rili.commands.train import overrides


def filled(env: str, recipe: str, seed: int, settings: dict, env_kwargs: dict) -> Agent:
    agent = Agent(env, "rili", seed=seed, recipe=recipe, warmup=10**9, buffer_size=5000, threads=1,
                  env_kwargs=env_kwargs, **settings)
    agent.learn(3000, progress=False)  # warmup throughout: random actions, no update
    return agent


def main() -> None:
    from sklearn.metrics import r2_score
    from sklearn.neighbors import KNeighborsRegressor
    from sklearn.neural_network import MLPRegressor

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--env", default="circle")
    parser.add_argument("--recipe", default="paper", help="the recipe the --set changes go on top of")
    parser.add_argument("--updates", type=int, default=6000)
    parser.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE")
    parser.add_argument("--env-set", nargs="*", default=[], metavar="KEY=VALUE",
                        help="environment arguments, e.g. observe_tower=true")
    args = parser.parse_args()
    torch.set_num_threads(1)
    started = time.perf_counter()
    settings, env_kwargs = overrides(args.set), overrides(args.env_set)
    agent = filled(args.env, args.recipe, 0, settings, env_kwargs)
    held = filled(args.env, args.recipe, 1, settings, env_kwargs).buffer
    w_held = held.sample(1000, agent.config.history, np.random.default_rng(5))
    for update in range(1, args.updates + 1):
        _, _, loss = agent.latent_update(agent.buffer.sample(agent.config.batch_size, agent.config.history, agent.rng))
        if update % 2000 == 0:
            with torch.no_grad():
                z = agent.encoder(w_held.history).numpy()
            print(json.dumps({"updates": update, "decoder_rmse": round(float(loss) ** 0.5, 4),
                              "probe_r2": round(probe_r2(z, w_held.strategy.numpy()), 4),
                              "seconds": round(time.perf_counter() - started)}), flush=True)
    with torch.no_grad():
        z = agent.encoder(w_held.history).numpy()
        predicted = agent.decoder(agent.decoder_input(w_held.next_obs, w_held.actions), agent.encoder(w_held.history))
    s = w_held.strategy.numpy()
    knn = KNeighborsRegressor(5).fit(z[:500], s[:500])
    mlp = MLPRegressor(hidden_layer_sizes=(128, 128), max_iter=2000, random_state=0).fit(z[:500], s[:500])
    rewards = w_held.rewards * agent.reward_scale
    rmse = float(((predicted - rewards) ** 2).mean().sqrt())
    constant = float(((rewards - rewards.mean()) ** 2).mean().sqrt())  # predicting the mean reward
    print(json.dumps({"knn_r2": round(r2_score(s[500:], knn.predict(z[500:])), 4),
                      "mlp_r2": round(r2_score(s[500:], mlp.predict(z[500:])), 4),
                      "heldout_reward_rmse": round(rmse, 4), "heldout_constant_rmse": round(constant, 4)}))


if __name__ == "__main__":
    main()
