"""An environment of the user's own (examples/handover.py): named by entry point, Gymnasium id or instance,
checked against the contract, its rewards scaled whatever their unit, and every command run on it."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import rili
from rili.agents import Agent
import rili.envs
from rili.agents.agent import derived_reward_scale
from rili.cli import main
from rili.envs.checker import PartnerEnvError, check_partner_env

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # examples/ as a package, as a user's own module on the path

from examples.handover import HandoverEnv  # noqa: E402

ENTRY = "examples.handover:HandoverEnv"
TINY = {"hidden": 32, "encoder_hidden": 16, "decoder_hidden": 16, "batch_size": 8, "warmup": 3}
TINY_SET = ["--set", *(f"{k}={v}" for k, v in TINY.items())]


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


# --- naming an environment --------------------------------------------------------------------------------------

def test_an_entry_point_an_instance_and_a_gymnasium_id_name_the_same_environment():
    assert rili.envs.env_id(ENTRY) == ENTRY
    assert rili.envs.env_id(HandoverEnv()) == ENTRY
    if "examples/Handover-v0" not in gym.registry:
        gym.register("examples/Handover-v0", entry_point=ENTRY)
    assert rili.envs.env_id("examples/Handover-v0") == "examples/Handover-v0"
    for name in (ENTRY, "examples/Handover-v0"):
        env = rili.envs.make(name, horizon=3)
        assert isinstance(env, HandoverEnv) and env.horizon == 3
    # a built-in by its entry point is the built-in
    assert rili.envs.env_id("rili.envs.circle:CircleEnv") == "rili/Circle-v0"


def test_an_agent_on_an_instance_remembers_how_to_make_it_again(tmp_path):
    agent = Agent(HandoverEnv(horizon=3, reward_unit=2.0), "rili", seed=0, **TINY)
    assert agent.env_name == ENTRY and agent.env_kwargs == {"horizon": 3, "reward_unit": 2.0}
    agent.learn(6, progress=False)
    path = agent.save(tmp_path / "agent.pt")
    # a new process, which imports nothing of the example by hand, makes the environment from the checkpoint
    script = ("import sys; from rili.agents import Agent; a = Agent.load(sys.argv[1]); e = a.make_env(); "
              "print(type(e).__name__, e.horizon, e.reward_unit, a.reward_scale)")
    out = subprocess.run([sys.executable, "-c", script, str(path)], capture_output=True, text=True, cwd=ROOT,
                         check=True).stdout.split()
    assert out == ["HandoverEnv", "3", "2.0", str(agent.reward_scale)]


def test_an_instance_with_env_kwargs_is_refused():
    with pytest.raises(ValueError, match="instance"):
        Agent(HandoverEnv(), "rili", env_kwargs={"horizon": 3})


@pytest.mark.parametrize("name, message", [
    ("examples.nosuchmodule:Env", "module 'examples.nosuchmodule' does not import (ModuleNotFoundError"),
    ("examples.handover:NoSuchEnv", "module 'examples.handover' has no 'NoSuchEnv'"),
    ("examples.handover:reach", "is not a PartnerEnv subclass"),
    ("gymnasium.envs.classic_control:CartPoleEnv", "is not a PartnerEnv subclass"),
    ("CartPole-v1", "is not a PartnerEnv"),
    ("handover", "unknown environment 'handover'; accepted: circle, circle-n, driving, robot, tower, a registered"),
])
def test_a_name_that_is_no_partner_environment_is_one_clear_error(name, message):
    with pytest.raises(ValueError) as info:
        rili.envs.make(name)
    assert message in str(info.value) and "\n" not in str(info.value)


def test_a_module_that_fails_to_import_is_one_line(tmp_path, monkeypatch):
    (tmp_path / "broken_task.py").write_text("import numpy\nraise RuntimeError('the lab machine is offline')\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(ValueError, match=r"module 'broken_task' does not import \(RuntimeError: the lab machine"):
        rili.envs.make("broken_task:Env")


def test_keyword_arguments_that_do_not_fit_name_the_accepted_ones():
    with pytest.raises(ValueError, match="accepted: partners, switch_prob, render_mode, horizon, max_move, "
                                         "reward_unit"):
        rili.envs.make(ENTRY, height=3)


# --- the contract checker ---------------------------------------------------------------------------------------

def test_the_example_and_every_builtin_pass_the_checker():
    passed = []
    check_partner_env(HandoverEnv(render_mode="rgb_array"), report=passed.append)
    assert len(passed) >= 8
    for name in rili.envs.ENVIRONMENTS:
        check_partner_env(rili.envs.make(name))


class WrongObservationShape(HandoverEnv):
    def begin_interaction(self):
        return np.zeros(3)


class RewardNotANumber(HandoverEnv):
    def advance(self, action):
        obs, _ = super().advance(action)
        return obs, float("nan")


class StrategyVectorTooLong(HandoverEnv):
    def strategy_vector(self, x):
        return np.array([x, x])


class UnseededRandomness(HandoverEnv):
    def initial_strategy(self, rng):
        return float(np.random.default_rng().uniform(-1, 1))  # ignores the rng it is given


class NotRemakeable(HandoverEnv):
    def __init__(self, settings):  # empties the dict it was given, so the same arguments cannot make it again
        super().__init__(horizon=settings.pop("horizon"))


class BadFrame(HandoverEnv):
    def render_frame(self):
        return np.zeros((4, 4), dtype=np.float64)


class NoPartners(HandoverEnv):
    def builtin_partners(self):
        return {}


@pytest.mark.parametrize("cls, kwargs, method", [
    (WrongObservationShape, {}, "begin_interaction"),
    (RewardNotANumber, {}, "advance"),
    (StrategyVectorTooLong, {}, "strategy_vector"),
    (UnseededRandomness, {}, "initial_strategy"),
    (BadFrame, {"render_mode": "rgb_array"}, "render_frame"),
])
def test_each_broken_environment_fails_naming_the_method(cls, kwargs, method):
    try:
        env = cls(**kwargs)
    except Exception as exc:  # the base class may already refuse it as it is made
        assert method in str(exc)
        return
    with pytest.raises(PartnerEnvError) as info:
        check_partner_env(env)
    assert str(info.value).startswith(method) or method in str(info.value), str(info.value)


def test_an_environment_without_partners_is_refused_as_it_is_made():
    with pytest.raises(ValueError, match="builtin_partners"):
        NoPartners()


def test_an_environment_that_cannot_be_made_again_fails_the_checker():
    with pytest.raises(PartnerEnvError, match="init_kwargs"):
        check_partner_env(NotRemakeable(settings={"horizon": 3}))


def test_rili_check_passes_the_example_and_fails_a_broken_one(capsys, monkeypatch, tmp_path):
    code, out, _ = run(capsys, "check", ENTRY, "--env-arg", "horizon=4")
    assert code == 0 and "all checks passed" in out
    (tmp_path / "broken_handover.py").write_text(
        "import numpy as np\nfrom examples.handover import HandoverEnv\n"
        "class Env(HandoverEnv):\n    def strategy_vector(self, x):\n        return np.array([x, x])\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    code, out, err = run(capsys, "check", "broken_handover:Env")
    assert code == 1 and "FAIL  Env.strategy_vector(): expected a finite vector of strategy_dim = 1" in out and "does not follow the PartnerEnv contract" in err
    code, _, err = run(capsys, "train", "broken_handover:Env", "rili", "--out", str(tmp_path / "never"))
    assert code == 2 and err.count("\n") == 1 and not (tmp_path / "never").exists()
    assert "broken_handover:Env does not follow the PartnerEnv contract: Env.strategy_vector(): expected" in err
    code, _, err = run(capsys, "check", "broken_handover:Missing")
    assert code == 2 and err.count("\n") == 1 and "has no 'Missing'" in err


# --- the reward scale -------------------------------------------------------------------------------------------

@pytest.mark.parametrize("mean_abs, scale", [(106.0, 0.01), (12.4, 0.01), (520.0, 0.01), (1.0, 1.0), (0.05, 100.0),
                                             (0.1, 1.0), (9.99, 1.0), (10.0, 0.01), (2.6e4, 1e-4)])
def test_the_derived_scale_brings_the_mean_reward_into_a_tenth_to_ten(mean_abs, scale):
    rewards = -mean_abs * np.ones(7)
    assert derived_reward_scale(rewards) == pytest.approx(scale)
    assert 0.1 <= mean_abs * derived_reward_scale(rewards) < 10


def test_all_zero_rewards_keep_the_provisional_scale():
    assert derived_reward_scale(np.zeros(5)) == 1.0


def test_the_default_recipe_learns_the_same_at_any_reward_unit():
    """A task's reward in other units is scaled back to the same numbers: the costs per unit agree."""
    costs, scales = [], []
    for unit in (1.0, 100.0):
        agent = Agent(ENTRY, "rili", seed=0, env_kwargs={"reward_unit": unit}, **TINY)
        agent.learn(30, progress=False)
        scales.append(agent.reward_scale)
        costs.append(agent.evaluate(["reach"], interactions=10)["reach"]["mean_cost"] / unit)
    assert scales == [1.0, 0.01]
    assert costs[0] == pytest.approx(costs[1], rel=0.05)


