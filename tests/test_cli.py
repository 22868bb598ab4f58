"""End-to-end runs of every CLI command on tiny budgets, and its one-line errors."""

import json
import os
import subprocess
import sys

import pytest
import torch

from rili.cli import main
from rili.demo import stand_still_cost

TINY = ["--set", "hidden=32", "encoder_hidden=16", "decoder_hidden=16", "batch_size=8", "warmup=3"]


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_train_evaluate_render_and_resume(tmp_path, capsys):
    out = tmp_path / "run"
    code, stdout, _ = run(capsys, "train", "circle", "rili", "--interactions", "12", "--out", str(out),
                          "--checkpoint-every", "5", "--no-progress", *TINY)
    assert code == 0, stdout
    for name in ("run.json", "checkpoint.pt", "progress.csv"):
        assert (out / name).exists()
    assert any((out / "tb").iterdir())
    assert len((out / "progress.csv").read_text().splitlines()) == 13

    code, stdout, _ = run(capsys, "evaluate", str(out), "--interactions", "3", "--json")
    report = json.loads(stdout)
    assert set(report["partners"]) == {"dynamics1", "dynamics2", "dynamics3"}
    assert all(r["n"] == 3 and r["mean_cost"] > 0 for r in report["partners"].values())

    code, stdout, _ = run(capsys, "evaluate", str(out), "--partner", "new", "--interactions", "2")
    assert code == 0 and "new" in stdout and "average" in stdout

    code, _, _ = run(capsys, "train", "--resume", str(out), "--interactions", "15", "--no-progress")
    assert code == 0
    assert len((out / "progress.csv").read_text().splitlines()) == 16

    gif = tmp_path / "learned.gif"
    code, stdout, _ = run(capsys, "render", "circle", "--model", str(out), "--partner", "dynamics2",
                          "--interactions", "2", "--out", str(gif))
    assert code == 0 and gif.stat().st_size > 1000


@pytest.mark.parametrize("env", ["circle", "circle-n", "driving", "robot", "tower"])
def test_render_random_actions(env, tmp_path, capsys):
    gif = tmp_path / f"{env}.gif"
    code, stdout, _ = run(capsys, "render", env, "--interactions", "1", "--out", str(gif))
    assert code == 0 and gif.stat().st_size > 1000


