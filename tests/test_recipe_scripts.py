"""The scripts behind results/recipes: the time-to-beat table read from training curves."""

from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _curve(path: Path, points: list[tuple[int, float, float]]) -> None:
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["timesteps", "updates", "train_wall_s", "rmse_sum"])
        for steps, wall, rmse in points:
            w.writerow([steps, steps // 2, wall, rmse])


def _run(*args: str):
    return subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "time_to_beat.py"), *args], capture_output=True, text=True
    )


def test_time_to_beat_reads_the_first_crossing_cuts_at_the_budget_and_pairs_seeds(tmp_path):
    base = tmp_path / "baselines.csv"
    base.write_text(
        'controller,nominal\nPID (velocity),0.03\n"PID (torque, ours)",0.014\nPD + gravity (model-based),0.0066\n'
    )
    # recipe "good": below PD + gravity at 600 s on seed 0, 720 s on seed 1; its last point
    # overran a 15-minute budget
    _curve(
        tmp_path / "good_seed0_curve.csv", [(10_000, 120, 0.02), (20_000, 600, 0.006), (30_000, 950, 0.001)]
    )
    _curve(
        tmp_path / "good_seed1_curve.csv", [(10_000, 120, 0.012), (20_000, 720, 0.0065), (30_000, 960, 0.001)]
    )
    _curve(tmp_path / "slow_seed0_curve.csv", [(10_000, 120, 0.04), (20_000, 600, 0.02)])
    _curve(tmp_path / "slow_seed1_curve.csv", [(10_000, 120, 0.05), (20_000, 600, 0.025)])
    out = tmp_path / "out"
    r = _run(
        str(tmp_path / "good"),
        str(tmp_path / "slow"),
        "--baselines",
        str(base),
        "--out",
        str(out),
        "--minutes",
        "15",
        "--pair",
        "good",
        "slow",
    )
    assert r.returncode == 0, r.stderr
    text = (out / "time_to_beat.md").read_text()
    good = next(line for line in text.splitlines() if line.startswith("| good "))
    # cut at 15 min: the finals are 0.006 and 0.0065, not the overrunning 0.001
    assert "0.0063 ± 0.0004" in good and "11.0 min (2/2 seeds)" in good
    slow = next(line for line in text.splitlines() if line.startswith("| slow "))
    assert slow.endswith("| 10.0 min (2/2 seeds) | - | - |")
    assert "| good | slow | 2 | 2 of 2 |" in text
    assert (out / "time_to_beat.png").stat().st_size > 1000
    # a pair without two common seeds is refused, naming the option
    _curve(tmp_path / "one_seed0_curve.csv", [(10_000, 120, 0.02)])
    r = _run(
        str(tmp_path / "good"),
        str(tmp_path / "one"),
        "--baselines",
        str(base),
        "--out",
        str(out),
        "--pair",
        "good",
        "one",
    )
    assert r.returncode == 2 and "--pair" in r.stderr


def test_time_to_beat_cuts_at_equal_steps_under_a_name_of_its_own(tmp_path):
    base = tmp_path / "baselines.csv"
    base.write_text("controller,nominal\nPID (velocity),0.03\n")
    _curve(tmp_path / "a_seed0_curve.csv", [(10_000, 100, 0.02), (20_000, 200, 0.010), (30_000, 300, 0.001)])
    _curve(tmp_path / "a_seed1_curve.csv", [(10_000, 100, 0.02), (20_000, 900, 0.012), (30_000, 999, 0.001)])
    out = tmp_path / "out"
    args = [str(tmp_path / "a"), "--baselines", str(base), "--out", str(out)]
    r = _run(*args, "--steps", "20000", "--name", "ablations")
    assert r.returncode == 0, r.stderr
    # both seeds end at 20,000 steps, however long the second one took
    row = next(line for line in (out / "ablations.md").read_text().splitlines() if line.startswith("| a "))
    assert "0.0110 ± 0.0014" in row and "| 20,000 |" in row
    assert (out / "ablations.png").is_file() and not (out / "time_to_beat.md").exists()
    for bad, option in (
        (["--steps", "0"], "--steps"),
        (["--steps", "1", "--minutes", "1"], "--steps"),
        (["--name", "../x"], "--name"),
    ):
        r = _run(*args, *bad)
        assert r.returncode == 2 and option in r.stderr.strip().splitlines()[-1]
