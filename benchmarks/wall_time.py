"""Wall time of one training, as a user starts it: ``rili train ENV ALGO --interactions N`` on this machine.

    python benchmarks/wall_time.py circle rili 3000
    python benchmarks/wall_time.py circle rili 3000 --recipe paper
    python benchmarks/wall_time.py circle rili 3000 --set encoder_hidden=128
    python benchmarks/wall_time.py circle rili 300 --variants paper:precision=float32 paper:precision=auto \\
        default:precision=float32 default:precision=auto --repeats 3

runs the CLI's training (the recipe's defaults, torch's own thread count, a run directory in a temporary folder
that is removed afterwards) and prints one JSON line per training: the seconds it took, the CPU model, the cores,
and the load average just before and just after (a load near 0 before and near the threads used during is a
machine that ran nothing else). With ``--variants RECIPE[:KEY=VALUE,...] ...`` it trains each variant in turn,
``--repeats`` rounds of them interleaved (so a burst of load from elsewhere hits every variant alike), and ends
with one summary line: each variant's median seconds and its ratio to the first variant's. Run it alone: a
second training beside it takes a core of the two.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def parse_variant(text: str) -> tuple[str, list[str]]:
    """``"paper:precision=auto,threads=1"`` -> ``("paper", ["precision=auto", "threads=1"])``."""
    recipe, _, sets = text.partition(":")
    return recipe, [pair for pair in sets.split(",") if pair]


def train_seconds(env: str, algorithm: str, interactions: int, recipe: str, sets: list[str]) -> dict:
    """Run one ``rili train`` in a subprocess; its seconds and the machine's state around it."""
    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory() as tmp:
        command = [sys.executable, "-m", "rili.cli", "train", env, algorithm, "--interactions", str(interactions),
                   "--recipe", recipe, *(["--set", *sets] if sets else []), "--no-progress",
                   "--out", str(Path(tmp) / "run")]
        started = time.perf_counter()
        subprocess.run(command, check=True, stdout=subprocess.DEVNULL)
        seconds = time.perf_counter() - started
    return {"command": " ".join(["rili", *command[3:-3]]), "seconds": round(seconds, 1),
            "minutes": round(seconds / 60, 2), "cpu": cpu_model(), "cores": os.cpu_count(),
            "load_before": [round(x, 2) for x in load_before], "load_after": [round(x, 2) for x in os.getloadavg()]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("env")
    parser.add_argument("algorithm")
    parser.add_argument("interactions", type=int)
    parser.add_argument("--recipe", default="default")
    parser.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", help="passed on to rili train's --set")
    parser.add_argument("--variants", nargs="+", metavar="RECIPE[:KEY=VALUE,...]",
                        help="train each of these instead (--recipe and --set are then ignored), interleaved")
    parser.add_argument("--repeats", type=int, default=1, help="rounds of the variants (default 1)")
    args = parser.parse_args()
    variants = [parse_variant(v) for v in args.variants] if args.variants else [(args.recipe, args.set)]
    seconds: dict[str, list[float]] = {}
    for _ in range(args.repeats):
        for recipe, sets in variants:
            row = train_seconds(args.env, args.algorithm, args.interactions, recipe, sets)
            seconds.setdefault(row["command"], []).append(row["seconds"])
            print(json.dumps(row), flush=True)
    if len(seconds) > 1 or args.repeats > 1:
        medians = {command: statistics.median(values) for command, values in seconds.items()}
        first = next(iter(medians.values()))
        print(json.dumps({"median_seconds": medians,
                          "ratio_to_first": {c: round(m / first, 3) for c, m in medians.items()}}), flush=True)


if __name__ == "__main__":
    main()
