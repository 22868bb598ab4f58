"""Where RILI-Transfer loses against its own bank: the executed trajectory's reward against the best one's.

    python benchmarks/transfer_regret.py pretrained:circle --runs 3 --interactions 100

runs RILI-Transfer with the new partner (``--partner``) as experiment 2 does (run r seeded with r; ``--budget``'s
options and ``--set``'s on top) and, before each interaction, plays every bank trajectory in a copy of the environment
from the partner's state at that moment: what each would have earned. Per block of ``--block`` interactions it gives
the executed trajectory's reward, the best one's, the executed one's rank among them (0: the best) and the Spearman
correlation of RILI-Transfer's scores with the true rewards. Beside it, the *bank oracle*: the same bank, each
interaction's trajectory chosen by its true reward, the partner responding to it, which shows what choosing rows one
interaction at a time (RILI-Transfer's procedure) reaches with a decoder that is never wrong.

Prints one JSON line per run, then the means over runs (``--table``: a markdown table of those instead).
"""

from __future__ import annotations

import argparse
import copy
import json
import time
from typing import Any

import numpy as np
from scipy import stats

from rili.agents import Agent
from rili.agents.adapt import partner_env_kwargs
from rili.agents.transfer import Transfer, TransferConfig
from rili.commands.train import overrides
from rili.envs.core import PartnerEnv
from rili.experiments.budgets import get_budget
from rili.experiments.new_partner import PARTNER


def row_rewards(env: PartnerEnv, state: dict | None, actions: np.ndarray, seed: int) -> np.ndarray:
    """Total reward of each trajectory in ``actions`` (d, H, act_dim), executed open loop from the partner's ``state``
    (``get_partner_state()`` after the interaction before; ``None``: the stream's start, ``reset(seed=seed)``)."""
    totals = np.zeros(len(actions))
    for j, plan in enumerate(actions):
        if state is None:
            env.reset(seed=seed)
        else:
            env.set_partner_state(state)
            env.reset()
        totals[j] = sum(env.step(action)[1] for action in plan)
    return totals


def transfer_run(agent: Agent, env_kwargs: dict, options: dict, seed: int,
                 interactions: int) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """One RILI-Transfer run: per interaction the executed reward, the best row's, the executed row's rank and the
    scores' Spearman correlation with the rows' true rewards; and the bank's actions."""
    adapted = copy.deepcopy(agent)
    transfer = Transfer(adapted, adapted.make_env(**env_kwargs), seed=seed, **options)
    mirror = adapted.make_env(**env_kwargs)
    actions = transfer.bank.actions.numpy().astype(np.float64)
    out: dict[str, list] = {"executed": [], "best": [], "rank": [], "spearman": []}
    for i in range(interactions):
        true = row_rewards(mirror, transfer.env.get_partner_state() if i else None, actions, seed)
        record = transfer.interact()
        if not np.isclose(true[record["choice"]], record["reward"], rtol=1e-5, atol=1e-3):
            raise RuntimeError(f"interaction {i + 1}: the copy of the environment gave {true[record['choice']]:.4g} "
                               f"for the executed row, the run {record['reward']:.4g}: this environment's interaction "
                               "is not reproducible from its partner state")
        out["executed"].append(record["reward"])
        out["best"].append(true.max())
        out["rank"].append(int((true > record["reward"] + 1e-9).sum()))
        scores = record["scores"].numpy()
        out["spearman"].append(np.nan if np.ptp(true) == 0 or np.ptp(scores) == 0
                               else stats.spearmanr(scores, true)[0])
    return {k: np.asarray(v, dtype=float) for k, v in out.items()}, actions


def oracle_run(agent: Agent, env_kwargs: dict, bank_actions: np.ndarray, seed: int, interactions: int) -> np.ndarray:
    """The bank oracle: each interaction the row of the highest true reward, the partner responding; its rewards."""
    env, mirror = agent.make_env(**env_kwargs), agent.make_env(**env_kwargs)
    rewards = []
    for i in range(interactions):
        true = row_rewards(mirror, env.get_partner_state() if i else None, bank_actions, seed)
        best = int(np.argmax(true))
        if i:
            env.reset()
        else:
            env.reset(seed=seed)
        rewards.append(sum(env.step(action)[1] for action in bank_actions[best]))
    return np.asarray(rewards)


def blocks(values: np.ndarray, block: int) -> list[float]:
    return [round(float(np.nanmean(values[k:k + block])), 3) for k in range(0, len(values), block)]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("agent", help="checkpoint, run directory or pretrained:NAME")
    parser.add_argument("--partner", default=PARTNER,
                        help="the partner to transfer to (default: experiment 2's new partner; Tower: e.g. ends-in)")
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--interactions", type=int, default=100)
    parser.add_argument("--block", type=int, default=10, help="interactions per row of the summary")
    parser.add_argument("--budget", default="standard", help="whose RILI-Transfer options (bank size, exploration)")
    parser.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE",
                        help="RILI-Transfer options on top of the budget's (fields of TransferConfig)")
    parser.add_argument("--table", action="store_true", help="a markdown table of the means instead of JSON")
    args = parser.parse_args()
    if args.runs < 1 or args.interactions < 1 or args.block < 1:
        parser.error("--runs, --interactions and --block must be at least 1")
    try:
        options = {**get_budget(args.budget).transfer, **overrides(args.set)}
        TransferConfig.make(**options)
        agent = Agent.load(args.agent)
        env_kwargs = partner_env_kwargs(agent, args.partner)
    except (ValueError, FileNotFoundError) as error:
        parser.error(str(error))
    started, runs = time.perf_counter(), []
    for run in range(args.runs):
        measured, bank_actions = transfer_run(agent, env_kwargs, options, run, args.interactions)
        measured["oracle"] = oracle_run(agent, env_kwargs, bank_actions, run, args.interactions)
        runs.append(measured)
        if not args.table:
            print(json.dumps({"run": run, **{k: blocks(v, args.block) for k, v in measured.items()}}), flush=True)
    mean: dict[str, Any] = {k: blocks(np.nanmean([r[k] for r in runs], axis=0), args.block) for k in runs[0]}
    if args.table:
        print("| interactions | executed | best row | rank of executed | Spearman | bank oracle |")
        print("|---|---:|---:|---:|---:|---:|")
        for b in range(len(mean["executed"])):
            first = b * args.block + 1
            print(f"| {first}-{min(first + args.block - 1, args.interactions)} | {mean['executed'][b]:.1f} | "
                  f"{mean['best'][b]:.1f} | {mean['rank'][b]:.1f} | {mean['spearman'][b]:.2f} | "
                  f"{mean['oracle'][b]:.1f} |")
    else:
        print(json.dumps({"agent": args.agent, "runs": args.runs, "interactions": args.interactions,
                          "options": options, "mean": mean, "seconds": round(time.perf_counter() - started)}))


if __name__ == "__main__":
    main()
