"""How fast rili trains, against the machine's own limit.

Run on its own::

    python benchmarks/update_speed.py [--json out.json] [--quick] [--threads 2]

It prints one table:

- **update**: ms per gradient update of RILI, SAC and LILI at the paper's sizes (batch of 50
  windows of k + 1 interactions of H = 10 steps, latent 10, GRU encoder, decoder 2 x 64, SAC
  2 x 256) on Circle, and of RILI at the default recipe's own sizes (encoder and decoder 256 wide:
  what ``rili train circle rili`` trains), with the seconds that a 3 000-interaction training's
  updates take at the floor and at the measured rate;
- **floor**: the compute floor of that update, measured in the same run: its FLOPs (counted by
  ``torch.utils.flop_counter.FlopCounterMode`` over one real update) divided by the throughput of
  a dense 500 x 256 x 256 matmul measured here; and a second, stricter floor: the time of the
  update's own matmuls, replayed alone at their real shapes and layouts;
- **loop**: interactions per second of the whole training loop (``Agent.learn``: environment
  steps, buffer, encoder inference, updates) on Circle, Driving, Robot and Tower, and its ratio
  to the time of its updates alone;
- **memory**: peak RSS of a process holding an agent with a buffer of 30 000 interactions
  (filled with synthetic ones), and the part of it the agent and buffer add;
- **precision**: the dense 500 x 256 x 256 matmul's GFLOP/s in float32 and in bfloat16, which bfloat16
  instructions the CPU has (or the GPU's compute capability) and what ``precision=auto`` resolves to here; the
  update of RILI at the paper's and at the default recipe's sizes under ``precision=float32`` and ``bfloat16``
  (interleaved), each against the floor at the fastest matmul precision the machine has (the update's FLOPs over
  the faster of the two matmuls); and a policy step (``Agent.predict``) in float32 and under bfloat16 autocast.
  On a CPU without AVX512-BF16 or AMX, bfloat16 is converted in software and is slower: the table says so
  (``--only-precision``: this table alone);
- **population** (``--population 1 2 4 8 16``): ms per member of one batched update of a
  :class:`~rili.agents.Population` of S RILI agents at the same sizes (under ``--population-precision``), for each
  S and each of ``--population-threads``, against the same floor per member and against one float32 agent alone
  (interleaved in each repeat); the wall time of S members' training interactions against one
  agent's (``Population.learn`` against ``Agent.learn``, the same interactions, interleaved);
  and the memory of a population of 8 with buffers of 30 000 interactions each.

Timings on a shared 2-core machine are noisy: every figure is a median over repeats, and every
ratio is taken between measurements interleaved in the same repeat, so a burst of load from
another process hits both sides of it.

OpenMP's wait policy is set before torch starts (``--omp-wait-policy``; by default it is left as
the environment has it, which is what rili itself does): on a quiet machine spinning threads
(``active``, and libgomp's default, which spins before it sleeps) give the fastest two-thread
updates, ``passive`` ones 2-3x slower; with other processes busy on the same two cores it
is the other way round, spinning makes two-thread updates 10-20 times slower.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path


def _wait_policy(argv: list[str]) -> str:
    """--omp-wait-policy, applied before torch starts its OpenMP threads (it cannot change later)."""
    for i, arg in enumerate(argv):
        if arg == "--omp-wait-policy" and i + 1 < len(argv):
            return argv[i + 1]
        if arg.startswith("--omp-wait-policy="):
            return arg.split("=", 1)[1]
    return "default"


if _wait_policy(sys.argv[1:]).lower() != "default":
    os.environ["OMP_WAIT_POLICY"] = _wait_policy(sys.argv[1:]).upper()
WAIT_POLICY = os.environ.get("OMP_WAIT_POLICY", "unset (libgomp's default)").lower()

import numpy as np  # noqa: E402
import torch  # noqa: E402
from torch.utils._python_dispatch import TorchDispatchMode  # noqa: E402
from torch.utils.flop_counter import FlopCounterMode  # noqa: E402

def _root(argv: list[str]) -> str:
    """--root: the checkout whose rili is measured (default: this file's), e.g. an older commit's."""
    for i, arg in enumerate(argv):
        if arg == "--root" and i + 1 < len(argv):
            return argv[i + 1]
    return str(Path(__file__).resolve().parents[1])


ROOT = _root(sys.argv[1:])
sys.path.insert(0, ROOT)

from rili.agents import Agent, Population  # noqa: E402

MATMUL_OPS = {torch.ops.aten.mm.default, torch.ops.aten.addmm.default, torch.ops.aten.bmm.default,
              torch.ops.aten.baddbmm.default}
LOOP_ENVS = {"circle": "rili.envs.circle", "driving": "rili.envs.driving", "robot": "rili.envs.robot",
             "tower": "rili.envs.tower"}
MEMORY_INTERACTIONS = 30_000
# The paper's encoder and decoder widths (the default recipe's are wider), so that "the paper's sizes" stay them.
PAPER_SIZES = {"encoder_hidden": 128, "decoder_hidden": 64}
# The agent settings of the experiments' quick budget (rili.experiments.budgets), threads aside.
QUICK_NETS = {"hidden": 64, "encoder_hidden": 64, "decoder_hidden": 64, "batch_size": 32, "updates_per_step": 0.5}
DEVICE = "cpu"  # --device: where the agents and the dense matmul run
DEFAULT_RILI = "rili (default's sizes)"  # the update row of RILI at the default recipe's own network sizes
WALL_TIME_INTERACTIONS = 3000  # issue 13's wall-time target: a 3 000-interaction Circle training


def sync() -> None:
    """Wait for the device's queued work (a no-op on the CPU), so wall-clock times are complete."""
    if DEVICE.startswith("cuda"):
        torch.cuda.synchronize()


# ------------------------------------------------------------------ helpers
def baseline_agent_class(ref: str):
    """``Agent`` as it was at git revision ``ref``: that revision's ``rili/agents`` package,
    loaded beside today's as ``_baseline_agents`` (the environments are today's), so its updates
    can be timed interleaved with today's, in one process under the same load."""
    import tempfile

    root = Path(ROOT)
    names = subprocess.run(["git", "-C", str(root), "ls-tree", "--name-only", f"{ref}:rili/agents"],
                           capture_output=True, text=True, check=True).stdout.split()
    folder = Path(tempfile.mkdtemp(prefix="rili-baseline-")) / "_baseline_agents"
    folder.mkdir()
    for name in names:
        if name.endswith(".py"):
            text = subprocess.run(["git", "-C", str(root), "show", f"{ref}:rili/agents/{name}"],
                                  capture_output=True, text=True, check=True).stdout
            (folder / name).write_text(text.replace("rili.agents.", "_baseline_agents.")
                                       .replace("from rili.agents import", "from _baseline_agents import"))
    sys.path.insert(0, str(folder.parent))
    return importlib.import_module("_baseline_agents.agent").Agent


def median(values):
    return float(statistics.median(values))


def make_agent(algorithm: str, env: str = "circle", cls=None, sizes: dict | None = PAPER_SIZES, **overrides) -> Agent:
    """An agent at the paper's sizes (``sizes=None``: the recipe's own) whose buffer can be sampled, its first
    updates done."""
    agent = (cls or Agent)(env, algorithm, seed=0, device=DEVICE, **{**(sizes or {}), **overrides})
    agent.learn(agent.config.warmup + 2, progress=False)
    return agent


def one_update(agent: Agent) -> dict:
    """One gradient update: ``Agent.update``, or ``_update`` in a ``--baseline`` revision from before its rename."""
    return (agent.update if hasattr(agent, "update") else agent._update)()


def time_updates(agent: Agent, n: int) -> float:
    """Seconds per update over ``n`` consecutive updates."""
    sync()
    start = time.perf_counter()
    for _ in range(n):
        one_update(agent)
    sync()
    return (time.perf_counter() - start) / n


def dense_matmul_seconds(n: int = 50, m: int = 500, k: int = 256, p: int = 256,
                         dtype: torch.dtype = torch.float32) -> float:
    """Seconds per dense (m x k) @ (k x p) matmul in ``dtype``: the best of 3 timed runs of ``n``."""
    a, b, out = (torch.randn(*shape, device=DEVICE, dtype=dtype) for shape in ((m, k), (k, p), (m, p)))
    for _ in range(5):
        torch.mm(a, b, out=out)
    best = float("inf")
    for _ in range(3):
        sync()
        start = time.perf_counter()
        for _ in range(n):
            torch.mm(a, b, out=out)
        sync()
        best = min(best, (time.perf_counter() - start) / n)
    return best


def update_flops(agent: Agent) -> int:
    with FlopCounterMode(display=False) as counter:
        one_update(agent)
    return int(counter.get_total_flops())


class _RecordMatmuls(TorchDispatchMode):
    """Records every matmul the update runs (forward and backward): op, shapes, strides."""

    def __init__(self) -> None:
        super().__init__()
        self.calls: list = []

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        kwargs = kwargs or {}
        if func in MATMUL_OPS:
            spec = [("T", tuple(a.shape), tuple(a.stride())) if isinstance(a, torch.Tensor) else ("V", a) for a in args]
            self.calls.append((func, spec, dict(kwargs)))
        return func(*args, **kwargs)


def record_matmuls(agent: Agent) -> list:
    recorder = _RecordMatmuls()
    with recorder:
        one_update(agent)
    replay = []
    for func, spec, kwargs in recorder.calls:
        args = [_strided_randn(s[1], s[2]) if s[0] == "T" else s[1] for s in spec]
        replay.append((func, args, kwargs))
    return replay


def _strided_randn(shape, stride) -> torch.Tensor:
    """A random tensor with exactly this layout (transposed views, expanded dims included)."""
    storage = 1 + sum((n - 1) * st for n, st in zip(shape, stride)) if all(shape) else 0
    return torch.randn(max(storage, 1), device=DEVICE).as_strided(shape, stride)


def replay_seconds(replay: list, n: int = 5) -> float:
    """Seconds to run the recorded matmuls alone, back to back (best of ``n``)."""
    best = float("inf")
    for _ in range(n):
        sync()
        start = time.perf_counter()
        for func, args, kwargs in replay:
            func(*args, **kwargs)
        sync()
        best = min(best, time.perf_counter() - start)
    return best


# ------------------------------------------------------------------ parts
def bench_updates(repeats: int, per_repeat: int, baseline: str | None = None) -> dict:
    agents = {name: make_agent(name) for name in ("rili", "sac", "lili")}
    # What `rili train circle rili` runs: the default recipe at its own sizes (encoder and decoder 256 wide).
    agents[DEFAULT_RILI] = make_agent("rili", sizes=None)
    if baseline:  # the same agents at an older revision, timed in the same repeats
        old = baseline_agent_class(baseline)
        agents.update({f"{name}@{baseline[:7]}": make_agent(name, cls=old) for name in ("rili", "sac", "lili")})
        agents[f"{DEFAULT_RILI}@{baseline[:7]}"] = make_agent("rili", cls=old, sizes=None)
    for agent in agents.values():  # warm caches and the allocator
        time_updates(agent, 10)
    flops = {name: update_flops(agent) for name, agent in agents.items()}
    replays = {name: record_matmuls(agent) for name, agent in agents.items()}
    mm_flops = 2 * 500 * 256 * 256
    samples: dict[str, list] = {name: [] for name in agents}
    floor_samples: dict[str, list] = {name: [] for name in agents}
    replay_samples: dict[str, list] = {name: [] for name in agents}
    throughput = []
    for _ in range(repeats):
        for name, agent in agents.items():  # each ratio: an update and its floors, measured side by side
            mm = dense_matmul_seconds()
            t_update = time_updates(agent, per_repeat)
            t_replay = replay_seconds(replays[name])
            throughput.append(mm_flops / mm)
            samples[name].append(t_update)
            floor_samples[name].append(flops[name] / (mm_flops / mm))
            replay_samples[name].append(t_replay)
    out = {"matmul_gflops": median(throughput) / 1e9, "algorithms": {}}
    for name in agents:
        ratios = [t / f for t, f in zip(samples[name], floor_samples[name])]
        replay_ratios = [t / f for t, f in zip(samples[name], replay_samples[name])]
        out["algorithms"][name] = {
            "update_ms": median(samples[name]) * 1e3,
            "update_ms_min": min(samples[name]) * 1e3,
            "gflop_per_update": flops[name] / 1e9,
            "floor_ms": median(floor_samples[name]) * 1e3,
            "ratio_to_floor": median(ratios),
            "ratio_to_floor_min": min(ratios),
            "matmul_replay_ms": median(replay_samples[name]) * 1e3,
            "ratio_to_matmul_replay": median(replay_ratios),
            "matmuls_per_update": len(replays[name]),
            "updates_per_interaction": getattr(agents[name], "updates_per_interaction", None),  # None: --baseline
        }
    if baseline:
        for name in ("rili", "sac", "lili", DEFAULT_RILI):
            before = f"{name}@{baseline[:7]}"
            out["algorithms"][name]["over_baseline"] = median(
                [t / b for t, b in zip(samples[name], samples[before])])
            out["algorithms"][before]["over_baseline"] = 1.0
    return out


PRECISIONS = {"float32": torch.float32, "bfloat16": torch.bfloat16}


def bf16_hardware() -> dict:
    """What the machine has for bfloat16: the CPU's vector capability and bf16 flags (or the GPU's compute
    capability), and what ``precision=auto`` resolves to on ``DEVICE``."""
    from rili.agents.precision import FAST_BF16_CPU_FLAGS, cpu_flags, resolve_precision

    flags = cpu_flags()
    out = {"cpu_capability": torch.backends.cpu.get_cpu_capability(),
           "cpu_bf16_flags": None if flags is None else sorted(set(FAST_BF16_CPU_FLAGS) & flags),
           "auto": resolve_precision("auto", DEVICE)}
    if DEVICE.startswith("cuda"):
        out["cuda_capability"] = ".".join(map(str, torch.cuda.get_device_capability(DEVICE)))
    return out


def time_predict(agent: Agent, bf16: bool, n: int = 200) -> float:
    """Seconds per policy step (``Agent.predict``, sampled), in float32 or under bfloat16 autocast."""
    obs, info = agent.reset()
    z = agent.next_latent(info)
    sync()
    start = time.perf_counter()
    with torch.autocast(torch.device(DEVICE).type, dtype=torch.bfloat16, enabled=bf16):
        for _ in range(n):
            agent.predict(obs, 1, z, deterministic=False)
    sync()
    return (time.perf_counter() - start) / n


def bench_precision(repeats: int, per_repeat: int) -> dict:
    """The update under each precision against the floor at the fastest matmul precision, all interleaved: in each
    repeat both matmuls, then every (sizes, precision) update, then a policy step in each."""
    rows = {"rili": PAPER_SIZES, DEFAULT_RILI: None}
    try:
        agents = {(name, precision): make_agent("rili", sizes=sizes, precision=precision)
                  for name, sizes in rows.items() for precision in PRECISIONS}
    except (TypeError, ValueError) as exc:  # a --root from before the precision option
        return {"skipped": str(exc)}
    for agent in agents.values():
        time_updates(agent, 5)
    flops = {name: update_flops(agents[(name, "float32")]) for name in rows}
    mm_flops = 2 * 500 * 256 * 256
    mm = {precision: [] for precision in PRECISIONS}
    updates: dict[tuple, list] = {key: [] for key in agents}
    act = {precision: [] for precision in PRECISIONS}
    actor = agents[(DEFAULT_RILI, "float32")]
    for precision in PRECISIONS:
        time_predict(actor, precision == "bfloat16", 20)
    for _ in range(repeats):
        for precision, dtype in PRECISIONS.items():
            mm[precision].append(dense_matmul_seconds(dtype=dtype))
        for key, agent in agents.items():
            updates[key].append(time_updates(agent, per_repeat))
        for precision in PRECISIONS:
            act[precision].append(time_predict(actor, precision == "bfloat16"))
    gflops = {precision: mm_flops / median(mm[precision]) / 1e9 for precision in PRECISIONS}
    fastest = max(gflops, key=gflops.get)
    out = {"hardware": bf16_hardware(), "matmul_gflops": gflops, "fastest": fastest,
           "bf16_matmul_over_f32": gflops["bfloat16"] / gflops["float32"],
           "act_us": {precision: median(act[precision]) * 1e6 for precision in PRECISIONS},
           "act_bf16_over_f32": median([b / f for b, f in zip(act["bfloat16"], act["float32"])]), "rows": {}}
    for name in rows:
        floors = [flops[name] / (mm_flops / t) for t in mm[fastest]]  # this repeat's floor at the fastest precision
        row = {"gflop_per_update": flops[name] / 1e9, "floor_ms": median(floors) * 1e3}
        for precision in PRECISIONS:
            samples = updates[(name, precision)]
            row[f"{precision}_ms"] = median(samples) * 1e3
            row[f"{precision}_over_floor"] = median([t / f for t, f in zip(samples, floors)])
        row["bf16_over_f32"] = median([b / f for b, f in zip(updates[(name, "bfloat16")],
                                                             updates[(name, "float32")])])
        out["rows"][name] = row
    return out


def bench_loop(repeats: int) -> dict:
    """``Agent.learn`` one interaction at a time, its ``update`` calls timed inside it: the ratio
    of the whole interaction's time to the time of its own updates (measured in the same
    interval, so load from other processes hits both) is what the loop adds to its updates."""
    out = {}
    for env, module in LOOP_ENVS.items():
        try:
            importlib.import_module(module)
            agent = make_agent("rili", env)
        except ImportError as exc:  # an environment whose module (or its simulator) is missing
            out[env] = {"skipped": str(exc)}
            continue
        inside = [0.0]
        update = agent.update

        def timed_update():
            sync()
            start = time.perf_counter()
            stats = update()
            sync()
            inside[0] += time.perf_counter() - start
            return stats

        agent.update = timed_update
        loop, updates, ratios = [], [], []
        agent.learn(1, progress=False)
        for _ in range(repeats):
            inside[0] = 0.0
            start = time.perf_counter()
            agent.learn(1, progress=False)
            t_loop = time.perf_counter() - start
            loop.append(t_loop)
            updates.append(inside[0])
            ratios.append(t_loop / inside[0])
        out[env] = {"interactions_per_s": 1.0 / median(loop), "loop_ms_per_interaction": median(loop) * 1e3,
                    "updates_ms_per_interaction": median(updates) * 1e3, "loop_over_updates": median(ratios),
                    "updates_per_interaction": agent.config.updates_per_step * agent.horizon}
    return out


def _rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def _peak_rss_mb() -> float:
    """This process's peak RSS (VmHWM: unlike getrusage's ru_maxrss, not inherited from the parent)."""
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def memory_child(env: str) -> dict:
    """Run in a fresh process: RSS before the agent, after filling its buffer, and the peak.

    "Before" is taken after torch has loaded what any training loads on first use (its
    optimiser module pulls in sympy, ~70 MB; the first matmul, MKL's kernels), so the
    difference is what the agent and its buffer hold."""
    warm = [torch.nn.Parameter(torch.zeros(4))]
    torch.optim.Adam(warm, fused=True)
    torch.mm(torch.randn(64, 64), torch.randn(64, 64)).sum()
    before = _rss_mb()
    agent = Agent(env, "rili", seed=0, buffer_size=MEMORY_INTERACTIONS, **PAPER_SIZES)
    rng = np.random.default_rng(0)
    h, o, a, s = agent.horizon, agent.obs_dim, agent.act_dim, agent.env.strategy_dim
    buf = agent.buffer
    from rili.envs.core import InteractionRecord

    for i in range(MEMORY_INTERACTIONS):
        if i % 1000 == 0:
            buf.start_stream()
        buf.add(InteractionRecord(rng.normal(size=(h, o)), rng.normal(size=(h, o)), rng.normal(size=(h, a)),
                                  rng.normal(size=h), rng.normal(size=s), f"p{i % 4}", {}))
    for _ in range(3):
        agent.update()
    tensor_mb = sum(v.numel() * v.element_size() for v in vars(buf).values() if isinstance(v, torch.Tensor)) / 2**20
    return {"env": env, "interactions": len(buf), "rss_before_agent_mb": before, "rss_after_mb": _rss_mb(),
            "agent_and_buffer_mb": _rss_mb() - before, "buffer_tensors_mb": tensor_mb,
            "peak_rss_mb": _peak_rss_mb()}


def make_population(size: int, env: str = "circle", **overrides) -> Population:
    """A population of ``size`` RILI agents (seeds 0..size-1) at the paper's sizes, first updates done."""
    population = Population(env, "rili", seeds=range(size), device=DEVICE, **{**PAPER_SIZES, **overrides})
    population.learn(population.config.warmup + 2, progress=False)
    return population


def bench_population(sizes: list[int], thread_counts: list[int], repeats: int, per_repeat: int,
                     precision: str = "float32") -> dict:
    """Per-member time of one batched update for each population size and thread count, with the
    floor (one member's FLOPs over the dense matmul's throughput) and one agent alone measured in
    the same repeat. The populations train under ``precision``; the agent alone in float32, the bar."""
    alone = make_agent("rili")
    flops = update_flops(alone)
    populations = {size: make_population(size, precision=precision) for size in sizes}
    mm_flops = 2 * 500 * 256 * 256
    out = {"gflop_per_member_update": flops / 1e9, "precision": precision, "threads": {}}
    before = torch.get_num_threads()
    for threads in thread_counts:
        torch.set_num_threads(threads)
        for runner in [alone, *populations.values()]:
            time_updates(runner, 3)
        alone_s, floor_s, member_s = [], [], {size: [] for size in sizes}
        for _ in range(repeats):
            floor_s.append(flops / (mm_flops / dense_matmul_seconds()))
            alone_s.append(time_updates(alone, per_repeat))
            for size, population in populations.items():
                member_s[size].append(time_updates(population, max(1, per_repeat // size)) / size)
        out["threads"][threads] = {
            "alone_ms": median(alone_s) * 1e3, "floor_ms": median(floor_s) * 1e3,
            "alone_over_floor": median([a / f for a, f in zip(alone_s, floor_s)]),
            "sizes": {size: {"ms_per_member": median(t) * 1e3,
                             "over_floor": median([m / f for m, f in zip(t, floor_s)]),
                             "over_alone": median([m / a for m, a in zip(t, alone_s)])}
                      for size, t in member_s.items()}}
    torch.set_num_threads(before)
    return out


def bench_population_training(size: int, interactions: int, repeats: int, **overrides) -> dict:
    """Wall time of ``interactions`` training interactions of a population of ``size`` against one
    agent's (Circle, the same settings), interleaved: what S seeds cost against one."""
    alone, population = make_agent("rili", **overrides), make_population(size, **overrides)
    alone_s, population_s = [], []
    for _ in range(repeats):
        start = time.perf_counter()
        alone.learn(interactions, progress=False)
        alone_s.append(time.perf_counter() - start)
        start = time.perf_counter()
        population.learn(interactions, progress=False)
        population_s.append(time.perf_counter() - start)
    return {"size": size, "interactions": interactions, "overrides": overrides, "alone_s": median(alone_s),
            "population_s": median(population_s),
            "population_over_alone": median([p / a for p, a in zip(population_s, alone_s)]),
            "member_interactions_per_s": size * interactions / median(population_s),
            "alone_interactions_per_s": interactions / median(alone_s)}


def population_memory_child(size: int) -> dict:
    """In a fresh process: the RSS a population of ``size`` RILI agents on Circle adds, each
    member's buffer filled with 30 000 synthetic interactions."""
    warm = [torch.nn.Parameter(torch.zeros(4))]
    torch.optim.Adam(warm, fused=True)
    torch.mm(torch.randn(64, 64), torch.randn(64, 64)).sum()
    before = _rss_mb()
    population = Population("circle", "rili", seeds=range(size), buffer_size=MEMORY_INTERACTIONS, **PAPER_SIZES)
    rng = np.random.default_rng(0)
    from rili.envs.core import InteractionRecord

    for member in population.members:
        h, o, a, s = member.horizon, member.obs_dim, member.act_dim, member.env.strategy_dim
        for i in range(MEMORY_INTERACTIONS):
            if i % 1000 == 0:
                member.buffer.start_stream()
            member.buffer.add(InteractionRecord(rng.normal(size=(h, o)), rng.normal(size=(h, o)),
                                                rng.normal(size=(h, a)), rng.normal(size=h), rng.normal(size=s),
                                                f"p{i % 4}", {}))
        member.interactions_done = MEMORY_INTERACTIONS
    for _ in range(3):
        population.update()
    return {"size": size, "interactions_per_member": MEMORY_INTERACTIONS, "population_mb": _rss_mb() - before,
            "peak_rss_mb": _peak_rss_mb()}


def bench_memory(threads: int) -> dict:
    out = {}
    for env in ("circle", "robot"):
        try:
            importlib.import_module(LOOP_ENVS[env])
        except ImportError as exc:
            out[env] = {"skipped": str(exc)}
            continue
        proc = subprocess.run([sys.executable, __file__, "--memory-child", env, "--threads", str(threads),
                               "--root", ROOT,
                               "--omp-wait-policy", os.environ.get("OMP_WAIT_POLICY", "default").lower()],
                              capture_output=True, text=True, check=True)
        out[env] = json.loads(proc.stdout.strip().splitlines()[-1])
    return out


# ------------------------------------------------------------------ report
def population_table(result: dict) -> str:
    pop = result["population"]
    precision = pop["updates"].get("precision", "float32")
    lines = ["", f"population update (RILI, Circle, paper sizes, {precision}; the agent alone float32; "
                 f"{pop['updates']['gflop_per_member_update']:.3f} GFLOP per member)  ms per member  "
                 "per member / floor  per member / alone"]
    for threads, r in pop["updates"]["threads"].items():
        lines.append(f"  {threads} thread(s): alone {r['alone_ms']:.2f} ms = {r['alone_over_floor']:.2f}x its floor "
                     f"of {r['floor_ms']:.2f} ms")
        for size, m in r["sizes"].items():
            lines.append(f"    S = {size:<4}{m['ms_per_member']:22.2f}{m['over_floor']:20.2f}{m['over_alone']:20.2f}")
    for t in pop["training"]:
        lines.append(f"  training ({'paper sizes' if not t['overrides'] else t['overrides']}): {t['interactions']} "
                     f"interactions of a population of {t['size']} take {t['population_over_alone']:.2f}x one agent's "
                     f"({t['population_s']:.1f} s against {t['alone_s']:.1f} s): "
                     f"{t['member_interactions_per_s']:.2f} member interactions/s against "
                     f"{t['alone_interactions_per_s']:.2f}")
    if pop.get("memory"):
        m = pop["memory"]
        lines.append(f"  memory: a population of {m['size']} with {m['interactions_per_member']} interactions per "
                     f"member adds {m['population_mb']:.0f} MB (peak RSS {m['peak_rss_mb']:.0f} MB)")
    return "\n".join(lines)


def precision_table(result: dict) -> str:
    p = result["precision"]
    if "skipped" in p:
        return f"\nprecision: skipped ({p['skipped']})"
    hw, g = p["hardware"], p["matmul_gflops"]
    where = (f"GPU compute capability {hw['cuda_capability']}" if "cuda_capability" in hw else
             f"CPU {hw['cpu_capability']}, bf16 instructions: "
             f"{', '.join(hw['cpu_bf16_flags']) if hw['cpu_bf16_flags'] else 'none (no avx512_bf16, no amx_bf16)'}"
             if hw["cpu_bf16_flags"] is not None else f"CPU {hw['cpu_capability']}, flags unknown")
    lines = ["", f"precision ({where}; precision=auto resolves to {hw['auto']})",
             f"  dense 500x256x256 matmul: float32 {g['float32']:.0f} GFLOP/s, bfloat16 {g['bfloat16']:.0f} GFLOP/s "
             f"({p['bf16_matmul_over_f32']:.2f}x); the fastest, {p['fastest']}, sets the floor"]
    if p["fastest"] == "float32":
        lines.append("  bfloat16 is slower than float32 here (converted in software): the floor is float32's, and "
                     "bfloat16 updates can only lose")
    lines.append(f"  {'update (Circle, paper sizes)':<28}{'GFLOP':>7}{'floor ms':>10}{'float32 ms':>12}{'/floor':>8}"
                 f"{'bfloat16 ms':>13}{'/floor':>8}{'bf16/f32':>10}")
    for name, r in p["rows"].items():
        lines.append(f"  {name:<28}{r['gflop_per_update']:7.3f}{r['floor_ms']:10.2f}{r['float32_ms']:12.2f}"
                     f"{r['float32_over_floor']:8.2f}{r['bfloat16_ms']:13.2f}{r['bfloat16_over_floor']:8.2f}"
                     f"{r['bf16_over_f32']:10.2f}")
    a = p["act_us"]
    lines.append(f"  policy step (Agent.predict, one row): float32 {a['float32']:.0f} us, under bfloat16 autocast "
                 f"{a['bfloat16']:.0f} us ({p['act_bf16_over_f32']:.2f}x): acting stays float32")
    return "\n".join(lines)


def header(result: dict) -> str:
    return (f"rili update speed - torch {result['torch']} on {result.get('device', 'cpu')}, "
            f"{result['threads']} thread(s) "
            f"(OpenMP wait {result.get('omp_wait_policy', '?')}), "
            f"{result['cpus']} CPUs, load average {result['load_before']:.1f} -> {result['load_after']:.1f}")


def table(result: dict) -> str:
    lines = [header(result),
             f"dense 500x256x256 float32 matmul: {result['updates']['matmul_gflops']:.0f} GFLOP/s", "",
             "update (Circle, paper sizes)  ms/update  (min)  GFLOP  floor ms  ours/floor  (min)  "
             "matmul-replay ms  ours/replay  vs baseline"]
    for name, r in result["updates"]["algorithms"].items():
        lines.append(f"  {name:<28}{r['update_ms']:9.2f}{r['update_ms_min']:7.2f}{r['gflop_per_update']:7.3f}"
                     f"{r['floor_ms']:10.2f}{r['ratio_to_floor']:12.2f}{r['ratio_to_floor_min']:7.2f}"
                     f"{r['matmul_replay_ms']:18.2f}"
                     f"{r['ratio_to_matmul_replay']:13.2f}"
                     + (f"{r['over_baseline']:13.2f}" if "over_baseline" in r else ""))
    own = result["updates"]["algorithms"].get(DEFAULT_RILI)
    if own:  # the updates of a 3 000-interaction training: its wall time cannot go below them
        updates = WALL_TIME_INTERACTIONS * own["updates_per_interaction"]
        lines.append(f"  {DEFAULT_RILI}: {WALL_TIME_INTERACTIONS} interactions hold {updates:.0f} updates, "
                     f"{updates * own['floor_ms'] / 1e3:.0f} s at the floor, {updates * own['update_ms'] / 1e3:.0f} s "
                     "at the measured rate")
    lines += ["", "training loop (RILI)    interactions/s  loop ms/int  updates ms/int  loop/updates"]
    for env, r in result["loop"].items():
        if "skipped" in r:
            lines.append(f"  {env:<22}skipped: {r['skipped']}")
        else:
            lines.append(f"  {env:<22}{r['interactions_per_s']:14.2f}{r['loop_ms_per_interaction']:13.1f}"
                         f"{r['updates_ms_per_interaction']:16.1f}{r['loop_over_updates']:14.3f}")
    if result.get("memory"):
        lines += ["", f"memory (RILI, buffer of {MEMORY_INTERACTIONS} interactions)  peak RSS MB  "
                      "agent+buffer MB  buffer tensors MB"]
        for env, r in result["memory"].items():
            if "skipped" in r:
                lines.append(f"  {env:<47}skipped: {r['skipped']}")
            else:
                lines.append(f"  {env:<47}{r['peak_rss_mb']:11.0f}{r['agent_and_buffer_mb']:17.1f}"
                             f"{r['buffer_tensors_mb']:19.1f}")
    if result.get("precision"):
        lines.append(precision_table(result))
    return "\n".join(lines)


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", type=Path, help="also write the results to this file")
    parser.add_argument("--quick", action="store_true", help="fewer repeats (a smoke run, noisier)")
    parser.add_argument("--threads", type=int, default=2, help="torch intra-op threads (default 2)")
    parser.add_argument("--no-memory", action="store_true", help="skip the memory measurement")
    parser.add_argument("--device", default="cpu", help="cpu or cuda[:N] (the memory measurement stays on the CPU)")
    parser.add_argument("--omp-wait-policy", choices=["default", "passive", "active", "PASSIVE", "ACTIVE"],
                        help="OpenMP wait policy (default: $OMP_WAIT_POLICY as it is, or libgomp's own if unset)")
    parser.add_argument("--root", help="measure the rili of this checkout (default: this file's)")
    parser.add_argument("--baseline", metavar="GIT_REV",
                        help="also time the updates of rili/agents at this revision, interleaved (before/after)")
    parser.add_argument("--population", type=int, nargs="+", metavar="S",
                        help="also time populations of these sizes (e.g. 1 2 4 8 16)")
    parser.add_argument("--population-threads", type=int, nargs="+", default=[1, 2], metavar="T",
                        help="thread counts of the population table (default 1 2)")
    parser.add_argument("--population-precision", default="float32", choices=["float32", "bfloat16", "auto"],
                        help="the populations' precision in the population table (the agent alone: float32)")
    parser.add_argument("--only-population", action="store_true", help="skip everything but the population table")
    parser.add_argument("--only-precision", action="store_true", help="skip everything but the precision table")
    parser.add_argument("--memory-child", help=argparse.SUPPRESS)
    parser.add_argument("--population-memory-child", type=int, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    global DEVICE
    DEVICE = args.device
    if DEVICE.startswith("cuda") and not torch.cuda.is_available():
        parser.error(f"--device {DEVICE}: torch sees no CUDA device")
    torch.set_num_threads(args.threads)
    if args.memory_child:
        print(json.dumps(memory_child(args.memory_child)))
        return {}
    if args.population_memory_child:
        print(json.dumps(population_memory_child(args.population_memory_child)))
        return {}
    repeats, per_repeat, loop_repeats = (3, 5, 3) if args.quick else (21, 10, 15)
    result = {"torch": torch.__version__, "device": DEVICE, "threads": torch.get_num_threads(), "cpus": os.cpu_count(),
              "omp_wait_policy": WAIT_POLICY, "root": ROOT,
              "machine": platform.processor() or platform.machine(), "load_before": os.getloadavg()[0]}
    if not (args.only_population or args.only_precision):
        result["updates"] = bench_updates(repeats, per_repeat, args.baseline)
        result["baseline"] = args.baseline
        result["loop"] = bench_loop(loop_repeats)
        result["memory"] = {} if args.no_memory else bench_memory(args.threads)
    if not args.only_population:
        result["precision"] = bench_precision(repeats, per_repeat)
    if args.population:
        size, many, interactions, training_repeats = (2, 2, 2, 2) if args.quick else (4, 10, 30, 3)
        result["population"] = {
            "updates": bench_population(args.population, args.population_threads, repeats, per_repeat,
                                        args.population_precision),
            # 4 members at the paper's sizes, and 10 (experiment 1's seed count) with the quick budget's networks;
            # --quick, a smoke run: 2 members of each, 2 interactions twice
            "training": [bench_population_training(size, interactions, training_repeats),
                         bench_population_training(many, interactions, training_repeats, **QUICK_NETS)]}
        if not args.no_memory:
            proc = subprocess.run([sys.executable, __file__, "--population-memory-child", "8", "--threads", "1",
                                   "--root", ROOT], capture_output=True, text=True, check=True)
            result["population"]["memory"] = json.loads(proc.stdout.strip().splitlines()[-1])
    result["load_after"] = os.getloadavg()[0]
    if args.only_precision:
        print(header(result) + precision_table(result))
    else:
        print(table(result) if not args.only_population else
              f"rili population speed - torch {result['torch']} on {DEVICE}, {result['cpus']} CPUs "
              f"({result['machine']}), load average {result['load_before']:.1f} -> {result['load_after']:.1f}")
    if args.population:
        print(population_table(result))
    if args.json:
        args.json.write_text(json.dumps(result, indent=2))
    return result


if __name__ == "__main__":
    main()
