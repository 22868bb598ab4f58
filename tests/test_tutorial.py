"""docs/your-own-task.md runs: its excerpts are the example's code, and its commands and Python, at a tiny budget."""

import re
import shlex
import shutil
from pathlib import Path

import pytest

import rili.agents.agent
from rili.cli import main

ROOT = Path(__file__).resolve().parents[1]
TUTORIAL = ROOT / "docs" / "your-own-task.md"
TINY = {"hidden": 32, "encoder_hidden": 16, "decoder_hidden": 16, "batch_size": 8, "warmup": 3}
SMALL_INTERACTIONS = {"train": "8", "evaluate": "2", "render": "1", "adapt": "3", "check": "1"}


def blocks(language: str) -> list[str]:
    return re.findall(rf"```{language}\n(.*?)```", TUTORIAL.read_text(), flags=re.S)


def test_the_tutorial_shows_the_example_as_it_is():
    source = (ROOT / "examples" / "handover.py").read_text()
    excerpts = [b for b in blocks("python") if "def " in b and "Agent(" not in b]
    assert len(excerpts) == 2
    for excerpt in excerpts:
        for line in excerpt.splitlines():
            assert line in source, f"docs/your-own-task.md shows a line examples/handover.py does not have: {line!r}"


@pytest.fixture
def user_folder(tmp_path, monkeypatch):
    """A folder of the user's own holding handover.py, as the tutorial says; every agent built tiny."""
    shutil.copy(ROOT / "examples" / "handover.py", tmp_path / "handover.py")
    monkeypatch.chdir(tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))
    make_config = rili.agents.agent.make_config
    monkeypatch.setattr(rili.agents.agent, "make_config",
                        lambda algorithm, recipe=None, env=None, **kw: make_config(algorithm, recipe, env,
                                                                                   **{**TINY, **kw}))
    return tmp_path


def shrunk(command: str) -> list[str]:
    """The command's arguments with every interaction count cut to a few."""
    argv = shlex.split(command)[1:]
    for i, arg in enumerate(argv[:-1]):
        if arg == "--interactions":
            argv[i + 1] = SMALL_INTERACTIONS[argv[0]]
    return argv + (["--no-progress"] if argv[0] in ("train", "adapt") else [])


@pytest.mark.slow
def test_every_command_of_the_tutorial_runs(user_folder, capsys):
    commands = [line for block in blocks("bash") for line in block.splitlines() if line.startswith("rili ")]
    assert [c.split()[1] for c in commands] == ["check", "train", "train", "train", "evaluate", "render", "train",
                                                "adapt"]
    for command in commands:
        code = main(shrunk(command))
        out, err = capsys.readouterr()
        assert code == 0, f"{command}: {err or out}"
    assert (user_folder / "handover-shy.gif").stat().st_size > 1000
    assert any((user_folder / "runs" / "handover-rili" / "seed-0").glob("adapt-mirror-transfer*"))


@pytest.mark.slow
def test_the_tutorials_python_runs(user_folder):
    (code,) = [b for b in blocks("python") if "Agent(" in b]
    code = code.replace("agent.learn(1000)", "agent.learn(8, progress=False)").replace("interactions=190",
                                                                                       "interactions=2")
    exec(compile(code, str(TUTORIAL), "exec"), {})
    assert (user_folder / "handover-rili.pt").exists()
