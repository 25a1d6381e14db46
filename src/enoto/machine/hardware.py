"""What this machine's CPU can do, where it changes which setting is fastest.

The ``paper`` and ``cpu`` presets compute the SAC-N / CQL-N / Cal-QL learner's products in
bfloat16 (``methods.BF16_LEARNERS``), which is faster only on a CPU with bfloat16 instructions
(AVX512-BF16 or AMX). Without them it is slower: on 2 cores of an AMD EPYC family 25 model 1
(Zen 3, AVX2 only), ``enoto bench`` ran CQL-N (N = 10, the ``cpu`` sizes, 10 fused updates) at
0.78-0.82x float32's rate, and at the paper's sizes at 0.70-0.78x (docs/benchmarks.md, "bfloat16
without bfloat16 instructions"). The preset keeps its dtype (a command computes the same on every
machine); :func:`bfloat16_hint` says how to get the speed back."""

from __future__ import annotations

from pathlib import Path

BF16_FLAGS = ("avx512_bf16", "amx_bf16")
"""``/proc/cpuinfo`` flags of the instructions that run bfloat16 products natively."""


def cpu_flags(cpuinfo: str | Path = "/proc/cpuinfo") -> set[str] | None:
    """The first processor's flags, or None where the file is missing (not Linux) or lists none."""
    try:
        text = Path(cpuinfo).read_text()
    except OSError:
        return None
    for line in text.splitlines():
        key, _, value = line.partition(":")
        if key.strip() == "flags":
            return set(value.split())
    return None


def bfloat16_hint(
    run, sources: dict[str, str], flags: set[str] | None = None, backend: str | None = None
) -> str | None:
    """One line for a run whose bfloat16 products came from its preset on a CPU without bfloat16
    instructions; None where the products are float32, ``--set`` or a checkpoint chose the dtype,
    the backend is not the CPU, or the CPU's flags are unknown. ``run``: a RunConfig;
    ``sources``: :func:`enoto.run.methods.resolve`'s."""
    from_preset = [
        side
        for side in ("offline", "online")
        if getattr(run, side) is not None
        and getattr(run, side).compute_dtype == "bfloat16"
        and sources.get(f"{side}.compute_dtype", "").startswith("preset")
    ]
    if not from_preset:
        return None
    flags = cpu_flags() if flags is None else flags
    if flags is None or flags & set(BF16_FLAGS) or (backend or default_backend()) != "cpu":
        return None
    return (
        f"enoto: note: preset {run.preset} computes in bfloat16, and this CPU has no bfloat16 instructions "
        f"({' or '.join(BF16_FLAGS)}), so float32 is faster here (updates 1.1-1.5x as fast on a Zen 3, "
        f"docs/benchmarks.md): --set compute_dtype=float32 (the numbers then differ by bfloat16's rounding)"
    )


def default_backend() -> str:
    """jax's default backend ("cpu", "gpu", …); asked only where the CPU lacks the instructions,
    so that a bfloat16-capable machine never starts a backend here."""
    import jax

    return jax.default_backend()
