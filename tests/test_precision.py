"""The precision option: parsing, run.json, auto's probe, checkpoints across precisions, and a bfloat16 update against
the float32 one.

A bfloat16 update is compared with the float32 one from the same agent state on the same batch. bfloat16 keeps 8
significant bits: each rounding of a matmul's input is off by at most 2^-8 (0.39 %, relative), 2^-7 = 0.78 % at
worst for the two operands of a product. A loss is a mean of many such products, its error at most that of one (the
roundings' signs vary, so far less in fact): we allow 1e-2 (1.3x 2^-7); measured 4.5e-6 to 1.5e-3 (Circle and Tower's
RILI, Driving's SAC, default recipe's sizes, 2026-12-24). A gradient passes through about ten rounded matmuls (three
layers forward, their two backward matmuls each, the GRU's steps), whose errors add in quadrature: measured 0.3-1.8
% (relative L2 norm, same agents); we allow 5e-2 (6.4x 2^-7). Adam's first step divides each gradient by its own
size, so its delta is nearly sign(g) times the learning rate and flips only where a gradient is near zero: measured
cosine 0.9926-0.9991 between the two deltas; we require 0.98. A gradient of another batch (what a broken cast, say
one that reordered the batch, would give) is off by ~100 %, so these fail on any real mistake, and each one also
requires bfloat16 to differ from float32 at all (autocast did engage).
"""

import json

import numpy as np
import pytest
import torch
from torch.utils._python_dispatch import TorchDispatchMode

from rili.agents import Agent, Population
from rili.agents import precision as precision_module
from rili.agents.config import RECIPES, AgentConfig, make_config
from rili.cli import main

TINY = dict(hidden=32, encoder_hidden=16, decoder_hidden=16, batch_size=8, warmup=4, buffer_size=100)
TINY_SET = ["--set", "hidden=32", "encoder_hidden=16", "decoder_hidden=16", "batch_size=8", "warmup=3"]
LOSS_RTOL, GRAD_RTOL, DELTA_COSINE = 1e-2, 5e-2, 0.98
MATMULS = {torch.ops.aten.mm.default, torch.ops.aten.addmm.default, torch.ops.aten.bmm.default,
           torch.ops.aten.baddbmm.default}


def net_modules(agent: Agent) -> dict[str, torch.nn.Module]:
    return {name: m for name, m in agent.modules().items() if isinstance(m, torch.nn.Module)}


def flat(tensors) -> torch.Tensor:
    return torch.cat([t.detach().flatten() for t in tensors])


def one_update(env: str, algorithm: str, precision: str) -> tuple[dict, dict, dict]:
    """An agent of the default recipe (its own sizes), seed 0, after 8 interactions of random actions (no update
    yet), then one update: its losses, each network's gradients, and each network's change of weights."""
    agent = Agent(env, algorithm, seed=0, warmup=8, precision=precision)
    agent.learn(8, progress=False)
    assert agent.updates_done == 0 and agent.precision == precision
    before = {name: flat(m.parameters()) for name, m in net_modules(agent).items() if list(m.parameters())}
    stats = agent.update()
    grads = {name: flat(p.grad for p in m.parameters()) for name, m in net_modules(agent).items()
             if name != "critic_target" and list(m.parameters())}
    deltas = {name: flat(net_modules(agent)[name].parameters()) - weights for name, weights in before.items()}
    for module in net_modules(agent).values():  # master weights stay float32 whatever the precision
        assert all(p.dtype == torch.float32 for p in module.parameters())
    assert agent.log_alpha.dtype == torch.float32
    return {k: float(v) for k, v in stats.items()}, grads, deltas


def test_the_setting_is_float32_unless_asked_and_no_recipe_sets_it():
    assert AgentConfig().precision == "float32"
    assert all("precision" not in recipe for recipe in RECIPES.values())
    assert make_config("rili").precision == make_config("rili", recipe="paper").precision == "float32"
    assert make_config("rili", precision="bfloat16").precision == "bfloat16"
    assert Agent("circle", "sac", seed=0, **TINY).precision == "float32"


@pytest.mark.parametrize("bad", ["fp16", "float16", "BF16", 16, None])
def test_a_bad_precision_is_refused_naming_the_accepted_ones(bad):
    with pytest.raises(ValueError, match=r"^precision must be one of float32, bfloat16, auto, got "):
        make_config("rili", precision=bad)