@pytest.mark.parametrize("argv, message", [
    (["train", "pong", "rili"], "unknown environment 'pong'"),
    (["train", "circle", "dqn"], "unknown algorithm 'dqn'; accepted: sac, oracle, lili, sili, rili"),
    (["train", "circle", "rili", "--partners", "nobody"], "unknown partner 'nobody'"),
    (["train", "circle", "rili", "--switch-prob", "2"], "switch_prob"),
    (["train", "circle", "rili", "--set", "gamma=3"], "gamma"),
    (["train", "circle", "rili", "--set", "nonsense"], "KEY=VALUE"),
    (["train", "circle", "rili", "--recipe", "fast"], "unknown recipe 'fast'; accepted: paper, default"),
    (["experiment", "learning-curves", "--recipe", "fast", "--budget", "smoke"], "unknown recipe 'fast'"),
    (["evaluate", "/nonexistent/run"], "no checkpoint"),
    (["train", "--resume", "/nonexistent/run"], "not a run directory"),
    (["train", "circle", "rili", "--device", "cpu", "--set", "device=cuda"],
     "--device cpu and --set device=cuda disagree"),
    (["train", "circle", "sac", "--seeds", "1", "1"], "--seeds: seeds must differ, got [1] more than once"),
    (["train", "circle", "sac", "--seeds", "0", "-3"], "--seeds: seeds must be >= 0"),
    (["train", "circle", "sac", "--seed", "1", "--seeds", "2"], "give --seed or --seeds, not both"),
    (["train", "--resume", "/nonexistent/run", "--seeds", "2"], "--resume continues the run's own seeds"),
    (["experiment", "changing-partners", "--budget", "smoke", "--population-size", "0"],
     "--population-size must be at least 1"),
])
def test_bad_input_is_one_clear_line(argv, message, capsys):
    code, _, err = run(capsys, *argv)
    assert code == 2
    assert message in err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_a_population_trains_into_ordinary_run_directories_and_resumes(tmp_path, capsys):
    out = tmp_path / "population"
    code, stdout, _ = run(capsys, "train", "circle", "rili", "--seeds", "0", "2", "--interactions", "10", "--out",
                          str(out), "--checkpoint-every", "5", "--no-progress", *TINY)
    assert code == 0, stdout
    assert json.loads((out / "population.json").read_text())["seeds"] == [0, 2]
    for seed in (0, 2):
        member = out / f"seed-{seed}"
        assert json.loads((member / "run.json").read_text())["seed"] == seed
        assert len((member / "progress.csv").read_text().splitlines()) == 11
    code, _, _ = run(capsys, "train", "--resume", str(out), "--interactions", "12", "--no-progress")
    assert code == 0
    assert len((out / "seed-2" / "progress.csv").read_text().splitlines()) == 13
    # A member is an ordinary run: every command that takes a run takes it.
    code, stdout, _ = run(capsys, "evaluate", str(out / "seed-2"), "--interactions", "2", "--json")
    assert code == 0 and json.loads(stdout)["partners"]["dynamics1"]["n"] == 2
    gif = tmp_path / "member.gif"
    assert run(capsys, "render", "circle", "--model", str(out / "seed-0"), "--interactions", "1",
               "--out", str(gif))[0] == 0
    code, stdout, _ = run(capsys, "adapt", str(out / "seed-0"), "--partner", "new", "--method", "resume",
                          "--interactions", "3", "--out", str(tmp_path / "adapted"), "--no-progress")
    assert code == 0, stdout
    code, _, _ = run(capsys, "train", "--resume", str(out / "seed-0"), "--interactions", "13", "--no-progress")
    assert code == 0
    code, _, err = run(capsys, "train", "circle", "rili", "--seeds", "0", "2", "--out", str(out), "--no-progress")
    assert code == 2 and "already holds a population" in err


def test_experiment_status_runs_nothing_and_says_what_is_left(tmp_path, capsys):
    out = tmp_path / "results" / "new-partner"
    code, stdout, _ = run(capsys, "experiment", "new-partner", "--budget", "smoke", "--out", str(out), "--status")
    assert code == 0 and not (tmp_path / "results").exists()
    assert "robot rili default" in stdout and "0 trained, 0 evaluated" in stdout
    assert "adaptation runs: 0 of" in stdout and "CPU h so far" in stdout
    code, _, err = run(capsys, "experiment", "new-partner", "--budget", "smoke", "--recipe", "fast", "--status")
    assert code != 0 and "unknown recipe 'fast'" in err


def test_corrupt_checkpoint_is_one_clear_line(tmp_path, capsys):
    (tmp_path / "checkpoint.pt").write_bytes(b"\x00garbage")
    code, _, err = run(capsys, "evaluate", str(tmp_path))
    assert code == 2 and "not a readable rili checkpoint" in err


def test_refuses_to_overwrite_a_run(tmp_path, capsys):
    out = tmp_path / "run"
    assert run(capsys, "train", "circle", "sac", "--interactions", "4", "--out", str(out), "--no-progress",
               *TINY)[0] == 0
    code, _, err = run(capsys, "train", "circle", "sac", "--interactions", "4", "--out", str(out), "--no-progress")
    assert code == 2 and "--resume" in err


def test_set_device_is_respected(tmp_path, capsys):
    out = tmp_path / "run"
    assert run(capsys, "train", "circle", "sac", "--interactions", "2", "--out", str(out), "--no-progress", *TINY,
               "device=cpu")[0] == 0
    assert json.loads((out / "run.json").read_text())["config"]["device"] == "cpu"


def test_run_json_records_the_whole_config_and_a_resume_keeps_it(tmp_path, capsys):
    out = tmp_path / "run"
    assert run(capsys, "train", "circle", "sac", "--interactions", "3", "--out", str(out), "--no-progress",
               "--checkpoint-every", "2", *TINY)[0] == 0
    first = json.loads((out / "run.json").read_text())
    assert first["config"]["hidden"] == 32 and "gamma" in first["config"] and first["checkpoint_every"] == 2
    assert run(capsys, "train", "--resume", str(out), "--interactions", "5", "--no-progress")[0] == 0
    again = json.loads((out / "run.json").read_text())
    assert again == {**first, "interactions": 5}
    code, _, err = run(capsys, "train", "--resume", str(out), "--interactions", "4", "--no-progress")
    assert code == 2 and "another training" in err


