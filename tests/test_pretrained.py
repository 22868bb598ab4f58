"""The shipped models (rili/models) and the command that remakes them, ``python -m rili.pretrained train``."""

import ast
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

import rili
import rili.pretrained as pretrained
from rili.agents import Agent, make_config
from rili.model_paths import MODELS, MODELS_DIR
from rili.runs import resolved_config

PACKAGE = Path(rili.__file__).resolve().parent
NOT_COMPARED = ("device", "threads", "buffer_size")  # buffer_size: a shipped model's is its slimmed buffer's capacity

# The configuration fields in which a shipped model differs from today's `default` for its environment and algorithm,
# where one was trained under an earlier `default`: what `python -m rili.pretrained train --only NAME` fixes. Every
# model was remade on 2026-12-24, so none; a change of recipe that forgets to retrain fails below.
DIFFERS_FROM_DEFAULT: dict[str, tuple[str, ...]] = {}


def config_differences(name):
    agent = Agent.load(f"pretrained:{name}")
    have = agent.config.to_dict()
    want = make_config(agent.algorithm, "default", agent.env_name).to_dict()
    return {k: (have[k], want[k]) for k in want if k not in NOT_COMPARED and have[k] != want[k]}


def readme_row(name, models_dir=MODELS_DIR):
    rows = [line for line in (Path(models_dir) / "README.md").read_text().splitlines()
            if line.startswith(f"| `{name}` |")]
    assert len(rows) == 1, f"README.md has {len(rows)} rows for {name}"
    return rows[0]


@pytest.mark.parametrize("name", list(MODELS))
def test_every_shipped_model_loads_and_names_its_recipe(name):
    spec = pretrained.SPECS[name]
    agent = Agent.load(f"pretrained:{name}")
    assert (agent.algorithm, agent.env_name) == (spec.algorithm, rili.envs.env_id(spec.env))
    assert agent.interactions_done == spec.interactions
    info = json.loads((MODELS_DIR / MODELS[name] / "run.json").read_text())
    assert agent.config.recipe == info["train"]["config"]["recipe"] == "default"
    assert agent.config.recipe in readme_row(name)


@pytest.mark.parametrize("name", [
    pytest.param(name, marks=pytest.mark.xfail(strict=True, reason=(
        f"trained under an earlier `default`: differs in {', '.join(DIFFERS_FROM_DEFAULT[name])}; "
        "python -m rili.pretrained train --all retrains it")))
    if name in DIFFERS_FROM_DEFAULT else name for name in MODELS])
def test_every_shipped_model_is_todays_default(name):
    """What `rili train ENV ALGO` gives today is what is shipped (apart from device, threads and the buffer kept)."""
    assert config_differences(name) == {}


@pytest.mark.parametrize("name", list(MODELS))
def test_the_shipped_models_differ_from_default_only_where_listed(name):
    """The xfail above hides no other difference: every field that differs is one DIFFERS_FROM_DEFAULT lists."""
    assert set(config_differences(name)) <= set(DIFFERS_FROM_DEFAULT.get(name, ()))


def imported_modules(path):
    """The modules ``path`` imports anywhere (top level or inside functions)."""
    out = set()
    for node in ast.walk(ast.parse(Path(path).read_text())):
        if isinstance(node, ast.Import):
            out |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            out.add(node.module)
    return out


def test_the_agents_and_the_models_import_one_way():
    """rili.pretrained imports the agents; the agents resolve pretrained:NAME through rili.model_paths, which
    imports nothing of the agents: no cycle agent.py <-> pretrained.py."""
    for path in (PACKAGE / "agents").glob("*.py"):
        assert "rili.pretrained" not in imported_modules(path), path
    assert not any(m == "rili.agents" or m.startswith("rili.agents.") or m == "rili.pretrained"
                   for m in imported_modules(PACKAGE / "model_paths.py"))
    code = "import sys, rili.model_paths; assert not any(m.startswith('rili.agents') for m in sys.modules)"
    subprocess.run([sys.executable, "-c", code], check=True, env={**os.environ, "PYTHONPATH": str(PACKAGE.parent)})


def pretrained_command(*argv, cwd):
    return subprocess.run([sys.executable, "-m", "rili.pretrained", *argv], capture_output=True, text=True,
                          timeout=600, cwd=cwd,
                          env={**os.environ, "PYTHONPATH": str(PACKAGE.parent), "OMP_NUM_THREADS": "1"})


