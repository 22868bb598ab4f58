"""``rili experiment``: reproduce one of the paper's experiments (see :mod:`rili.experiments`)."""

from __future__ import annotations

import argparse
import shlex
import sys

HELP = "reproduce one of the paper's experiments, or learning curves (figure, CSV, stats.md)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from rili.experiments import EXPERIMENTS
    from rili.experiments.budgets import BUDGETS

    parser.add_argument("name", choices=EXPERIMENTS, help="which experiment")
    parser.add_argument("--budget", default="quick", choices=list(BUDGETS),
                        help="smoke (tests, < 3 min), quick (< 30 min on 2 cores), standard (3 000 interactions "
                             "per agent, default recipe, 10 seeds; 5 on Robot, 3 on Tower), paper (the paper's scale)")
    parser.add_argument("--seeds", type=int, help="training seeds per method on every environment (default: the budget's)")
    parser.add_argument("--jobs", type=int, default=1, help="parallel trainings through Ray (1: in this process)")
    parser.add_argument("--ray-address", help="a Ray cluster to run on (e.g. ray://host:10001 or auto)")
    parser.add_argument("--out", help="the experiment's folder (default results/BUDGET/NAME)")
    parser.add_argument("--runs", help="where trainings live, shared by the experiments (default OUT/../runs)")
    parser.add_argument("--recipe", nargs="+", metavar="NAME",
                        help="training recipe(s): default or paper (learning-curves: several; default: paper default)")
    parser.add_argument("--population-size", type=int, metavar="S",
                        help="train at most S seeds of one training together, as a population in one batched "
                             "update (default: all the seeds; 1: each alone)")
    parser.add_argument("--env", nargs="+", metavar="ENV",
                        help="learning-curves: circle, driving, robot, tower, or an environment of your own "
                             "(module:Class; default circle); changing-partners, new-partner: some of circle, "
                             "driving, robot (default: all three)")
    parser.add_argument("--set", nargs="+", metavar="KEY=VALUE",
                        help="precision=float32, bfloat16 or auto: every training's updates (default float32)")
    parser.add_argument("--status", action="store_true",
                        help="run nothing: say how far the experiment has got (per training its logged "
                             "interactions, finished and evaluated seeds; new-partner: its adaptation runs)")


def run(args: argparse.Namespace) -> int:
    from rili.commands.train import precision_set
    from rili.experiments import experiment_status, run_experiment

    precision = precision_set(args.set, "experiment")
    if args.status:
        print(experiment_status(args.name, budget=args.budget, seeds=args.seeds, out=args.out, runs=args.runs,
                                recipe=args.recipe, envs=args.env, precision=precision))
        return 0
    command = "rili " + " ".join(shlex.quote(a) for a in sys.argv[1:]) if sys.argv[1:] else ""
    paths = run_experiment(args.name, budget=args.budget, seeds=args.seeds, jobs=args.jobs,
                           ray_address=args.ray_address, out=args.out, runs=args.runs, command=command,
                           recipe=args.recipe, envs=args.env, population_size=args.population_size,
                           precision=precision)
    print(f"{args.name}: wrote {paths['csv']}, {paths['stats']} and the figure beside them")
    return 0
