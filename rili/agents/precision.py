"""The ``precision`` option: bfloat16 mixed precision of the update, and where ``auto`` finds it fast.

:func:`resolve_precision` turns the option (``float32``, ``bfloat16`` or ``auto``) into the precision an
agent trains in, once, when it is built; :func:`autocast` is the context its update's forward passes run in.
:func:`fast_bfloat16` is the probe ``auto`` asks: a CUDA device of compute capability 8.0 or more (Ampere on, whose
tensor cores multiply bfloat16), or a CPU with AVX512-BF16 or AMX instructions. A CPU without them (AVX2 only, say)
converts bfloat16 in software around float32 arithmetic, which is slower than float32 itself, so ``auto`` keeps
float32 there. The probe reads the instruction set (torch's own CPU probes, else /proc/cpuinfo) rather than timing
a matmul at startup: a timing on a shared machine could pick differently from one run to the next, and ``auto``
must resolve alike for every run and resume on one machine. ``auto`` is opt-in: no recipe sets it, so the
``paper`` and ``default`` recipes train in float32 on every machine, to the bit as before.

What bfloat16 changes (:meth:`rili.agents.Agent.mixed_precision`): the matmuls of the update's forward passes
(the actor's, the critics' and their targets', the encoder's and the decoder's linear layers, batched or vmapped)
and so the matmuls of their backward passes, which autocast runs in bfloat16 with float32 accumulation. What stays
float32, and why:

- the master weights, the gradients they receive and Adam's moments (the optimisers step float32 tensors):
  bfloat16 keeps 8 significant bits, so a weight of 0.2 moves in steps of 0.001 and an Adam step of lr = 3e-4
  would round away;
- the target critics' Polyak averages (tau = 0.005), for the same reason;
- the temperature log alpha and its loss, the policy's log-probability with its tanh correction (the actor's
  outputs are cast to float32 before it: the entropy term is a sum of logs whose errors would not cancel);
- the twin critics' one-unit output layer, a multiply-and-sum of the bfloat16 activations by float32 weights,
  so Q leaves the critic in float32 (a bfloat16 output would round it in steps of 0.03 at |Q| = 4-8, where the
  shipped Circle critic's Q lies, an eighth of a step's scaled reward of about 0.24);
- every loss and its reduction (the networks' outputs are cast to float32 before the mean squared errors, the
  Bellman targets and the twin minimum): a mean of B x H terms must not accumulate in 8 bits;
- the GRU's gates and state, carried across k steps, and the critics' LayerNorm statistics;
- acting: a policy step multiplies one row, where casting the weights to bfloat16 costs more than the product,
  so :meth:`~rili.agents.Agent.act` and evaluation run float32 whatever the precision (and a checkpoint acts
  alike under either).

A checkpoint holds float32 weights and optimiser state under either precision, so it loads and continues under
the other (``Agent.load(path, precision=...)``).
"""

from __future__ import annotations

import contextlib
import functools
from pathlib import Path
from typing import ContextManager

import torch

from rili.agents.config import PRECISIONS

# The CPU flags (Linux's /proc/cpuinfo names) of instructions that multiply bfloat16 in hardware.
FAST_BF16_CPU_FLAGS = ("avx512_bf16", "amx_bf16")
CPUINFO = Path("/proc/cpuinfo")


def check_precision(precision: object) -> str:
    """``precision`` if it is one of :data:`PRECISIONS`, else ValueError naming it and the accepted ones."""
    if precision not in PRECISIONS:
        raise ValueError(f"precision must be one of {', '.join(PRECISIONS)}, got {precision!r}")
    return str(precision)


def resolve_precision(precision: str, device: str | torch.device = "cpu") -> str:
    """The precision an agent on ``device`` trains in: ``precision`` itself, or for ``auto``,
    ``bfloat16`` where :func:`fast_bfloat16` says the device runs it fast and ``float32`` elsewhere."""
    check_precision(precision)
    if precision != "auto":
        return precision
    return "bfloat16" if fast_bfloat16(device) else "float32"


def fast_bfloat16(device: str | torch.device = "cpu") -> bool:
    """Whether ``device`` multiplies bfloat16 in hardware: a CUDA device of compute capability 8.0 or more
    (``torch.cuda.is_bf16_supported()`` also says yes where bfloat16 is only emulated, on older GPUs), or a CPU
    with AVX512-BF16 or AMX (:func:`cpu_fast_bfloat16`)."""
    device = torch.device(device)
    if device.type == "cuda":
        return torch.cuda.is_available() and torch.cuda.get_device_capability(device) >= (8, 0)
    if device.type == "cpu":
        return cpu_fast_bfloat16()
    return False


@functools.lru_cache(maxsize=1)
def cpu_fast_bfloat16() -> bool:
    """Whether this CPU has AVX512-BF16 or AMX: torch's own CPU probes where it has them (private functions of
    ``torch.cpu`` in torch 2.x, read through cpuinfo on any OS), else the flags of /proc/cpuinfo on Linux, else
    False. (``torch.backends.cpu.get_cpu_capability()`` names only the vector width, "AVX512" or "AVX2", which does
    not tell whether bfloat16 instructions are there.)"""
    probes = [getattr(torch.cpu, name, None) for name in ("_is_avx512_bf16_supported", "_is_amx_tile_supported")]
    if all(callable(probe) for probe in probes):
        try:
            return any(bool(probe()) for probe in probes)
        except Exception:  # a probe torch has but cannot run here: fall back to the flags
            pass
    flags = cpu_flags()
    return flags is not None and any(flag in flags for flag in FAST_BF16_CPU_FLAGS)


def cpu_flags(path: Path = CPUINFO) -> set[str] | None:
    """The CPU flags listed in ``path`` (Linux's /proc/cpuinfo ``flags`` lines), or None where it cannot be read."""
    try:
        text = path.read_text()
    except OSError:
        return None
    flags: set[str] = set()
    for line in text.splitlines():
        key, _, value = line.partition(":")
        if key.strip() == "flags":
            flags.update(value.split())
    return flags


def autocast(precision: str, device: torch.device) -> ContextManager:
    """The context of the update's forward passes: ``torch.autocast(device.type, dtype=torch.bfloat16)`` for a
    resolved ``bfloat16``, nothing for ``float32`` (so float32 runs exactly the ops it ran before)."""
    if precision == "bfloat16":
        return torch.autocast(device.type, dtype=torch.bfloat16)
    return contextlib.nullcontext()


__all__ = ["PRECISIONS", "autocast", "check_precision", "cpu_fast_bfloat16", "cpu_flags", "fast_bfloat16",
           "resolve_precision"]