@pytest.mark.slow
def test_train_ships_a_model_writes_its_row_and_a_second_call_skips(tmp_path):
    models = tmp_path / "models"
    argv = ["train", "--only", "tower-sili", "--interactions", "30", "--work", "tmp", "--models-dir", str(models),
            "--no-progress"]
    first = pretrained_command(*argv, cwd=tmp_path)
    assert first.returncode == 0, first.stderr
    folder = models / "tower" / "sili"
    for file in ("checkpoint.pt", "bank.pt", "run.json"):
        assert (folder / file).stat().st_size > 0, file
    run_dir = tmp_path / "tmp" / "tower-sili"
    assert json.loads((run_dir / "trained.json").read_text())["interactions"] == 30
    info = json.loads((folder / "run.json").read_text())
    assert info["train"] == json.loads((run_dir / "run.json").read_text())
    assert info["train"]["config"] == resolved_config("sili", {"recipe": "default"}, "tower")
    evaluation = info["evaluation"]
    assert (evaluation["interactions_per_partner"], evaluation["seed"]) == (190, 12345)
    assert list(evaluation["mean_cost"]) == ["bottom-up", "top-down", "middle-out-a", "middle-out-b", "ends-in"]
    assert evaluation["trained_partners"] == ["bottom-up", "top-down", "middle-out-a", "middle-out-b"]
    # The shipped model is what `rili evaluate --interactions 190` measures of it.
    agent = Agent.load(folder)
    assert agent.interactions_done == 30 and agent.buffer.capacity == 30 and agent.config.recipe == "default"
    again = agent.evaluate(partners=["top-down"], interactions=190, seed=12345)
    assert again["top-down"]["mean_cost"] == pytest.approx(evaluation["mean_cost"]["top-down"])
    row = readme_row("tower-sili", models)
    costs = evaluation["mean_cost"]
    assert "SILI, recipe `default`, Tower" in row and "30 interactions" in row and "seed 0" in row
    assert " / ".join(f"{p} {costs[p]:.1f}" for p in evaluation["trained_partners"]) in row
    assert f"never trained with: ends-in {costs['ends-in']:.1f}" in row
    assert f"commit `{info['shipped']['commit']}`" in row and info["shipped"]["date"] in row
    assert "`tower`" not in (models / "README.md").read_text()  # only the models the folder holds

    stamps = {p: p.stat().st_mtime_ns for p in (run_dir / "checkpoint.pt", folder / "checkpoint.pt", folder / "run.json")}
    second = pretrained_command(*argv, cwd=tmp_path)
    assert second.returncode == 0, second.stderr
    assert "trained already" in second.stdout and "shipped already" in second.stdout
    assert {p: p.stat().st_mtime_ns for p in stamps} == stamps


@pytest.mark.slow
def test_train_resumes_a_killed_training_and_reships_an_unfinished_folder(tmp_path, monkeypatch, capsys):
    work, models = tmp_path / "work", tmp_path / "models"
    argv = ["train", "--only", "tower-sili", "--interactions", "30", "--checkpoint-every", "10", "--work", str(work),
            "--models-dir", str(models), "--no-progress"]
    save, saves, learned = Agent.save, [], []

    def killed_after_first_checkpoint(self, path):
        out = save(self, path)
        saves.append(self.interactions_done)
        if len(saves) == 1:
            raise KeyboardInterrupt  # as if killed right after it
        return out

    monkeypatch.setattr(Agent, "save", killed_after_first_checkpoint)
    assert pretrained.main(argv) == 130
    assert "rerun the same command to continue" in capsys.readouterr().err
    run_dir = work / "tower-sili"
    assert saves == [10] and not (run_dir / "trained.json").exists() and not (models / "tower").exists()

    monkeypatch.setattr(Agent, "save", save)
    learn = Agent.learn
    monkeypatch.setattr(Agent, "learn", lambda self, n, **kw: learned.append((self.interactions_done, n))
                        or learn(self, n, **kw))
    assert pretrained.main(argv) == 0
    assert learned == [(10, 20)]  # continued from the checkpoint, not from scratch
    rows = (run_dir / "progress.csv").read_text().splitlines()[1:]
    assert [int(r.split(",")[0]) for r in rows] == list(range(1, 31))
    folder = models / "tower" / "sili"
    assert Agent.load(folder).interactions_done == 30

    # A folder left unfinished (its run.json not matching its checkpoint) is shipped again; a whole one is not.
    assert pretrained.is_shipped(run_dir, "tower-sili", 190, models)
    info = json.loads((folder / "run.json").read_text())
    (folder / "run.json").write_text(json.dumps({**info, "checkpoint_sha256": "0" * 64}))
    assert not pretrained.is_shipped(run_dir, "tower-sili", 190, models)
    capsys.readouterr()
    assert pretrained.main(argv) == 0
    out = capsys.readouterr().out
    assert "trained already" in out and "shipped into" in out
    assert pretrained.is_shipped(run_dir, "tower-sili", 190, models)

    # The run ships as a model of its own name too (the older form and `ship`), into any models folder.
    other = tmp_path / "other"
    assert pretrained.main(["ship", str(run_dir), "tower-sili", "--keep", "5", "--models-dir", str(other)]) == 0
    assert Agent.load(other / "tower" / "sili").buffer.capacity == 5
    assert pretrained.main([str(run_dir), "tower-sili", "--keep", "6", "--models-dir", str(other)]) == 0
    assert Agent.load(other / "tower" / "sili").buffer.capacity == 6
    assert "| `tower-sili` |" in (other / "README.md").read_text()


@pytest.mark.parametrize("argv, message", [
    (["train"], "one of the arguments --all --only is required"),
    (["train", "--only", "chess"], "invalid choice: 'chess'"),
    (["train", "--all", "--only", "circle"], "not allowed with argument"),
    (["/nonexistent/run", "chess"], "invalid choice: 'chess'"),
])
def test_bad_arguments_are_one_clear_line(argv, message, capsys):
    with pytest.raises(SystemExit) as exit_:
        pretrained.main(argv)
    assert exit_.value.code == 2
    assert message in capsys.readouterr().err.strip().splitlines()[-1]


@pytest.mark.parametrize("argv, message", [
    (["train", "--only", "circle", "--interactions", "0"], "--interactions must be at least 1, got 0"),
    (["train", "--only", "circle", "--threads", "0"], "--threads must be at least 1, got 0"),
    (["ship", "/nonexistent/run", "circle"], "no checkpoint at /nonexistent/run"),
])
def test_bad_values_are_one_clear_line(argv, message, capsys, tmp_path):
    assert pretrained.main([*argv, *(["--work", str(tmp_path)] if argv[0] == "train" else [])]) == 2
    assert capsys.readouterr().err.strip().splitlines() == [f"python -m rili.pretrained: error: {message}"]
    assert not list(tmp_path.iterdir())  # nothing written
