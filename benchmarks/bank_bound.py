"""How well could RILI-Transfer do with its bank? A chooser that knows the new partner, measured.

    python benchmarks/bank_bound.py pretrained:circle --repertoire 0 200 --runs 2 --interactions 100

builds the agent's bank as RILI-Transfer does (``--bank-size``, run r seeded with r; ``--repertoire`` 0: k-means over
the training buffer, N: over the trained policy's repertoire of N interactions per original partner, see
``rili.agents.bank.agent_bank``) and plays the ``new`` partner (run r's stream seeded with r) with the *myopic oracle*:
before each interaction every bank row is tried on a copy of the partner's state, and the one that earns most in this
interaction is executed. RILI-Transfer's own choice is greedy in the same way, by the decoder's prediction instead of
the truth, so this bounds what its choice can reach with that bank, up to influence: a row that earns less now but
leaves the partner better placed is never picked by either. One JSON line per bank source: the mean reward per
interaction over the runs (all, first and last fifth).
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import torch

from rili.agents import Agent
from rili.agents.adapt import partner_env_kwargs
from rili.agents.bank import agent_bank
from rili.experiments.new_partner import PARTNER


def oracle_rewards(agent: Agent, actions: np.ndarray, interactions: int, seed: int) -> np.ndarray:
    """The myopic oracle's reward per interaction with the new partner, choosing among the rows of ``actions``."""
    env = agent.make_env(**partner_env_kwargs(agent, PARTNER))

    def play(state: dict | None, row: np.ndarray) -> float:
        if state is None:
            env.reset(seed=seed)
        else:
            env.set_partner_state(state)
            env.reset()
        return float(sum(env.step(a)[1] for a in row))

    rewards, state = [], None
    for _ in range(interactions):
        best = int(np.argmax([play(state, row) for row in actions]))
        rewards.append(play(state, actions[best]))
        state = env.get_partner_state()
    env.close()
    return np.asarray(rewards)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("agent", help="checkpoint, run directory or pretrained:NAME")
    parser.add_argument("--repertoire", type=int, nargs="+", default=[0, 200],
                        help="bank sources: 0 the training buffer, N the repertoire of N interactions per partner")
    parser.add_argument("--bank-size", type=int, default=40)
    parser.add_argument("--runs", type=int, default=2)
    parser.add_argument("--interactions", type=int, default=100)
    args = parser.parse_args()
    if args.runs < 1 or args.interactions < 1 or args.bank_size < 1 or min(args.repertoire) < 0:
        parser.error("--runs, --interactions and --bank-size must be >= 1, --repertoire >= 0")
    torch.set_num_threads(1)
    agent = Agent.load(args.agent)
    for source in args.repertoire:
        started = time.perf_counter()
        banks = [agent_bank(agent, args.bank_size, run, source) for run in range(args.runs)]
        curves = np.stack([oracle_rewards(agent, bank.actions.double().numpy(), args.interactions, run)
                           for run, bank in enumerate(banks)])
        fifth = max(1, args.interactions // 5)
        print(json.dumps({"agent": args.agent, "repertoire": source, "bank_size": args.bank_size, "runs": args.runs,
                          "interactions": args.interactions, "all": round(float(curves.mean()), 1),
                          "first_fifth": round(float(curves[:, :fifth].mean()), 1),
                          "last_fifth": round(float(curves[:, -fifth:].mean()), 1),
                          "seconds": round(time.perf_counter() - started)}), flush=True)


if __name__ == "__main__":
    main()