def test_the_cli_refuses_a_bad_precision_in_one_line(tmp_path, capsys):
    code = main(["train", "circle", "rili", "--interactions", "2", "--out", str(tmp_path / "run"), "--no-progress",
                 "--set", "precision=fp16"])
    err = capsys.readouterr().err
    assert code == 2
    assert err == "rili: error: precision must be one of float32, bfloat16, auto, got 'fp16'\n"
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("supported, resolved", [(True, "bfloat16"), (False, "float32")])
def test_auto_resolves_from_the_probe_and_run_json_and_the_checkpoint_record_it(tmp_path, capsys, monkeypatch,
                                                                                  supported, resolved):
    monkeypatch.setattr(precision_module, "fast_bfloat16", lambda device="cpu": supported)
    out = tmp_path / "run"
    code = main(["train", "circle", "rili", "--interactions", "6", "--out", str(out), "--no-progress", *TINY_SET,
                 "precision=auto"])
    assert code == 0, capsys.readouterr()
    run = json.loads((out / "run.json").read_text())
    assert run["precision"] == resolved and run["config"]["precision"] == "auto"  # resolved, and what was asked
    state = torch.load(out / "checkpoint.pt", weights_only=False)
    assert state["precision"] == resolved and state["config"]["precision"] == "auto"
    assert Agent.load(out).precision == resolved


def test_set_precision_reaches_a_population_trained_from_the_cli(tmp_path, capsys):
    out = tmp_path / "pop"
    code = main(["train", "circle", "sac", "--seeds", "0", "1", "--interactions", "5", "--out", str(out),
                 "--no-progress", *TINY_SET, "precision=bfloat16"])
    assert code == 0, capsys.readouterr()
    for seed in (0, 1):
        run = json.loads((out / f"seed-{seed}" / "run.json").read_text())
        assert run["precision"] == run["config"]["precision"] == "bfloat16"
        assert torch.load(out / f"seed-{seed}" / "checkpoint.pt", weights_only=False)["precision"] == "bfloat16"


def test_set_precision_reaches_adapt_and_a_resume_refuses_set(tmp_path, capsys):
    """adapt continues a float32 run under the precision asked for; train --resume keeps the run's configuration."""
    out = tmp_path / "run"
    assert main(["train", "circle", "sac", "--interactions", "5", "--out", str(out), "--no-progress",
                 *TINY_SET]) == 0
    adapted = tmp_path / "adapted"
    code = main(["adapt", str(out), "--partner", "new", "--method", "resume", "--interactions", "2", "--out",
                 str(adapted), "--no-progress", "--set", "precision=bfloat16"])
    assert code == 0, capsys.readouterr()
    assert torch.load(adapted / "checkpoint.pt", weights_only=False)["precision"] == "bfloat16"
    capsys.readouterr()
    for argv, message in [
        (["adapt", str(out), "--partner", "new", "--method", "resume", "--set", "precision=half"],
         "precision must be one of float32, bfloat16, auto, got 'half'"),
        (["adapt", str(out), "--partner", "new", "--method", "resume", "--set", "lr=1"],
         "adapt's --set takes precision only (e.g. --set precision=bfloat16), got lr"),
        (["train", "--resume", str(out), "--set", "precision=bfloat16"],
         "--set would change it: drop it"),
        (["experiment", "changing-partners", "--set", "precision=fp16"],
         "precision must be one of float32, bfloat16, auto, got 'fp16'"),
        (["demo", "--set", "batch_size=4"], "demo's --set takes precision only (e.g. --set precision=bfloat16), "
                                            "got batch_size"),
    ]:
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert err.startswith("rili: error: ") and message in err and err.count("\n") == 1, err


def test_set_precision_reaches_every_training_of_an_experiment_and_the_demo(monkeypatch):
    import rili.demo
    from rili.experiments import changing_partners, learning_curves

    seen = {}
    monkeypatch.setattr(changing_partners, "run", lambda b, n, ctx, command="": seen.update(agent=b.agent) or
                        {"csv": "c", "stats": "s"})
    monkeypatch.setattr(learning_curves, "run", lambda b, n, ctx, command="", envs=(), recipes=():
                        seen.update(curve_agent=b.curve_agent) or {"csv": "c", "stats": "s"})
    monkeypatch.setattr(rili.demo, "run_demo", lambda **kwargs: seen.update(demo=kwargs["precision"]))
    assert main(["experiment", "changing-partners", "--budget", "smoke", "--set", "precision=bfloat16"]) == 0
    assert main(["experiment", "learning-curves", "--budget", "smoke", "--set", "precision=auto"]) == 0
    assert main(["demo", "--set", "precision=bfloat16"]) == 0
    assert seen == {"agent": {**seen["agent"], "precision": "bfloat16"},
                    "curve_agent": {**seen["curve_agent"], "precision": "auto"}, "demo": "bfloat16"}
    assert main(["experiment", "changing-partners", "--budget", "smoke"]) == 0
    assert "precision" not in seen["agent"]  # the budget's own: float32