@pytest.mark.slow
def test_demo_end_to_end_as_installed(tmp_path):
    """The README's demo through the installed console script, on a small budget."""
    out = tmp_path / "demo"
    proc = subprocess.run([sys.executable, "-m", "rili.cli", "demo", "--interactions", "25", "--out", str(out),
                           "--no-progress"], capture_output=True, text=True, timeout=600,
                          env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert proc.returncode == 0, proc.stderr
    for name in ("training.png", "training.pdf", "rili-circle.gif", "evaluation.txt"):
        assert (out / name).stat().st_size > 0
    assert "dynamics1" in (out / "evaluation.txt").read_text()


def test_pretrained_models_load_everywhere_a_run_does(tmp_path, capsys, monkeypatch):
    """A run shipped as pretrained:NAME is evaluated, rendered and adapted by name (here into a
    temporary models folder; the package's own are listed by rili.pretrained.available())."""
    import rili.model_paths as model_paths
    import rili.pretrained as pretrained

    run_dir = tmp_path / "run"
    assert run(capsys, "train", "circle", "rili", "--interactions", "8", "--out", str(run_dir), "--no-progress",
               *TINY)[0] == 0
    monkeypatch.setattr(model_paths, "MODELS_DIR", tmp_path / "models")
    monkeypatch.chdir(tmp_path)
    info = pretrained.ship(run_dir, "circle", keep=5, evaluate=3)
    assert info["buffer_kept"] == 5 and set(info["evaluation"]["mean_cost"]) == {"dynamics1", "dynamics2", "dynamics3"}
    assert "circle" in pretrained.available()
    code, stdout, _ = run(capsys, "evaluate", "pretrained:circle", "--interactions", "3", "--json")
    report = json.loads(stdout)
    assert code == 0 and report["interactions_trained"] == 8 and report["recipe"] == "default"
    assert isinstance(report["latent_r2"], float)  # the probe on the evaluation's 9 interactions
    assert run(capsys, "render", "circle", "--model", "pretrained:circle", "--interactions", "1",
               "--out", str(tmp_path / "p.gif"))[0] == 0
    assert run(capsys, "adapt", "pretrained:circle", "--partner", "new", "--method", "scratch",
               "--interactions", "4", "--no-progress")[0] == 0
    assert (tmp_path / "runs" / "pretrained-circle" / "adapt-new-scratch-s0" / "rewards.csv").exists()
    assert run(capsys, "adapt", "pretrained:circle", "--partner", "new", "--method", "transfer", "--bank-size", "3",
               "--latent-updates", "2", "--interactions", "4", "--no-progress")[0] == 0
    state = torch.load(tmp_path / "runs" / "pretrained-circle" / "adapt-new-transfer-s0" / "transfer.pt",
                       weights_only=False)
    assert state["latent_updates"] == 2 and state["config"]["bank_size"] == 3
    code, _, err = run(capsys, "evaluate", "pretrained:chess")
    assert code == 2 and "no pretrained model 'chess'; available: circle" in err




@pytest.mark.parametrize("name", ["circle", "driving", "robot"])
def test_the_shipped_models_have_learned(capsys, name):
    """pretrained:NAME on a fresh install: RILI after 3 000 interactions (rili/models/README.md: which recipe),
    well below the cost of never moving."""
    code, stdout, _ = run(capsys, "evaluate", f"pretrained:{name}", "--interactions", "30", "--json")
    report = json.loads(stdout)
    assert code == 0 and report["algorithm"] == "rili" and report["interactions_trained"] == 3000
    # What an agent that never moves costs there, played as `rili evaluate` plays (30 interactions per partner,
    # its seed 12345): Circle about 1 065, Driving 76, Robot 238.
    assert report["average_cost"] < 0.6 * stand_still_cost(name, interactions=30, seed=12345)


