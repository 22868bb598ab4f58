"""Wall time of one training, as a user starts it: ``rili train ENV ALGO --interactions N`` on this machine.

    python benchmarks/wall_time.py circle rili 3000
    python benchmarks/wall_time.py circle rili 3000 --recipe paper
    python benchmarks/wall_time.py circle rili 3000 --set encoder_hidden=128

runs the CLI's training (the recipe's defaults, torch's own thread count, a run directory in a temporary folder
that is removed afterwards) and prints one JSON line: the seconds it took, the CPU model, the cores, and the load
average just before and just after (a load near 0 before and near the threads used during is a machine that ran
nothing else). Issue 13's target: 3 000 Circle interactions under ``default`` in at most 15 minutes on the
2-core machine. Run it alone: a second training beside it takes a core of the two.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("env")
    parser.add_argument("algorithm")
    parser.add_argument("interactions", type=int)
    parser.add_argument("--recipe", default="default")
    parser.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", help="passed on to rili train's --set")
    args = parser.parse_args()
    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory() as tmp:
        command = [sys.executable, "-m", "rili.cli", "train", args.env, args.algorithm, "--interactions",
                   str(args.interactions), "--recipe", args.recipe, *(["--set", *args.set] if args.set else []),
                   "--no-progress", "--out", str(Path(tmp) / "run")]
        started = time.perf_counter()
        subprocess.run(command, check=True, stdout=subprocess.DEVNULL)
        seconds = time.perf_counter() - started
    print(json.dumps({"command": " ".join(["rili", *command[3:-3]]), "seconds": round(seconds, 1),
                      "minutes": round(seconds / 60, 2), "cpu": cpu_model(), "cores": os.cpu_count(),
                      "load_before": [round(x, 2) for x in load_before],
                      "load_after": [round(x, 2) for x in os.getloadavg()]}), flush=True)


if __name__ == "__main__":
    main()
