"""Which machine made a figure or a run: the CPU's model, its vector units and masac's kernel.

Speed figures mean nothing without the CPU they were measured on, and the native update's
speed depends on its vector units (AMX, AVX-512, AVX2) more than on its clock. So every
figure :func:`masac.plots.save_figure` writes carries :func:`cpu_label` in a corner, and
every ``run.json`` names the CPU beside the precision and kernel it trained in.

    >>> from masac.machine import parse_cpuinfo
    >>> info = parse_cpuinfo("model name\\t: AMD EPYC\\ncpu family\\t: 25\\nmodel\\t\\t: 1\\n"
    ...                      "flags\\t\\t: fpu sse2 avx2 fma\\n")
    >>> info.label()
    'AMD EPYC (family 25, model 1), AVX2'
"""

from __future__ import annotations

import os
import platform
from dataclasses import dataclass
from functools import lru_cache

#: the vector units that pick masac's native kernel, as their names in ``/proc/cpuinfo``
#: (``lscpu``'s flags) and as the label writes them, the most capable first
VECTOR_UNITS = (
    ("amx_tile", "AMX"),
    ("avx512_bf16", "AVX512-BF16"),
    ("avx512f", "AVX-512"),
    ("avx2", "AVX2"),
    ("asimd", "NEON"),
)


@dataclass(frozen=True)
class CpuInfo:
    """A CPU as ``/proc/cpuinfo`` describes it (fields it lacks are empty)."""

    #: the model name (``"AMD EPYC"``, ``"Intel(R) Xeon(R) Platinum 8480+"``)
    name: str
    #: ``cpu family`` and ``model`` (they tell a Zen 3 from a Zen 5 where the name does not)
    family: str = ""
    model: str = ""
    #: the vector units of :data:`VECTOR_UNITS` it has, as the label writes them
    vector_units: tuple[str, ...] = ()

    def label(self) -> str:
        """``"AMD EPYC (family 25, model 1), AVX2"``: the name, the family and model where
        known, and the vector units (``"no SIMD flags"`` where it shows none)."""
        ids = ", ".join(
            f"{key} {value}" for key, value in (("family", self.family), ("model", self.model)) if value
        )
        name = f"{self.name} ({ids})" if ids else self.name
        return f"{name}, {' + '.join(self.vector_units) or 'no SIMD flags'}"


def parse_cpuinfo(text: str) -> CpuInfo:
    """The first processor's entry of a ``/proc/cpuinfo`` text as a :class:`CpuInfo`."""
    fields: dict[str, str] = {}
    for line in text.splitlines():
        key, sep, value = line.partition(":")
        key = key.strip()
        if not sep:
            if fields:  # a blank line ends the first processor's entry
                break
            continue
        fields.setdefault(key, value.strip())
    flags = set((fields.get("flags") or fields.get("Features") or "").split())
    units = tuple(label for flag, label in VECTOR_UNITS if flag in flags)
    name = fields.get("model name") or fields.get("Hardware") or platform.processor() or platform.machine()
    return CpuInfo(
        name=name or "unknown CPU",
        family=fields.get("cpu family", ""),
        model=fields.get("model", ""),
        vector_units=units,
    )


@lru_cache(maxsize=1)
def cpu_info() -> CpuInfo:
    """This machine's CPU (read once; where ``/proc/cpuinfo`` cannot be read, the platform's
    name without vector units)."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as f:
            return parse_cpuinfo(f.read())
    except OSError:
        return CpuInfo(name=platform.processor() or platform.machine() or "unknown CPU")


def cpu_label() -> str:
    """This machine: ``"AMD EPYC (family 25, model 1), AVX2; 2 CPUs; native kernel avx2"``,
    the line every figure carries. The kernel is the one the native update runs here
    (``MASAC_SIMD`` honoured; ``"none"`` where it names a kernel this CPU cannot run). Asked of
    the extension itself, so that drawing a figure never imports torch."""
    from masac import _native
    from masac.errors import MasacError

    try:
        kernel = _native.ensemble_mlp_kernel()
    except MasacError:  # a figure is still written where MASAC_SIMD names a kernel in vain
        kernel = "none"
    return f"{cpu_info().label()}; {os.cpu_count() or '?'} CPUs; native kernel {kernel}"
