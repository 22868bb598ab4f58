"""Two sets of learning curves side by side: whether a change (a precision, an option) learns as the reference does.

    python benchmarks/compare_curves.py REFERENCE_RUNS CANDIDATE_RUNS [--env circle tower] [--md]

reads the evaluation marks that ``rili experiment learning-curves --runs RUNS`` (or ``benchmarks/curve_runs.py``)
stored in each run's ``curve.json`` under both folders, and prints, per environment, method and mark, the
reference seeds' range and median of the mean cost over the training partners, the candidate seeds' median, and
whether that median lies within the reference seeds' range (the test of "learning unchanged"). The same
(env, method, recipe, seed) must have run in both: the run directory names are matched. ``--md``: a Markdown table.
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path

import numpy as np

RUN_NAME = re.compile(r"^(?P<env>.+)-(?P<method>[a-z]+)-(?P<recipe>[a-z]+)-s(?P<seed>\d+)$")


def curves(runs: Path) -> dict[tuple[str, str, str], dict[int, dict[int, float]]]:
    """(env, method, recipe) -> seed -> mark -> the mean evaluation cost over the partners."""
    out: dict[tuple[str, str, str], dict[int, dict[int, float]]] = {}
    for path in sorted((runs / "learning-curves").glob("*/curve.json")):
        match = RUN_NAME.match(path.parent.name)
        if not match:
            continue
        marks = json.loads(path.read_text())["marks"]
        key = (match["env"], match["method"], match["recipe"])
        out.setdefault(key, {})[int(match["seed"])] = {
            int(mark): float(np.mean(list(value["costs"].values()))) for mark, value in marks.items()}
    return out


def compare(reference: Path, candidate: Path, envs: list[str] | None = None) -> list[dict]:
    """One row per (env, method, recipe, mark) that both folders have at every common seed."""
    ref, cand = curves(reference), curves(candidate)
    rows = []
    for key in sorted(set(ref) & set(cand)):
        if envs and key[0] not in envs:
            continue
        seeds = sorted(set(ref[key]) & set(cand[key]))
        marks = sorted(set.intersection(*(set(ref[key][s]) & set(cand[key][s]) for s in seeds))) if seeds else []
        for mark in marks:
            r = [ref[key][s][mark] for s in seeds]
            c = [cand[key][s][mark] for s in seeds]
            median = float(np.median(c))
            rows.append({"env": key[0], "method": key[1], "recipe": key[2], "interactions": mark, "seeds": seeds,
                         "reference": [round(v, 1) for v in r], "candidate": [round(v, 1) for v in c],
                         "reference_median": round(float(np.median(r)), 1), "candidate_median": round(median, 1),
                         "within_range": bool(min(r) <= median <= max(r))})
    return rows


def markdown(rows: list[dict]) -> str:
    lines = ["| env | method | interactions | reference seeds | median | candidate seeds | median | within |",
             "|---|---|---:|---|---:|---|---:|---|"]
    for row in rows:
        lines.append(f"| {row['env']} | {row['method']} | {row['interactions']} | "
                     f"{' / '.join(f'{v:.1f}' for v in row['reference'])} | {row['reference_median']:.1f} | "
                     f"{' / '.join(f'{v:.1f}' for v in row['candidate'])} | {row['candidate_median']:.1f} | "
                     f"{'yes' if row['within_range'] else 'no'} |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("reference", type=Path, help="the reference --runs folder")
    parser.add_argument("candidate", type=Path, help="the --runs folder of the change")
    parser.add_argument("--env", nargs="+", help="only these environments")
    parser.add_argument("--md", action="store_true", help="print a Markdown table instead of JSON lines")
    args = parser.parse_args()
    rows = compare(args.reference, args.candidate, args.env)
    if not rows:
        raise SystemExit(f"no learning-curve marks that both {args.reference} and {args.candidate} hold")
    if args.md:
        print(markdown(rows))
    else:
        for row in rows:
            print(json.dumps(row))


if __name__ == "__main__":
    main()
