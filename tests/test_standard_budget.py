"""The ``standard`` budget: its values, that the command line takes it, and that its code path (seeds per
environment, trained as populations) resumes from its checkpoints after being interrupted."""

import dataclasses

import pytest

from rili.agents import Agent, Population
from rili.agents.config import make_config
from rili.cli import build_parser
from rili.experiments import changing_partners, learning_curves, user_study
from rili.experiments.budgets import BUDGETS, get_budget
from rili.experiments.runs import PopulationTask, TrainTask, run_trainings, training_tasks

STANDARD = BUDGETS["standard"]


def test_the_standard_budget_is_3000_interactions_under_default_with_enough_seeds():
    b = get_budget("standard")
    assert b is STANDARD and b.name == "standard"
    assert b.train_interactions == {"circle": 3000, "driving": 3000, "robot": 3000, "tower": 5000}
    assert b.curve_interactions == dict.fromkeys(("circle", "driving", "robot", "tower"), 3000)
    # The paper's network sizes: no width overrides, so each is the recipe's own, as `rili train` gives it.
    assert b.agent == {"threads": 1} and b.curve_agent == {"threads": 1}
    specs = [changing_partners.train_specs(b, b.seeds, envs=(env,), methods=("rili",))[0]
             for env in changing_partners.ENVS] + user_study.train_specs(b, b.seeds)[:1]
    for spec in specs:  # rili experiment adds the recipe, `default` unless --recipe
        config = make_config(spec.algorithm, env=spec.env, **spec.config).to_dict()
        assert config == {**make_config(spec.algorithm, "default", spec.env).to_dict(), "threads": 1}
    assert b.eval_interactions == dict.fromkeys(("circle", "driving", "robot", "tower"), 190)
    assert b.curve_eval_interactions == 190
    # Experiment 1: 10 seeds on Circle and Driving, 5 on Robot, each training's seeds one population.
    assert {env: b.seeds_for(env) for env in changing_partners.ENVS} == {"circle": 10, "driving": 10, "robot": 5}
    specs = changing_partners.train_specs(b, b.seeds)
    assert len(specs) == len(changing_partners.METHODS) * 25
    tasks = training_tasks(specs, "runs")
    assert all(isinstance(t, PopulationTask) for t in tasks) and len(tasks) == 3 * len(changing_partners.METHODS)
    assert sorted({len(t.specs) for t in tasks}) == [5, 10]
    # Experiment 2: 10 runs of 500 interactions per method, drawn from at least 3 trained agents on every env.
    assert (b.adapt_runs, b.adapt_interactions) == (10, 500)
    for env in changing_partners.ENVS:
        agents = {r % b.seeds_for(env) for r in range(b.adapt_runs)}
        assert len(agents) >= 3, env
    # The user study: at least 3 trained agents per condition, every one met by some participant.
    study = user_study.train_specs(b, b.seeds)
    for algorithm in ("sili", "rili"):
        assert len([s for s in study if s.algorithm == algorithm]) == 3
    participants = user_study.participants(b.study_per_group)
    assert {k % b.seeds_for("tower") for k in range(len(participants))} == {0, 1, 2}
    assert study[0].eval_interactions == 190
    # The other budgets are as they were: one seed count for every environment.
    for name in ("smoke", "quick", "paper"):
        assert BUDGETS[name].env_seeds == {} and BUDGETS[name].seeds_for("robot", 4) == 4


@pytest.mark.parametrize("name", ["changing-partners", "new-partner", "user-study", "learning-curves"])
def test_rili_experiment_takes_the_standard_budget(name):
    args = build_parser().parse_args(["experiment", name, "--budget", "standard"])
    assert args.budget == "standard" and args.seeds is None


