"""Why a trained Tower agent fails a builder: what its buffer holds, what it believes, what it pushes.

    python benchmarks/recipe_screen.py tower rili 3000 --seed 3 --recipe default --save tower-s3.pt
    python benchmarks/tower_failures.py tower-s3.pt [--orders]

prints, per trained builder: the training interactions with it in the agent's buffer and how many built the
target tower (reward 0); then, from an evaluation as ``rili evaluate`` plays it (mean action, no switching, 190
interactions, seed 12345), its mean cost, the types its belief ranks first after the first 10 interactions, and the
orders it pushes (blocks from closest to farthest, whether every gap exceeds the builder's closeness, the cost).
With ``--orders`` it ranks the 24 push orders (spaced 0.3 apart) for each builder, under the belief after 60 evaluation
interactions, by the critics and by the decoder's type heads weighted by that belief: where the order that builds the
target tower stands, and the true reward of each one's first choice.
"""

from __future__ import annotations

import argparse
import collections
import itertools

import numpy as np
import torch

from rili.agents import Agent
from rili.envs.tower import DEFAULT_CLOSENESS, FILL_ORDERS, build_tower, tower_reward

EVAL_SEED, EVAL_INTERACTIONS, SETTLE = 12345, 190, 10


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("checkpoint")
    parser.add_argument("--orders", action="store_true", help="rank the 24 push orders by critics and decoder")
    args = parser.parse_args()
    agent = Agent.load(args.checkpoint)
    if agent.env_name != "rili/Tower-v0":
        raise SystemExit(f"{args.checkpoint} is an agent for {agent.env_name}, not Tower")
    buf, n = agent.buffer, len(agent.buffer)
    partners, returns = buf.partners[:n].numpy(), buf.rewards[:n].sum(-1).numpy()
    for index, name in enumerate(buf.partner_names):
        met = partners == index
        print(f"{name:13s} met {met.sum():5d} times in training, built right {(returns[met] == 0).sum():4d}")

    for partner in agent.env.default_partners:
        result = agent.rollout(agent.make_env(partner), EVAL_INTERACTIONS, seed=EVAL_SEED)
        beliefs = np.array(result["latents"]).reshape(EVAL_INTERACTIONS, -1)[SETTLE:]
        orders = collections.Counter()
        for played, cost in zip(result["actions"][SETTLE:], result["costs"][SETTLE:]):
            pushes = played[0]
            spaced = bool(np.diff(np.sort(pushes)).min() > DEFAULT_CLOSENESS)
            orders[(tuple(int(b) for b in np.argsort(-pushes)), spaced, int(cost))] += 1
        first = collections.Counter(beliefs.argmax(-1).tolist()).most_common(3)
        print(f"{partner:13s} cost {np.mean(result['costs']):6.1f}  belief's first type {dict(first)}  "
              f"pushes (order, spaced, cost): {orders.most_common(3)}")
    if args.orders:
        rank_orders(agent)


def rank_orders(agent: Agent, interactions: int = 60) -> None:
    """For each builder: the rank (0 = first) of the order that builds the target by the critics and by the decoder's
    heads under the belief after ``interactions`` evaluation interactions, and the true reward of each one's best."""
    orders = list(itertools.permutations(range(4)))
    pushes = torch.tensor([[1.0 - 0.3 * order.index(block) for block in range(4)] for order in orders])
    rng = np.random.default_rng(0)
    target = agent.env.target
    for partner in agent.env.default_partners:
        true = np.array([tower_reward(build_tower(p.tolist(), FILL_ORDERS[partner], 0.0, rng), target)
                         for p in pushes])
        result = agent.rollout(agent.make_env(partner), interactions, seed=EVAL_SEED)
        belief = torch.as_tensor(np.array(result["latents"]).reshape(interactions, -1)[-1], dtype=torch.float32)
        critic = agent.action_values(np.zeros(agent.obs_dim), 0, belief, pushes).cpu().numpy()
        with torch.no_grad():  # on Tower an interaction's state after its one step is the pushes themselves
            heads = agent.decoder.type_rewards(Agent.decoder_input(pushes.unsqueeze(1), pushes.unsqueeze(1)))
        decoder = (heads[:, 0, :] @ belief).numpy()
        right = int(np.argmax(true))
        print(f"{partner:13s} belief {float(belief.max()):.2f} on type {int(belief.argmax())}; the right order "
              f"{orders[right]} ranks {int((critic > critic[right]).sum())} by the critics (their first choice "
              f"builds {true[critic.argmax()] + 0.0:.0f}), {int((decoder > decoder[right]).sum())} by the decoder "
              f"({true[decoder.argmax()] + 0.0:.0f})")


if __name__ == "__main__":
    main()
