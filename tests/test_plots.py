"""The plots as a library: figures of their own, written atomically, no global matplotlib state."""

from __future__ import annotations

import subprocess
import sys


def test_plots_leave_the_callers_matplotlib_backend_and_pyplot_alone(tmp_path):
    code = f"""
import sys, matplotlib
matplotlib.use("svg")
from masac import plots
logs = [{{"timesteps": t, "reward_per_step": -1.0 / t}} for t in (1000, 2000, 3000)]
path = plots.plot_training({{"A": [logs]}}, {str(tmp_path / "t.png")!r})
assert path.stat().st_size > 5000 and path.read_bytes()[:4] == b"\\x89PNG"
assert matplotlib.get_backend() == "svg", matplotlib.get_backend()
assert "matplotlib.pyplot" not in sys.modules
print("ok")
"""
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    assert run.stdout.strip() == "ok"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["t.png"]  # no temporary file left
