"""Every input is applied or refused in one line (option, value, what is accepted; exit status 2), and a
refused command writes nothing."""

import dataclasses
import json
import os

import numpy as np
import pytest
import torch

from rili.agents import Agent
from rili.agents.config import AgentConfig, enforce_field_types, make_config
from rili.agents.transfer import TransferConfig
from rili.cli import main
from rili.demo import stand_still_costs
from rili.experiments.budgets import BUDGETS, PlannerSettings
from rili.runs import RunSpec

TINY = ["--set", "hidden=16", "encoder_hidden=16", "decoder_hidden=16", "batch_size=4", "warmup=2", "threads=1"]


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def refused(capsys, *argv) -> str:
    """The one error line of a refused command (exit status 2, no stack trace)."""
    code, _, err = run(capsys, *argv)
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and lines[0].startswith("rili: error: "), (code, err)
    assert "Traceback" not in err
    return lines[0]


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A Circle run of 3 interactions (tiny networks): what --resume, adapt and render are given."""
    out = tmp_path_factory.mktemp("inputs") / "run"
    assert main(["train", "circle", "rili", "--interactions", "3", "--out", str(out), "--no-progress", *TINY]) == 0
    return out


# --------------------------------------------------------------- declared types
@pytest.mark.parametrize("pair, accepted", [
    ("lr=abc", "lr must be a finite number, got 'abc'"),
    ("gamma=nan", "gamma must be a finite number, got 'nan'"),  # not JSON: the string
    ("gamma=NaN", "gamma must be a finite number, got nan"),  # JSON's NaN
    ("warmup=1e9x", "warmup must be an integer, got '1e9x'"),
    ("device=1", "device must be a string, got 1"),
    ("hidden=null", "hidden must be an integer, got None"),
    ("history=1.5", "history must be an integer, got 1.5"),
    ("threads=1.5", "threads must be an integer or null, got 1.5"),
    ("batch_size=2.5", "batch_size must be an integer, got 2.5"),
    ("autotune_alpha=1", "autotune_alpha must be true or false, got 1"),
    ("interaction_discount=Infinity", "interaction_discount must be a finite number or null, got inf"),
])
def test_a_wrongly_typed_set_value_is_one_line_and_writes_nothing(tmp_path, capsys, pair, accepted):
    out = tmp_path / "run"
    line = refused(capsys, "train", "circle", "rili", "--interactions", "2", "--out", out, "--no-progress",
                   "--set", pair)
    assert line == f"rili: error: {accepted}"
    assert not out.exists() and os.listdir(tmp_path) == []


def test_a_whole_float_is_an_integer_and_an_integer_a_float():
    config = make_config("rili", batch_size=2.0, lr=1, threads=4.0, interaction_discount=None)
    assert config.batch_size == 2 and type(config.batch_size) is int
    assert config.lr == 1.0 and type(config.lr) is float
    assert config.threads == 4 and type(config.threads) is int
    assert config.interaction_discount is None


def test_the_generic_check_reads_each_classes_annotations():
    for cls, field, value, message in [
        (TransferConfig, "bank_size", 2.5, "bank_size must be an integer, got 2.5"),
        (TransferConfig, "epsilon", "high", "epsilon must be a finite number, got 'high'"),
        (TransferConfig, "remember_rows", 1, "remember_rows must be true or false or null, got 1"),
        (PlannerSettings, "blocks", [1, "x"], "blocks must be a list of integers, got [1, 'x']"),
        (PlannerSettings, "segments", 1.5, "segments must be an integer or null, got 1.5"),
    ]:
        with pytest.raises(ValueError) as caught:
            cls(**{field: value})
        assert str(caught.value) == message
    with pytest.raises(ValueError, match="seeds must be an integer, got 1.5"):
        dataclasses.replace(BUDGETS["smoke"], seeds=1.5)
    assert TransferConfig(bank_size=3.0).bank_size == 3 and PlannerSettings(blocks=[1, 4.0]).blocks == (1, 4)
    with pytest.raises(ValueError, match="interactions must be an integer, got '10'"):
        RunSpec(env="circle", algorithm="rili", seed=0, interactions="10")

    @dataclasses.dataclass
    class Settings:
        count: int = 1
        scale: float = 1.0
        names: tuple[str, ...] = ()
        limits: dict[str, int] = dataclasses.field(default_factory=dict)

    settings = Settings(names=["a"], limits={"x": 2.0})
    enforce_field_types(settings)
    assert settings.names == ("a",) and settings.limits == {"x": 2} and type(settings.limits["x"]) is int
    for bad, message in [(dict(count=True), "count must be an integer, got True"),
                         (dict(limits={"x": 1.5}), "limits['x'] must be an integer, got 1.5"),
                         (dict(scale=float("inf")), "scale must be a finite number, got inf")]:
        with pytest.raises(ValueError) as caught:
            enforce_field_types(Settings(**bad))
        assert str(caught.value) == message
    enforce_field_types(Settings(scale=float("inf")), infinite_ok=frozenset({"scale"}))


def test_every_field_of_the_agent_config_has_a_type_the_check_knows():
    """A field whose annotation the check would wave through (an unknown form) is a gap: none has one."""
    import types
    import typing

    known = (bool, int, float, str)
    for name, annotation in typing.get_type_hints(AgentConfig).items():
        union = typing.get_origin(annotation) in (typing.Union, types.UnionType)
        parts = [a for a in typing.get_args(annotation) if a is not type(None)] if union else [annotation]
        for part in parts:
            part = typing.get_args(part)[0] if typing.get_origin(part) is tuple else part
            assert part in known, (name, annotation)


# --------------------------------------------------------------- counts and folders
@pytest.mark.parametrize("argv, message", [
    (["--interactions", "0"], "--interactions must be at least 1, got 0"),
    (["--interactions", "-3"], "--interactions must be at least 1, got -3"),
    (["--checkpoint-every", "0"], "--checkpoint-every must be at least 1, got 0"),
])
def test_no_training_of_nothing(tmp_path, capsys, argv, message):
    out = tmp_path / "run"
    line = refused(capsys, "train", "circle", "rili", "--out", out, "--no-progress", *argv, *TINY)
    assert line == f"rili: error: {message}"
    assert not out.exists()


def test_the_run_spec_itself_refuses_no_training(tmp_path):
    with pytest.raises(ValueError, match="interactions must be at least 1, got 0"):
        RunSpec(env="circle", algorithm="rili", seed=0, interactions=0)
    with pytest.raises(ValueError, match="checkpoint_every must be at least 1 interaction, got 0"):
        RunSpec(env="circle", algorithm="rili", seed=0, interactions=5, checkpoint_every=0)


def test_out_naming_a_file_is_refused(tmp_path, capsys):
    existing = tmp_path / "notes.txt"
    existing.write_text("mine\n")
    for argv in (["train", "circle", "rili", "--interactions", "2", "--no-progress", *TINY],
                 ["experiment", "changing-partners", "--budget", "smoke"],
                 ["demo", "--interactions", "2", "--no-progress"]):
        line = refused(capsys, *argv, "--out", existing)
        assert line == f"rili: error: --out {existing} is an existing file; accepted: a folder (new, or one " + (
            "an experiment wrote)" if argv[0] == "experiment" else "this command wrote)")
    line = refused(capsys, "experiment", "changing-partners", "--budget", "smoke", "--out", tmp_path / "exp",
                   "--runs", existing)
    assert "--runs" in line and str(existing) in line
    line = refused(capsys, "experiment", "changing-partners", "--budget", "smoke", "--out", tmp_path / "exp",
                   "--jobs", "0")
    assert line == "rili: error: --jobs must be an integer >= 1, got 0"
    assert sorted(os.listdir(tmp_path)) == ["notes.txt"] and existing.read_text() == "mine\n"


# --------------------------------------------------------------- options that would be ignored
@pytest.mark.parametrize("argv, named", [
    (["--set", "hidden=999"], "--set"),
    (["--partners", "new"], "--partners"),
    (["--recipe", "paper"], "--recipe"),
    (["--device", "cpu"], "--device"),
    (["--switch-prob", "0.5"], "--switch-prob"),
    (["--seed", "3"], "--seed"),
    (["--out", "elsewhere"], "--out"),
])
def test_resume_refuses_what_would_change_the_training(trained, capsys, argv, named):
    before = (trained / "run.json").read_text(), (trained / "checkpoint.pt").read_bytes()
    line = refused(capsys, "train", "--resume", trained, "--interactions", "4", "--no-progress", *argv)
    assert f"continues the training its run.json records; {named} would change it: drop it" in line
    assert ((trained / "run.json").read_text(), (trained / "checkpoint.pt").read_bytes()) == before


def test_resume_names_every_refused_option_at_once(trained, capsys):
    line = refused(capsys, "train", "circle", "sac", "--resume", trained, "--device", "cpu", "--set", "lr=1")
    assert "ENV, ALGO, --device, --set would change it: drop them" in line


def test_transfer_options_are_refused_for_other_methods(trained, capsys, tmp_path):
    for method in ("scratch", "resume"):
        line = refused(capsys, "adapt", trained, "--partner", "new", "--method", method, "--bank-size", "0",
                       "--out", tmp_path / method, "--no-progress")
        assert line == f"rili: error: --bank-size: for --method transfer only, not {method}; drop it"
    line = refused(capsys, "adapt", trained, "--partner", "new", "--method", "scratch", "--epsilon", "0.1",
                   "--latent-updates", "2", "--out", tmp_path / "x", "--no-progress")
    assert "--epsilon, --latent-updates: for --method transfer only" in line
    line = refused(capsys, "adapt", trained, "--partner", "new", "--method", "transfer", "--bank-size", "0",
                   "--out", tmp_path / "t", "--no-progress")
    assert line == "rili: error: bank size must be at least 1, got 0"
    line = refused(capsys, "adapt", trained, "--partner", "new", "--method", "scratch", "--interactions", "0",
                   "--out", tmp_path / "z", "--no-progress")
    assert line == "rili: error: --interactions must be at least 1, got 0"
    assert os.listdir(tmp_path) == []
    # without transfer options, scratch runs
    assert run(capsys, "adapt", trained, "--partner", "new", "--method", "scratch", "--interactions", "2",
               "--out", tmp_path / "ok", "--no-progress")[0] == 0


def test_render_refuses_a_model_of_another_environment(trained, capsys, tmp_path):
    gif = tmp_path / "driving.gif"
    line = refused(capsys, "render", "driving", "--model", trained, "--out", gif, "--interactions", "1")
    assert "is a model for rili/Circle-v0, not for driving" in line
    line = refused(capsys, "render", "circle", "--out", gif, "--interactions", "0")
    assert line == "rili: error: --interactions must be at least 1, got 0"
    assert not gif.exists()


# --------------------------------------------------------------- the cost of never moving
def test_the_stand_still_cost_is_what_evaluate_measures_for_zero_actions():
    """The demo's and the tests' reference is played, not copied: an agent evaluated with zero actions at
    every step, one partner at a time as `Agent.evaluate` plays, costs exactly that."""
    agent = Agent("circle", "sac", hidden=16, threads=1)
    measured = stand_still_costs("circle", interactions=20, seed=7)
    assert set(measured) == {"dynamics1", "dynamics2", "dynamics3"}
    for name, cost in measured.items():
        env = agent.make_env(partner=name, switch_prob=0.0)
        played = agent.rollout(env, 20, seed=7, policy=lambda obs, t: np.zeros(agent.act_dim))
        assert cost == pytest.approx(float(np.mean(played["costs"])))
    # Circle: about 1 050 per interaction (measured on 2026-12-24, 50 interactions per partner, seed 12345)
    assert all(900 < cost < 1200 for cost in measured.values()), measured
    assert stand_still_costs("circle", interactions=20, seed=8) != measured  # it is measured, not a constant
    with pytest.raises(ValueError, match="interactions must be >= 1"):
        stand_still_costs("circle", interactions=0)


def test_a_run_records_its_values_with_their_declared_types(tmp_path, capsys):
    out = tmp_path / "run"
    assert run(capsys, "train", "circle", "sac", "--interactions", "2", "--out", out, "--no-progress",
               *TINY, "batch_size=3.0")[0] == 0
    config = json.loads((out / "run.json").read_text())["config"]
    assert config["batch_size"] == 3 and isinstance(config["batch_size"], int)
    assert torch.load(out / "checkpoint.pt", weights_only=False)["config"]["batch_size"] == 3
