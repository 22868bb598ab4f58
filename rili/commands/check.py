"""``rili check``: test a partner environment against rili's contract (as Gymnasium's ``check_env`` does)."""

from __future__ import annotations

import argparse
import sys

HELP = "check that an environment of your own follows the PartnerEnv contract"


def add_arguments(p: argparse.ArgumentParser) -> None:
    from rili.envs import ENVIRONMENTS

    p.add_argument("env", help=f"the environment: an entry point package.module:Class, a registered Gymnasium id, "
                               f"or a built-in ({', '.join(ENVIRONMENTS)})")
    p.add_argument("--env-arg", nargs="+", metavar="KEY=VALUE", help="keyword arguments of the environment (JSON values)")
    p.add_argument("--interactions", type=int, default=3, help="interactions each check plays (default 3)")
    p.add_argument("--seed", type=int, default=0)


def run(args: argparse.Namespace) -> int:
    import rili.envs
    from rili.commands import CLIError
    from rili.commands.train import env_arguments
    from rili.envs.checker import PartnerEnvError

    if args.interactions < 1:
        raise CLIError(f"--interactions must be at least 1, got {args.interactions}")
    env = rili.envs.make(args.env, **env_arguments(args.env_arg))
    print(f"checking {rili.envs.env_id(args.env)}")
    try:
        rili.envs.check_partner_env(env, seed=args.seed, interactions=args.interactions,
                                    report=lambda line: print(f"  ok    {line}"))
    except PartnerEnvError as exc:
        print(f"  FAIL  {exc}")
        print(f"rili: {args.env} does not follow the PartnerEnv contract (docs/your-own-task.md)", file=sys.stderr)
        return 1
    print("all checks passed")
    return 0