def test_the_paper_recipe_keeps_its_fixed_scale():
    agent = Agent(ENTRY, "rili", recipe="paper", seed=0, **TINY)
    agent.learn(4, progress=False)
    assert agent.config.reward_scale == agent.reward_scale == 0.01


# --- every command on the example -------------------------------------------------------------------------------

@pytest.mark.slow
def test_train_evaluate_render_adapt_and_learning_curves_on_the_example(tmp_path, capsys):
    out = tmp_path / "handover"
    code, stdout, _ = run(capsys, "train", ENTRY, "rili", "--env-arg", "horizon=4", "reward_unit=10",
                          "--interactions", "10", "--out", str(out), "--no-progress", *TINY_SET)
    assert code == 0, stdout
    record = json.loads((out / "run.json").read_text())
    assert record["env"] == ENTRY and record["env_kwargs"]["horizon"] == 4
    code, stdout, _ = run(capsys, "evaluate", str(out), "--interactions", "3", "--json")
    report = json.loads(stdout)
    assert set(report["partners"]) == {"reach", "shy", "sweep"}
    # every step's cost is a distance times 10, at most the box's diagonal plus the start's distance
    assert all(0 < r["mean_cost"] < 4 * 10 * 4 for r in report["partners"].values())
    code, stdout, _ = run(capsys, "evaluate", str(out), "--partner", "mirror", "--interactions", "2")
    assert code == 0 and "mirror" in stdout
    gif = tmp_path / "handover.gif"
    code, _, _ = run(capsys, "render", "--model", str(out), "--interactions", "1", "--out", str(gif))
    assert code == 0 and gif.stat().st_size > 1000
    code, _, err = run(capsys, "render", "circle", "--model", str(out), "--out", str(gif))
    assert code == 2 and "is a model for examples.handover:HandoverEnv, not for circle" in err
    code, _, _ = run(capsys, "adapt", str(out), "--partner", "mirror", "--method", "transfer", "--interactions", "4",
                     "--no-progress")
    assert code == 0 and any(out.glob("adapt-mirror-transfer*"))
    code, _, err = run(capsys, "train", ENTRY, "rili", "--env-arg", "height=3", "--out", str(tmp_path / "x"))
    assert code == 2 and "accepted: partners, switch_prob" in err and not (tmp_path / "x").exists()
    code, _, err = run(capsys, "train", ENTRY, "rili", "--env-arg", "horizon", "--out", str(tmp_path / "x"))
    assert code == 2 and "KEY=VALUE" in err

    curves = tmp_path / "curves"
    code, stdout, _ = run(capsys, "experiment", "learning-curves", "--budget", "smoke", "--seeds", "1",
                          "--env", ENTRY, "--recipe", "default", "--out", str(curves))
    assert code == 0, stdout
    text = (curves / "stats.md").read_text()
    assert ENTRY in text and (curves / "learning-curves.png").exists()