def test_auto_falls_back_to_float32_where_the_probe_says_unsupported(monkeypatch):
    monkeypatch.setattr(precision_module, "fast_bfloat16", lambda device="cpu": False)
    assert Agent("circle", "sac", seed=0, precision="auto", **TINY).precision == "float32"
    monkeypatch.setattr(precision_module, "fast_bfloat16", lambda device="cpu": True)
    agent = Agent("circle", "sac", seed=0, precision="auto", **TINY)
    assert agent.precision == "bfloat16" and agent.config.precision == "auto"
    with agent.mixed_precision():
        assert torch.is_autocast_enabled("cpu") and torch.get_autocast_dtype("cpu") == torch.bfloat16


def test_the_cpu_probe_reads_the_bf16_flags_and_agrees_with_this_machine(tmp_path, monkeypatch):
    info = tmp_path / "cpuinfo"
    info.write_text("processor\t: 0\nflags\t\t: fpu sse2 avx2 fma\n\nprocessor\t: 1\nflags\t\t: fpu sse2 avx2 fma\n")
    assert precision_module.cpu_flags(info) == {"fpu", "sse2", "avx2", "fma"}
    assert precision_module.cpu_flags(tmp_path / "missing") is None
    # Without torch's own probes, the flags decide.
    for name in ("_is_avx512_bf16_supported", "_is_amx_tile_supported"):
        monkeypatch.delattr(torch.cpu, name, raising=False)
    monkeypatch.setattr(precision_module, "CPUINFO", info)
    monkeypatch.setattr(precision_module.cpu_flags, "__defaults__", (info,))
    precision_module.cpu_fast_bfloat16.cache_clear()
    try:
        assert precision_module.cpu_fast_bfloat16() is False
        info.write_text("processor\t: 0\nflags\t\t: fpu avx2 avx512f avx512_bf16 amx_tile amx_bf16\n")
        precision_module.cpu_fast_bfloat16.cache_clear()
        assert precision_module.cpu_fast_bfloat16() is True
    finally:
        monkeypatch.undo()
        precision_module.cpu_fast_bfloat16.cache_clear()
    # This machine: the probe says what its /proc/cpuinfo says, where it has one.
    flags = precision_module.cpu_flags()
    if flags is not None:
        assert precision_module.cpu_fast_bfloat16() == bool(flags & {"avx512_bf16", "amx_bf16"})
    if not torch.cuda.is_available():
        assert precision_module.fast_bfloat16("cuda") is False
    assert precision_module.resolve_precision("float32", "cuda") == "float32"
    with pytest.raises(ValueError, match="precision must be one of float32, bfloat16, auto, got 'half'"):
        precision_module.resolve_precision("half")


@pytest.mark.parametrize("env, algorithm", [("circle", "rili"), ("tower", "rili"), ("driving", "sac")])
def test_a_bfloat16_update_matches_the_float32_one_within_its_precision(env, algorithm):
    loss32, grads32, deltas32 = one_update(env, algorithm, "float32")
    loss16, grads16, deltas16 = one_update(env, algorithm, "bfloat16")
    assert loss32.keys() == loss16.keys()
    for key in loss32:
        assert loss16[key] == pytest.approx(loss32[key], rel=LOSS_RTOL), key
    assert any(loss16[key] != loss32[key] for key in loss32 if key != "alpha")  # bfloat16 did run
    assert grads32.keys() == grads16.keys() and {"actor", "critic"} <= grads32.keys()
    for name in grads32:
        error = float((grads16[name] - grads32[name]).norm() / grads32[name].norm())
        assert 0 < error < GRAD_RTOL, (name, error)
    for name in deltas32:
        cosine = float(torch.nn.functional.cosine_similarity(deltas16[name], deltas32[name], dim=0))
        assert cosine > DELTA_COSINE, (name, cosine)


def test_asking_for_float32_is_the_default_to_the_bit():
    """precision=float32 runs no autocast: the same weights as the default agent's (and the plain reference update
    of tests/test_speed_equivalence.py holds for it)."""
    a, b = Agent("circle", "rili", seed=3, **TINY), Agent("circle", "rili", seed=3, precision="float32", **TINY)
    for agent in (a, b):
        agent.learn(8, progress=False)
    assert a.updates_done > 0
    for name, module in net_modules(a).items():
        for p, q in zip(module.parameters(), net_modules(b)[name].parameters()):
            assert torch.equal(p, q)
    with a.mixed_precision():
        assert not torch.is_autocast_enabled("cpu")