def test_seeds_given_hold_on_every_environment(tmp_path, monkeypatch):
    """`--seeds N` overrides the budget's seeds per environment: N everywhere."""
    from rili.experiments import run_experiment

    seen = {}
    monkeypatch.setattr(changing_partners, "run", lambda budget, seeds, ctx, command="": seen.update(
        budget=budget, seeds=seeds) or {})
    run_experiment("changing-partners", budget="standard", seeds=2, out=tmp_path)
    assert {env: seen["budget"].seeds_for(env, seen["seeds"]) for env in changing_partners.ENVS} == dict.fromkeys(
        changing_partners.ENVS, 2)
    run_experiment("changing-partners", budget="standard", out=tmp_path)
    assert seen["budget"].seeds_for("robot", seen["seeds"]) == 5 and seen["seeds"] == 10
    curves = learning_curves.train_specs(STANDARD, STANDARD.seeds, ["robot"], ["default"])
    assert sorted({s.seed for s in curves}) == list(range(5))


def smoke_sized(budget):
    """``budget`` at the smoke budget's sizes, keeping its shape: seeds per environment, the default recipe."""
    smoke = BUDGETS["smoke"]
    return dataclasses.replace(budget, train_interactions=smoke.train_interactions,
                               agent={**smoke.agent, "recipe": "default"}, checkpoint_every=smoke.checkpoint_every,
                               eval_interactions=smoke.eval_interactions, planner=smoke.planner,
                               seeds=2, env_seeds={"driving": 1})


@pytest.mark.slow
def test_the_standard_code_path_resumes_from_its_checkpoints_after_an_interruption(tmp_path, monkeypatch):
    """Experiment 1's trainings under a smoke-sized `standard` (Circle's 2 seeds as one population, Driving's 1
    alone), interrupted right after a checkpoint of each, continue from those checkpoints when run again."""
    budget = smoke_sized(STANDARD)
    specs = changing_partners.train_specs(budget, budget.seeds, envs=("circle", "driving"), methods=("rili",))
    assert [(s.env, s.seed) for s in specs] == [("circle", 0), ("circle", 1), ("driving", 0)]
    tasks = training_tasks(specs, tmp_path)
    assert [type(t) for t in tasks] == [PopulationTask, TrainTask]
    total, every = budget.train_interactions["circle"], budget.checkpoint_every
    assert total == 2 * every and budget.train_interactions["driving"] == total

    def interrupt_after_first(cls, method):
        original, calls = getattr(cls, method), []

        def wrapped(self, *args, **kwargs):
            out = original(self, *args, **kwargs)
            calls.append(self.interactions_done)
            if len(calls) == 1:
                raise KeyboardInterrupt  # as if killed right after writing it
            return out
        monkeypatch.setattr(cls, method, wrapped)
        return calls

    learned = []

    def recording(cls):
        original = cls.learn
        monkeypatch.setattr(cls, "learn", lambda self, n, **kw: learned.append(
            (cls.__name__, self.interactions_done, n)) or original(self, n, **kw))

    recording(Population)
    recording(Agent)
    saves = interrupt_after_first(Population, "save")
    with pytest.raises(KeyboardInterrupt):
        run_trainings(specs, tmp_path)
    assert saves == [every]
    saves = interrupt_after_first(Agent, "save")  # Circle finishes, Driving is interrupted in turn
    with pytest.raises(KeyboardInterrupt):
        run_trainings(specs, tmp_path)
    assert saves == [every]
    monkeypatch.undo()
    recording(Population)
    recording(Agent)
    results, _ = run_trainings(specs, tmp_path)
    # Each training started from nothing once and continued once from its checkpoint; none started over.
    assert learned == [("Population", 0, total), ("Population", every, total - every),
                       ("Agent", 0, total), ("Agent", every, total - every)]
    assert [(r["env"], r["seed"]) for r in results] == [("circle", 0), ("circle", 1), ("driving", 0)]
    for r in results:
        assert Agent.load(tmp_path / r["name"]).interactions_done == total
        assert {p: len(c) for p, c in r["costs"].items()} == dict.fromkeys(changing_partners.DYNAMICS,
                                                                            budget.eval_interactions[r["env"]])
        rows = (tmp_path / r["name"] / "progress.csv").read_text().splitlines()[1:]
        assert [int(line.split(",")[0]) for line in rows] == list(range(1, total + 1))
    # Run once more: everything is done, nothing trains.
    learned.clear()
    again, _ = run_trainings(specs, tmp_path)
    assert learned == [] and all(r["skipped"] for r in again)
