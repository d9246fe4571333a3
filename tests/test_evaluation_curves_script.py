"""scripts/evaluation_curves.py: the periodic evaluations of runs drawn by group, and the files
it refuses."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))
import evaluation_curves  # noqa: E402


def _csv(path: Path, steps, values) -> str:
    lines = ["timesteps,rmse_motor1,rmse_sum"] + [f"{s},0.1,{v}" for s, v in zip(steps, values, strict=True)]
    path.write_text("\n".join(lines) + "\n")
    return str(path)


def test_groups_are_drawn_and_mismatched_or_foreign_files_refused(tmp_path, capsys):
    a = _csv(tmp_path / "a.csv", [10, 20, 30], [0.3, 0.2, 0.1])
    b = _csv(tmp_path / "b.csv", [10, 20], [0.4, 0.25])  # a shorter seed: cut to the common steps
    out = tmp_path / "curves.png"
    evaluation_curves.main(["--out", str(out), "--group", "learner", a, b, "--group", "other", a])
    assert out.stat().st_size > 1000 and out.read_bytes()[:4] == b"\x89PNG"
    shifted = _csv(tmp_path / "c.csv", [15, 25], [0.4, 0.2])
    with pytest.raises(SystemExit):
        evaluation_curves.main(["--out", str(out), "--group", "learner", a, shifted])
    assert "different steps" in capsys.readouterr().err
    foreign = tmp_path / "d.csv"
    foreign.write_text("step,reward\n1,2\n")
    with pytest.raises(SystemExit, match="not an evaluations.csv"):
        evaluation_curves.main(["--out", str(out), "--group", "learner", str(foreign)])
    with pytest.raises(SystemExit):
        evaluation_curves.main(["--out", str(out), "--group", "alone"])
    assert "give its evaluations.csv files" in capsys.readouterr().err
