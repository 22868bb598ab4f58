"""What a change to the recipe costs per gradient update, against the recipe alone.

    python benchmarks/recipe_cost.py circle rili --recipe default --set refine_latent=true

builds two agents, ``Agent(ENV, ALGO, recipe=--recipe, threads=--threads)`` (one thread unless told) and the same with
the ``--set`` changes, fills both buffers with the same random interactions, then times their updates interleaved
(``--repeats`` rounds of ``--updates`` updates each, alternating which goes first), so that load from other processes on
the machine hits both sides alike. It prints one JSON line: the median ms per update of each and their ratio.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

from rili.agents import Agent
from rili.commands.train import overrides


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("env")
    parser.add_argument("algorithm")
    parser.add_argument("--recipe", default="default")
    parser.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE")
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--updates", type=int, default=30)
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads of both agents (default 1)")
    args = parser.parse_args()
    agents = {"base": Agent(args.env, args.algorithm, recipe=args.recipe, threads=args.threads, warmup=10**9),
              "changed": Agent(args.env, args.algorithm, recipe=args.recipe, threads=args.threads, warmup=10**9,
                               **overrides(args.set))}
    for agent in agents.values():  # warmup never ends: random actions, no updates while filling
        agent.learn(200, progress=False)
        for _ in range(3):
            agent.update()
    times: dict[str, list[float]] = {name: [] for name in agents}
    for r in range(args.repeats):
        for name in (list(agents) if r % 2 == 0 else list(agents)[::-1]):
            started = time.perf_counter()
            for _ in range(args.updates):
                agents[name].update()
            times[name].append(1000 * (time.perf_counter() - started) / args.updates)
    ms = {name: statistics.median(t) for name, t in times.items()}
    print(json.dumps({"env": args.env, "algorithm": args.algorithm, "recipe": args.recipe, "set": args.set,
                      "threads": args.threads,
                      "ms_per_update": {k: round(v, 2) for k, v in ms.items()},
                      "ratio": round(ms["changed"] / ms["base"], 3)}))


if __name__ == "__main__":
    main()