@pytest.mark.slow
def test_a_killed_training_on_the_example_resumes_by_its_directory(tmp_path):
    """SIGKILL mid-training, then `rili train --resume DIR` in a new process: it finishes from its checkpoint."""
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "rili", "train", ENTRY, "rili", "--interactions", "40", "--out", str(out),
           "--checkpoint-every", "5", "--no-progress", *TINY_SET]
    proc = subprocess.Popen(cmd, cwd=tmp_path, env={**os.environ, "PYTHONPATH": str(ROOT)},
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.time() + 120
    while time.time() < deadline and not (out / "checkpoint.pt").exists():
        time.sleep(0.2)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert (out / "checkpoint.pt").exists(), proc.stderr.read().decode()
    done = len((out / "progress.csv").read_text().splitlines()) - 1
    assert 5 <= done < 40
    finished = subprocess.run([sys.executable, "-m", "rili", "train", "--resume", str(out), "--no-progress"], cwd=tmp_path, capture_output=True, text=True,
                              env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert finished.returncode == 0, finished.stderr
    assert json.loads((out / "run.json").read_text())["env"] == ENTRY
    rows = (out / "progress.csv").read_text().splitlines()[1:]  # resumed from its last checkpoint, to the end
    assert [int(row.split(",")[0]) for row in rows] == list(range(1, 41))
