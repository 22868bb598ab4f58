"""Whether two trees of rili train to the bit alike: the per-interaction costs of one training in each.

    python benchmarks/lean_equivalence.py --before /path/to/other/tree [--interactions 300] [--envs circle tower]

trains, for each environment, RILI under the ``default`` recipe (seed 0, one thread, ``--interactions``
interactions) once with this tree's rili and once with the other tree's (each in its own process, its own
``PYTHONPATH``), and compares the costs of every interaction exactly (``==`` on the floats) and a digest of the
trained weights. It prints one JSON line per environment and exits 1 where they differ. Used to show that removing
options that were off changed nothing (the tree before: commit 7c8dfa9).

    python benchmarks/lean_equivalence.py --train circle 300

is one side alone: the costs (as ``float.hex``) and the digest, as a JSON line.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parents[1]


def train(env: str, interactions: int) -> dict:
    """One training in this process's rili: its costs and a digest of its weights."""
    import torch

    from rili.agents import Agent

    costs: list[float] = []
    agent = Agent(env, "rili", seed=0, recipe="default", threads=1)
    agent.learn(interactions, progress=False, callback=lambda _agent, row: costs.append(float(row["cost"])))
    digest = hashlib.sha256()
    for name, module in sorted(agent.modules().items()):
        if isinstance(module, torch.nn.Module):
            for key, value in sorted(module.state_dict().items()):
                digest.update(f"{name}.{key}".encode())
                digest.update(value.detach().cpu().contiguous().numpy().tobytes())
    return {"env": env, "interactions": interactions, "updates": agent.updates_done,
            "costs": [c.hex() for c in costs], "weights_sha256": digest.hexdigest()}


def side(tree: Path, env: str, interactions: int) -> dict:
    """:func:`train` in a fresh process whose rili is ``tree``'s (this script's own code, that tree's library)."""
    environ = {**os.environ, "PYTHONPATH": str(tree)}
    out = subprocess.run([sys.executable, __file__, "--train", env, str(interactions)], env=environ, cwd=tree,
                         check=True, capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--train", nargs=2, metavar=("ENV", "INTERACTIONS"), help="one side alone")
    parser.add_argument("--before", type=Path, help="the other tree (its root, holding rili/)")
    parser.add_argument("--interactions", type=int, default=300)
    parser.add_argument("--envs", nargs="+", default=["circle", "tower"])
    args = parser.parse_args()
    if args.train:
        print(json.dumps(train(args.train[0], int(args.train[1]))))
        return 0
    if args.before is None:
        parser.error("--before TREE or --train ENV INTERACTIONS")
    same_everywhere = True
    for env in args.envs:
        before, after = side(args.before.resolve(), env, args.interactions), side(HERE, env, args.interactions)
        costs_before = [float.fromhex(c) for c in before["costs"]]
        costs_after = [float.fromhex(c) for c in after["costs"]]
        same = costs_before == costs_after and before["weights_sha256"] == after["weights_sha256"]
        same_everywhere &= same
        print(json.dumps({"env": env, "interactions": args.interactions, "same_costs": costs_before == costs_after,
                          "same_weights": before["weights_sha256"] == after["weights_sha256"],
                          "updates": [before["updates"], after["updates"]],
                          "mean_cost": [sum(costs_before) / len(costs_before), sum(costs_after) / len(costs_after)],
                          "first_5": [costs_before[:5], costs_after[:5]], "last_5": [costs_before[-5:],
                                                                                     costs_after[-5:]]}))
    return 0 if same_everywhere else 1


if __name__ == "__main__":
    sys.exit(main())