@pytest.mark.parametrize("saved, loaded", [("bfloat16", "float32"), ("float32", "bfloat16")])
def test_a_checkpoint_of_one_precision_continues_training_under_the_other(tmp_path, saved, loaded):
    agent = Agent("circle", "rili", seed=1, precision=saved, **TINY).learn(7, progress=False)
    assert agent.updates_done > 0
    path = agent.save(tmp_path / "checkpoint.pt")
    assert torch.load(path, weights_only=False)["precision"] == saved
    resumed = Agent.load(path, precision=loaded)
    assert resumed.precision == resumed.config.precision == loaded
    for name, module in net_modules(agent).items():  # the same float32 weights, loaded as they were
        for p, q in zip(module.parameters(), net_modules(resumed)[name].parameters()):
            assert q.dtype == torch.float32 and torch.equal(p, q)
    before = {name: flat(m.parameters()) for name, m in net_modules(resumed).items() if list(m.parameters())}
    rows = []
    resumed.learn(3, progress=False, callback=lambda a, row: rows.append(row))
    assert resumed.updates_done > agent.updates_done and resumed.interactions_done == 10
    assert all(np.isfinite(row["critic_loss"]) and np.isfinite(row["decoder_loss"]) for row in rows)
    assert all(not torch.equal(before[name], flat(net_modules(resumed)[name].parameters())) for name in before)
    assert Agent.load(resumed.save(tmp_path / "again.pt")).precision == loaded


class MatmulDtypes(TorchDispatchMode):
    """Records the dtypes of every matmul run under it (forward and backward, vmapped or not)."""

    def __init__(self) -> None:
        super().__init__()
        self.dtypes: list[tuple[torch.dtype, ...]] = []

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        if func in MATMULS:
            self.dtypes.append(tuple(a.dtype for a in args if isinstance(a, torch.Tensor)))
        return func(*args, **(kwargs or {}))


@pytest.mark.parametrize("precision, dtype", [("float32", torch.float32), ("bfloat16", torch.bfloat16)])
def test_every_matmul_of_an_update_runs_in_its_precision_alone_and_in_a_population(precision, dtype):
    options = dict(TINY, warmup=8)
    population = Population("circle", "rili", seeds=[0, 2], precision=precision, **options).learn(8, progress=False)
    recorded = MatmulDtypes()
    with recorded:
        batched = population.update()
    assert len(recorded.dtypes) > 20 and all(d == (dtype,) * len(d) for d in recorded.dtypes)
    for k, member in enumerate(population.members):
        alone = Agent("circle", "rili", seed=member.seed, precision=precision, **options).learn(8, progress=False)
        recorded = MatmulDtypes()
        with recorded:
            stats = alone.update()
        assert len(recorded.dtypes) > 20 and all(d == (dtype,) * len(d) for d in recorded.dtypes)
        for key, value in stats.items():  # the member's first update is the agent's alone, to this precision
            assert float(batched[key][k]) == pytest.approx(float(value), rel=1e-5 if precision == "float32"
                                                           else LOSS_RTOL), key


def test_a_population_trains_a_few_steps_in_bfloat16():
    population = Population("circle", "rili", seeds=[0, 2], precision="bfloat16", **TINY)
    start = {k: v.detach().clone() for k, v in population.params.items()}
    rows = []
    population.learn(7, progress=False, callback=lambda m, row: rows.append(row))
    assert all(m.precision == "bfloat16" and m.updates_done == 30 for m in population.members)
    trained = [row for row in rows if "critic_loss" in row]
    assert trained and all(np.isfinite([r["critic_loss"], r["actor_loss"], r["decoder_loss"]]).all()
                           for r in trained)
    assert all(v.dtype == torch.float32 and torch.isfinite(v).all() for v in population.params.values())
    for net in ("actor", "critic", "encoder", "decoder"):
        assert any(not torch.equal(start[k], v) for k, v in population.params.items() if k.startswith(f"nets.{net}."))


@pytest.mark.slow
def test_the_speed_benchmark_reports_both_precisions_against_the_fastest_matmul(tmp_path):
    """benchmarks/update_speed.py --only-precision at its smallest: both matmuls, the floor at the faster one."""
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parents[1] / "benchmarks" / "update_speed.py"
    out = tmp_path / "precision.json"
    printed = subprocess.run([sys.executable, str(script), "--quick", "--only-precision", "--threads", "1", "--json",
                              str(out)], check=True, capture_output=True, text=True, timeout=600).stdout
    result = json.loads(out.read_text())["precision"]
    gflops = result["matmul_gflops"]
    assert set(gflops) == {"float32", "bfloat16"} and min(gflops.values()) > 0
    assert result["fastest"] == max(gflops, key=gflops.get)
    assert result["hardware"]["auto"] == precision_module.resolve_precision("auto")
    for row in result["rows"].values():
        assert row["gflop_per_update"] > 0.5 and row["floor_ms"] > 0
        assert row["float32_over_floor"] > 1.0 and row["bfloat16_over_floor"] > 1.0  # no update beats the floor
    assert "precision (" in printed and "sets the floor" in printed and "acting stays float32" in printed
