"""The arithmetic a learner's updates run in: the ``precision`` setting resolved, and the native
kernel of the fused precisions (``"bf16-fused"``, ``"fp32-fused"``).

Every question to the native library about its kernels is asked here (a test that pretends to be
another host patches ``native_kernel`` and ``native_kernels`` of this module; both take the
operands, ``"bf16"`` or ``"fp32"``).
"""

from __future__ import annotations

import torch

from masac.agents.config import MASACConfig
from masac.agents.native_mlp import FUSED_OPERANDS, native_kernel, native_kernels

#: the dtype of the hidden layers for each ``precision`` setting (None: float32 throughout; a
#: fused precision's own name routes the networks through the fused passes)
COMPUTE_DTYPES = {"fp32": None, "bf16": torch.bfloat16, **{p: p for p in FUSED_OPERANDS}}


#: the native kernels whose products are float32 FMA chains in one order: the same bits, for
#: either operands ("avx512-bf16" gave them too where it was tested, but flushes values below
#: 2^-126 to zero)
FMA_KERNELS = {"avx512", "avx2", "portable"}


def resolve_precision(c: MASACConfig, device: torch.device) -> str:
    """The precision a learner runs (``"auto"`` resolved: see ``MASACConfig.precision``).

    ``"auto"`` on the CPU without ``crossq`` or ``compile`` is ``"bf16-fused"``, the fastest
    native update, wherever a native kernel runs (AMX, AVX512-BF16, AVX-512, AVX2), and
    ``"fp32"`` (torch) where only the slow portable loops do. On AVX2 ``"fp32-fused"`` runs
    the same products (float32 FMAs either way) but moves twice the bytes around them: 4 %
    slower on one thread and 9 % on two (BENCHMARKS.md), and it tracked no better at the
    demo's 40,000 steps (3 seeds), so it is a choice, not the default.

    Elsewhere (a GPU, ``crossq``, ``compile``): ``"fp32"``."""
    if c.precision != "auto":
        return c.precision
    if c.crossq or c.compile or device.type != "cpu":
        return "fp32"
    return "bf16-fused" if native_kernel() != "portable" else "fp32"


def kernel_of(precision: str, saved: str | None = None) -> str | None:
    """The native kernel the updates of ``precision`` run on here: ``saved`` (a checkpoint's)
    where this CPU runs it for the precision's operands, else the fastest it runs for them
    (or ``MASAC_SIMD``'s); None for torch's arithmetic."""
    operands = FUSED_OPERANDS.get(precision)
    if operands is None:
        return None
    return saved if saved in native_kernels(operands) else native_kernel(operands)
