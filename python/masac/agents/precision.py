"""The arithmetic a learner's updates run in: the ``precision`` setting resolved, and the native
kernel of ``"bf16-fused"``.

Every question to the native library about its kernels is asked here (a test that pretends to be
another host patches ``native_kernel`` and ``native_kernels`` of this module).
"""

from __future__ import annotations

import torch

from masac.agents.config import MASACConfig
from masac.agents.native_mlp import FUSED, native_kernel, native_kernels

#: the dtype of the hidden layers for each ``precision`` setting (None: float32 throughout)
COMPUTE_DTYPES = {"fp32": None, "bf16": torch.bfloat16, "bf16-fused": FUSED}


#: the native kernels whose products are float32 FMA chains in one order: the same bits
#: ("avx512-bf16" gave them too where it was tested, but flushes values below 2^-126 to zero)
FMA_KERNELS = {"avx512", "avx2", "portable"}


def resolve_precision(c: MASACConfig, device: torch.device) -> str:
    """The precision a learner runs (``"auto"`` resolved: see ``MASACConfig.precision``)."""
    if c.precision != "auto":
        return c.precision
    plain = not (c.crossq or c.compile)
    native = native_kernel() != "portable"  # AMX tiles, or float32 FMA on AVX-512 or AVX2
    return "bf16-fused" if plain and device.type == "cpu" and native else "fp32"


def kernel_of(precision: str) -> str | None:
    """The native kernel the updates of ``precision`` run on here: the fastest this CPU runs
    (or ``MASAC_SIMD``'s) for ``"bf16-fused"``, None for torch's arithmetic."""
    return native_kernel() if precision == "bf16-fused" else None


def runnable_kernel(kernel: str | None) -> str:
    """``kernel`` where this host runs it, else the one it would choose itself."""
    return kernel if kernel in native_kernels() else native_kernel()
