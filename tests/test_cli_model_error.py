"""``masac evaluate --perturb``: the nominal-and-perturbed table through the console script."""

import csv
import subprocess
import sys
from pathlib import Path

MASAC_CLI = str(Path(sys.executable).with_name("masac"))


def test_evaluate_perturb_writes_every_baseline_on_nominal_and_perturbed_robots(tmp_path):
    out = tmp_path / "report"
    run = subprocess.run(
        [MASAC_CLI, "evaluate", "--perturb", "mismatch", "--episodes", "1", "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert run.returncode == 0, run.stderr
    assert "mismatch (change)" in run.stdout
    rows = {r["controller"]: r for r in csv.DictReader((out / "model_error.csv").open())}
    assert set(rows) == {
        "PID (velocity)",
        "PID (torque, ours)",
        "PD + gravity (model-based)",
        "computed torque (model-based)",
        "PID (torque, tuned for model error)",
        "PD + gravity (tuned for model error)",
        "computed torque (tuned for model error)",
        "computed torque (predicting 1 period of delay)",
        "computed torque (filter on a preview of 10)",
        "PID (torque, on a fit of the preview of 10)",
        "PD (torque, on a fit of the preview of 10)",
    }
    ct = rows["computed torque (model-based)"]
    # the preview baseline ran in its own env (a preview of 10): it tracks better than computed torque
    assert float(rows["computed torque (filter on a preview of 10)"]["nominal"]) < 0.7 * float(ct["nominal"])
    # the model-based controller keeps its nominal model: the mismatch costs it tracking
    assert float(ct["mismatch"]) > 1.2 * float(ct["nominal"])
    # the PID on the preview has no model to be wrong: the mismatch barely moves it
    pid = rows["PID (torque, on a fit of the preview of 10)"]
    assert float(pid["mismatch"]) < 1.1 * float(pid["nominal"]) < 0.8 * float(ct["nominal"])
    assert abs(float(ct["mismatch_degradation"]) - (float(ct["mismatch"]) / float(ct["nominal"]) - 1)) < 1e-12
    assert (out / "model_error.md").read_text().startswith("| controller | nominal | mismatch (change) |")
