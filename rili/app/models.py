"""The trained Tower models a server holds: found in a model directory, loaded once, and the
learners made from them (:mod:`rili.app.learner`), with RILI-Transfer's bank beside each model."""

from __future__ import annotations

import copy
import hashlib
import threading
from dataclasses import dataclass
from pathlib import Path

import torch

from rili.agents.agent import Agent, read_checkpoint
from rili.agents.bank import TrajectoryBank, agent_bank
from rili.agents.transfer import TransferConfig
from rili.app import CONDITIONS
from rili.app.learner import AgentLearner, Learner, TransferLearner

BASE_ALGORITHM = {"transfer": "rili", "sili": "sili", "rili": "rili"}
"""Which trained model each condition starts from (its subfolder of a model directory)."""

DEFAULT_MODEL_DIR = Path(__file__).resolve().parent.parent / "models" / "tower"
"""The pretrained Tower models shipped in the package (see ``rili/models/tower/README.md``)."""

BANK_FORMAT = "rili-app-bank-v1"
BANK_FILE = "bank.pt"  # beside a model's checkpoint.pt


def portable_critic(critic: dict[str, torch.Tensor], template: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """A twin critic's weights in the layout of ``template`` (this rili's ``TwinCritic``).

    Two layouts exist: two separate MLPs (``q1.0.weight`` ... ``q2.4.bias``) and one ensemble
    with both members' layers stacked (``weights.i`` of shape (2, in, out), ``biases.i`` of
    shape (2, 1, out)). They hold the same numbers, so a model trained with one ships for the other.
    """
    if set(critic) == set(template):
        return critic
    if "weights.0" in template and "q1.0.weight" in critic:
        out = {}
        for i in range(3):
            out[f"weights.{i}"] = torch.stack([critic[f"q{q}.{2 * i}.weight"].t() for q in (1, 2)]).contiguous()
            out[f"biases.{i}"] = torch.stack([critic[f"q{q}.{2 * i}.bias"] for q in (1, 2)]).unsqueeze(1)
        return out
    if "q1.0.weight" in template and "weights.0" in critic:
        out = {}
        for i in range(3):
            for q in (1, 2):
                out[f"q{q}.{2 * i}.weight"] = critic[f"weights.{i}"][q - 1].t().contiguous()
                out[f"q{q}.{2 * i}.bias"] = critic[f"biases.{i}"][q - 1, 0].clone()
        return out
    raise ValueError(f"cannot map critic weights {sorted(critic)} onto {sorted(template)}")


def load_agent(path: Path, device: str = "cpu") -> Agent:
    """``Agent.load``, tolerant of how a shipped model was slimmed and of the critic's layout.

    Optimisers saved without moment estimates (see :mod:`rili.pretrained`) are this rili's
    fresh ones, and the twin critic is mapped onto this rili's layout (:func:`portable_critic`),
    so the shipped models load whichever layout the code in use has.
    """
    state = read_checkpoint(path)
    config = {**state["config"], "device": device}
    agent = Agent(state["env"], state["algorithm"], seed=state["seed"], env_kwargs=state["env_kwargs"], **config)
    fresh = {name: module.state_dict() for name, module in agent.modules().items()}
    modules = dict(state["modules"])
    if set(modules["critic"]) != set(fresh["critic"]):
        modules["critic_opt"] = fresh["critic_opt"]  # its moments are laid out like the old critic
    for name in ("critic", "critic_target"):
        modules[name] = portable_critic(modules[name], fresh[name])
    for name, value in modules.items():
        if name.endswith("_opt") and not value.get("state"):
            modules[name] = fresh[name]
    agent.load_state_dict({**state, "modules": modules})
    return agent


@dataclass
class ModelInfo:
    """One trained model a condition starts from."""

    path: Path  # its checkpoint file
    sha256: str  # of that file, recorded with every session
    agent: Agent  # loaded once; every session works on a deep copy


class Models:
    """The trained models of a model directory, loaded once, and learners made from them.

    Args:
        model_dir: either a folder with one subfolder per trained algorithm (``rili/``,
            ``sili/``, each holding ``checkpoint.pt``), as shipped in ``rili/models/tower``;
            or one run directory of ``rili train tower ALGO`` (its ``checkpoint.pt``), which
            serves ``transfer`` (with a learned latent) and its own algorithm.
        device: where the networks run (``"cpu"``).
    """

    def __init__(self, model_dir: str | Path | None = None, device: str = "cpu") -> None:
        self.model_dir = Path(model_dir) if model_dir is not None else DEFAULT_MODEL_DIR
        if not self.model_dir.is_dir():
            raise ValueError(f"--model {self.model_dir} is not a directory")
        self.device = device
        self._models: dict[Path, ModelInfo] = {}
        self._banks: dict[Path, TrajectoryBank] = {}
        self._lock = threading.Lock()
        self.paths = self._find()
        if not self.paths:
            raise ValueError(f"{self.model_dir} holds no Tower model: expected checkpoint.pt, or "
                             f"{'/, '.join(sorted(set(BASE_ALGORITHM.values())))}/ folders holding one")

    def _find(self) -> dict[str, Path]:
        single = self.model_dir / "checkpoint.pt"
        if single.exists():
            state = read_checkpoint(single)
            found = {state["algorithm"]: single} if state["algorithm"] in CONDITIONS else {}
            if state["config"]["latent"] == "learned":
                found["transfer"] = single
            return found
        return {c: self.model_dir / a / "checkpoint.pt" for c, a in BASE_ALGORITHM.items()
                if (self.model_dir / a / "checkpoint.pt").exists()}

    @property
    def conditions(self) -> list[str]:
        """The conditions this model directory can serve, in ``CONDITIONS`` order."""
        return [c for c in CONDITIONS if c in self.paths]

    def check_condition(self, condition: str) -> None:
        """ValueError naming the accepted conditions unless ``condition`` can be served."""
        if condition not in self.paths:
            raise ValueError(f"unknown or unavailable condition {condition!r}; accepted: {', '.join(self.conditions)}")

    def model(self, condition: str) -> ModelInfo:
        """The trained model behind ``condition`` (loaded on first use)."""
        self.check_condition(condition)
        path = self.paths[condition]
        with self._lock:
            if path not in self._models:
                agent = load_agent(path, self.device)
                if agent.env_name != "rili/Tower-v0":
                    raise ValueError(f"{path} is a model for {agent.env_name}; the app needs a Tower model")
                sha = hashlib.sha256(path.read_bytes()).hexdigest()
                self._models[path] = ModelInfo(path, sha, agent)
            return self._models[path]

    def _bank(self, info: ModelInfo) -> TrajectoryBank:
        with self._lock:
            if info.path not in self._banks:
                self._banks[info.path] = load_bank(info.path.parent / BANK_FILE) or make_bank(info.agent)
            return self._banks[info.path]

    def warm_up(self, condition: str) -> None:
        """Load ``condition``'s model (and bank) now, so that the first person does not wait for it."""
        info = self.model(condition)
        if condition == "transfer":
            self._bank(info)

    def new_learner(self, condition: str, seed: int) -> Learner:
        """A fresh learner for one person (nothing proposed yet)."""
        info = self.model(condition)
        agent = copy.deepcopy(info.agent)  # every session adapts its own networks
        if condition == "transfer":
            return TransferLearner(agent, self._bank(info), seed=seed)
        return AgentLearner(agent, seed=seed)

    def restore(self, condition: str, data: bytes) -> Learner:
        """The learner saved by :meth:`Learner.to_bytes`, continuing exactly where it was."""
        learner = self.new_learner(condition, seed=0)  # every random stream is overwritten below
        learner.load_bytes(data)
        return learner


def make_bank(agent: Agent) -> TrajectoryBank:
    """RILI-Transfer's bank for ``agent`` with :class:`TransferConfig`'s defaults, seed 0 (a property of the model,
    the same for every session)."""
    config = TransferConfig()
    return agent_bank(agent, config.bank_size, seed=0)


def save_bank(bank: TrajectoryBank, path: Path) -> None:
    """Store a bank beside its model (``pretrain`` does, so the server need not run k-means)."""
    from rili.io import atomic_torch_save

    atomic_torch_save({"format": BANK_FORMAT, **bank.state_dict()}, path)


def load_bank(path: Path) -> TrajectoryBank | None:
    """The bank stored at ``path``, or None if there is none."""
    if not path.exists():
        return None
    state = torch.load(path, map_location="cpu", weights_only=False)
    if not isinstance(state, dict) or state.pop("format", None) != BANK_FORMAT:
        raise ValueError(f"{path} is not a RILI-Transfer bank ({BANK_FORMAT})")
    return TrajectoryBank.from_state_dict(state)
