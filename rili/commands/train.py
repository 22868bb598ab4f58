"""``rili train``: train an agent into a run directory, or ``--resume`` one (see :mod:`rili.runs`)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any, Sequence

from rili.commands import CLIError, check_folder

HELP = "train an agent (or --resume a killed run)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    from rili.agents.config import ALGORITHMS
    from rili.envs import ENVIRONMENTS

    p.add_argument("env", nargs="?", help=f"the partner environment: {', '.join(ENVIRONMENTS)}, a registered "
                                          "Gymnasium id, or an entry point package.module:Class of your own")
    p.add_argument("algorithm", nargs="?", help=f"one of {', '.join(ALGORITHMS)}")
    p.add_argument("--interactions", type=int, help="total interactions to train for (default 1000)")
    p.add_argument("--seed", type=int, help="the training seed (default 0)")
    p.add_argument("--seeds", type=int, nargs="+", metavar="SEED",
                   help="train one agent per seed as a population, in one batched update: "
                        "OUT/seed-K is the ordinary run directory of seed K")
    p.add_argument("--partners", nargs="+", metavar="NAME",
                   help="the partner pool (default: the env's training partners)")
    p.add_argument("--switch-prob", type=float, help="probability of a partner switch after each interaction (0.01)")
    p.add_argument("--env-arg", nargs="+", metavar="KEY=VALUE",
                   help="keyword arguments of the environment (JSON values), e.g. --env-arg horizon=8")
    p.add_argument("--device", help="cpu or cuda (default cpu; the same as --set device=...)")
    p.add_argument("--recipe", help="training recipe: default (learns faster) or paper (the paper's exactly); "
                                    "the same as --set recipe=...")
    p.add_argument("--out", help="run directory (default runs/ENV-ALGO-RECIPE-sSEED, or -sFIRST-LAST with --seeds)")
    p.add_argument("--resume", metavar="DIR",
                   help="continue the run (or population) in DIR from its last checkpoint, as its run.json records "
                        "it: only --interactions, --checkpoint-every and --no-progress apply (ENV, ALGO, --seed, "
                        "--partners, --switch-prob, --device, --recipe, --set and --out are refused)")
    p.add_argument("--checkpoint-every", type=int, metavar="M",
                   help="interactions between checkpoints (default 100; on --resume, the run's)")
    p.add_argument("--set", nargs="+", metavar="KEY=VALUE", help="agent parameters, e.g. --set batch_size=64 lr=1e-3")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def parse_value(text: str) -> Any:
    """A ``--set`` value: JSON if it parses (numbers, true, null, lists), else the string itself."""
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def env_arguments(pairs: Sequence[str] | None) -> dict[str, Any]:
    """``--env-arg KEY=VALUE ...`` as a dict (values parsed as ``--set``'s are)."""
    out = {}
    for pair in pairs or []:
        key, sep, value = pair.partition("=")
        if not sep or not key.strip().isidentifier():
            raise CLIError(f"--env-arg takes KEY=VALUE with KEY an argument name, got {pair!r}")
        out[key.strip()] = parse_value(value)
    return out


def overrides(pairs: Sequence[str] | None) -> dict[str, Any]:
    """``--set KEY=VALUE ...`` as a dict."""
    out = {}
    for pair in pairs or []:
        if "=" not in pair:
            raise CLIError(f"--set takes KEY=VALUE, got {pair!r}")
        key, value = pair.split("=", 1)
        out[key.strip()] = parse_value(value)
    return out


def precision_set(pairs: Sequence[str] | None, command: str) -> str | None:
    """The ``--set precision=...`` of a command that trains an agent whose other parameters are not its to set
    (``adapt``, ``experiment``, ``demo``): the precision asked for (checked now, so a bad one is one line), or None."""
    from rili.agents.precision import check_precision

    config = overrides(pairs)
    other = sorted(set(config) - {"precision"})
    if other:
        raise CLIError(f"{command}'s --set takes precision only (e.g. --set precision=bfloat16), "
                       f"got {', '.join(other)}")
    return check_precision(config["precision"]) if "precision" in config else None


def agent_config(args: argparse.Namespace) -> dict[str, Any]:
    """The agent's overrides: ``--set``, ``--device`` and ``--recipe`` (each refused if it contradicts
    ``--set device=`` or ``--set recipe=``)."""
    config = overrides(args.set)
    for key in ("device", "recipe"):
        value = getattr(args, key)
        if value is not None:
            if key in config and config[key] != value:
                raise CLIError(f"--{key} {value} and --set {key}={config[key]} disagree: give one of them")
            config[key] = value
    return config


def env_kwargs(args: argparse.Namespace) -> dict[str, Any]:
    """The environment's keyword arguments: ``--env-arg``, ``--partners`` and ``--switch-prob``."""
    kwargs: dict[str, Any] = env_arguments(getattr(args, "env_arg", None))
    for key, flag in (("partners", "--partners"), ("switch_prob", "--switch-prob")):
        if key in kwargs and getattr(args, key) is not None:
            raise CLIError(f"--env-arg {key}=... and {flag} both given: give one of them")
    if args.partners:
        kwargs["partners"] = list(args.partners)
    if args.switch_prob is not None:
        kwargs["switch_prob"] = args.switch_prob
    return kwargs


def check_own_env(env: str | None, kwargs: dict[str, Any]) -> None:
    """An environment of the user's own is checked against the contract before a training starts: a broken one
    is one line naming the method at fault, not a stack trace minutes in (the built-ins are tested by the suite)."""
    import rili.envs
    from rili.envs.checker import PartnerEnvError

    if env is None or rili.envs.short_name(rili.envs.env_id(env)) in rili.envs.ENVIRONMENTS:
        return
    try:
        rili.envs.check_partner_env(rili.envs.make(env, **kwargs), interactions=2)
    except PartnerEnvError as exc:
        raise CLIError(f"{env} does not follow the PartnerEnv contract: {exc} (`rili check {env}` runs every "
                       "check)") from None


def run(args: argparse.Namespace) -> int:
    from rili import runs
    from rili.agents.population import POPULATION_FILE

    if args.seed is not None and args.seeds is not None:
        raise CLIError("give --seed or --seeds, not both")
    if args.resume and args.seeds is not None:
        raise CLIError("--resume continues the run's own seeds: drop --seeds")
    if args.resume:
        _refuse_changes_on_resume(args)
    check_folder(args.out)
    for option, value in (("--interactions", args.interactions), ("--checkpoint-every", args.checkpoint_every)):
        if value is not None and value < 1:
            raise CLIError(f"{option} must be at least 1, got {value}")
    if not args.resume:
        check_own_env(args.env, env_kwargs(args))
    if args.resume and (Path(args.resume) / POPULATION_FILE).exists():
        return _resume_population(args)
    if args.seeds is not None:
        return _train_population(args)
    if args.resume:
        out = Path(args.resume)
        if not (out / runs.RUN_FILE).exists():
            raise CLIError(f"{out} holds no {runs.RUN_FILE} or {POPULATION_FILE}: not a run directory made by "
                           "`rili train --out`")
        spec = _continued(runs.read_run(out), args)
    else:
        spec = _new_spec(args, 0 if args.seed is None else args.seed)
        spec.make_agent()  # validates everything before anything is written
        out = Path(args.out) if args.out else Path("runs") / spec.name
        if (out / "checkpoint.pt").exists():
            raise CLIError(f"{out} already holds a run: continue it with --resume {out}, or choose another --out")
    agent = runs.train(spec, out, progress=not args.no_progress, report=print)
    print(f"done: {agent.interactions_done} interactions; checkpoint {out / 'checkpoint.pt'}; "
          f"log {out / 'progress.csv'}")
    return 0


def _refuse_changes_on_resume(args: argparse.Namespace) -> None:
    """A resumed run is the training its run.json records: an option that would change it is refused,
    not dropped without a word (a different training belongs in another --out)."""
    given = [name for name, value in (("ENV", args.env), ("ALGO", args.algorithm), ("--seed", args.seed),
                                      ("--partners", args.partners), ("--switch-prob", args.switch_prob),
                                      ("--env-arg", args.env_arg), ("--device", args.device),
                                      ("--recipe", args.recipe), ("--set", args.set), ("--out", args.out))
             if value is not None]
    if given:
        raise CLIError(f"--resume {args.resume} continues the training its run.json records; {', '.join(given)} "
                       f"would change it: drop {'it' if len(given) == 1 else 'them'} (accepted with --resume: "
                       "--interactions, --checkpoint-every, --no-progress), or train anew into another --out")


def _new_spec(args: argparse.Namespace, seed: int) -> Any:
    from rili import runs

    if args.env is None or args.algorithm is None:
        raise CLIError("train needs ENV and ALGO (or --resume DIR)")
    return runs.RunSpec(env=args.env, algorithm=args.algorithm, seed=seed,
                        interactions=args.interactions if args.interactions is not None else 1000,
                        env_kwargs=env_kwargs(args), config=agent_config(args),
                        checkpoint_every=args.checkpoint_every if args.checkpoint_every is not None else 100)


def _continued(spec: Any, args: argparse.Namespace) -> Any:
    """``spec`` with the --interactions and --checkpoint-every of a --resume."""
    import dataclasses

    changes: dict[str, Any] = {}
    if args.interactions is not None:
        changes["interactions"] = args.interactions
    if args.checkpoint_every is not None:
        changes["checkpoint_every"] = args.checkpoint_every
    return dataclasses.replace(spec, **changes)


def _train_population(args: argparse.Namespace) -> int:
    import dataclasses

    from rili import runs
    from rili.agents.population import POPULATION_FILE, check_seeds

    try:
        seeds = check_seeds(args.seeds)
    except ValueError as exc:
        raise CLIError(f"--seeds: {exc}") from None
    spec = _new_spec(args, seeds[0])
    spec.make_agent()  # validates everything before anything is written
    out = Path(args.out) if args.out else Path("runs") / f"{spec.name}-{seeds[-1]}"
    if (out / POPULATION_FILE).exists():
        raise CLIError(f"{out} already holds a population: continue it with --resume {out}, or choose another --out")
    specs = [dataclasses.replace(spec, seed=seed) for seed in seeds]
    return _done(runs.train_population(specs, out, progress=not args.no_progress, report=print), out)


def _resume_population(args: argparse.Namespace) -> int:
    from rili import runs
    from rili.agents.population import member_dirs

    out = Path(args.resume)
    try:
        dirs = member_dirs(out)
        specs = [_continued(runs.read_run(folder), args) for folder in dirs.values()]
    except (ValueError, FileNotFoundError, KeyError) as exc:
        raise CLIError(f"cannot resume the population in {out}: {exc}") from None
    return _done(runs.train_population(specs, out, progress=not args.no_progress, report=print,
                                       run_dirs=list(dirs.values())), out)


def _done(population: Any, out: Path) -> int:
    print(f"done: {population.interactions_done} interactions per member; population {out} "
          f"(seeds {' '.join(map(str, population.seeds))}), each member an ordinary run directory")
    return 0
