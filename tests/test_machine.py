"""Which machine made a figure or a run: /proc/cpuinfo read right on x86-64 and aarch64, the
label every figure carries, and the kernel named or 'none'."""

import numpy as np
import pytest
from masac import plots
from masac.machine import CpuInfo, cpu_info, cpu_label, parse_cpuinfo

SAPPHIRE_RAPIDS = """processor\t: 0
vendor_id\t: GenuineIntel
cpu family\t: 6
model\t\t: 143
model name\t: Intel(R) Xeon(R) Platinum 8480+
flags\t\t: fpu sse2 avx2 fma avx512f avx512bw avx512vl avx512dq avx512_bf16 amx_bf16 amx_tile

processor\t: 1
model name\t: a second entry that must not be read
flags\t\t: fpu
"""

ZEN3 = "processor\t: 0\ncpu family\t: 25\nmodel\t\t: 1\nmodel name\t: AMD EPYC\nflags\t\t: sse2 avx2 fma\n"

GRAVITON = """processor\t: 0
BogoMIPS\t: 243.75
Features\t: fp asimd evtstrm aes pmull sha1 sha2 crc32 atomics
CPU implementer\t: 0x41
"""


def test_the_first_processor_entry_gives_name_family_model_and_vector_units_most_capable_first():
    info = parse_cpuinfo(SAPPHIRE_RAPIDS)
    assert info == CpuInfo(
        name="Intel(R) Xeon(R) Platinum 8480+",
        family="6",
        model="143",
        vector_units=("AMX", "AVX512-BF16", "AVX-512", "AVX2"),
    )
    assert (
        info.label()
        == "Intel(R) Xeon(R) Platinum 8480+ (family 6, model 143), AMX + AVX512-BF16 + AVX-512 + AVX2"
    )
    assert parse_cpuinfo(ZEN3).label() == "AMD EPYC (family 25, model 1), AVX2"


def test_an_aarch64_entry_without_a_model_name_still_names_a_cpu_and_its_neon_unit():
    info = parse_cpuinfo(GRAVITON)
    assert info.vector_units == ("NEON",)
    assert info.name and not info.family
    assert info.label().endswith(", NEON")
    assert parse_cpuinfo("").label().endswith(", no SIMD flags")


def test_the_label_names_this_cpu_its_cpu_count_and_the_kernel_auto_runs(monkeypatch):
    from masac.agents.native_mlp import native_kernel

    label = cpu_label()
    assert label.startswith(cpu_info().label() + "; ")
    assert label.endswith(f"native kernel {native_kernel()}")
    assert " CPUs; " in label
    # a kernel this CPU cannot run named in MASAC_SIMD: the label says none, it does not raise
    monkeypatch.setenv("MASAC_SIMD", "no-such-kernel")
    assert cpu_label().endswith("native kernel none")


def test_saving_a_figure_does_not_import_torch(tmp_path):
    import subprocess
    import sys

    code = (
        "import sys; from masac import plots; fig, ax = plots.subplots(); "
        f"plots.save_figure(fig, {str(tmp_path / 'f.png')!r}); print('torch' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_every_saved_figure_carries_the_machine_once(tmp_path):
    fig, ax = plots.subplots()
    ax.plot(np.arange(3))
    path = plots.save_figure(fig, tmp_path / "a" / "f.png")
    plots.save_figure(fig, tmp_path / "f2.png")
    stamps = [t.get_text() for t in fig.texts if t.get_text().startswith("made on ")]
    assert stamps == [f"made on {cpu_label()}"]
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("make", ["rmse", "seeds"])
def test_the_package_figures_go_through_the_stamp(tmp_path, monkeypatch, make):
    from types import SimpleNamespace

    stamped = []
    real = plots.save_figure

    def spy(fig, path):
        out = real(fig, path)
        stamped.append([t.get_text() for t in fig.texts if t.get_text().startswith("made on ")])
        return out

    monkeypatch.setattr(plots, "save_figure", spy)
    if make == "rmse":
        plots.plot_rmse(
            [SimpleNamespace(name="c", rmse_mean=np.array([1e-3, 2e-3, 3e-3]))], tmp_path / "r.png"
        )
    else:
        summary = SimpleNamespace(name="c", sums=[0.005, 0.006], mean=0.0055, std=0.0005)
        plots.plot_seeds([summary], tmp_path / "s.png")
    assert stamped == [[f"made on {cpu_label()}"]]
