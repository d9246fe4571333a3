"""The Delta's committed figures stay what they were when the disturbance bed and the
position-limit rule came into the robot interface: computed torque and PD + gravity, as tuned in
``results/delta/baselines.csv``, give that table's numbers on its episodes (8 episodes of 20 s,
seed 2024), nominal and with the "all" preset (delay, noise, mismatch), where PD + gravity's
episodes stop at a position limit."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest
from masac.robots.controllers import ComputedTorque, PDGravity, run_episodes

TABLE = Path(__file__).resolve().parents[1] / "results" / "delta" / "baselines.csv"

CONTROLLERS = {
    "computed torque": lambda: ComputedTorque(kp=8100.0, kd=180.0, window=20),
    "PD + gravity": lambda: PDGravity(kp=8000.0, kd=80.0),
}


def _committed() -> dict[tuple[str, str], dict[str, str]]:
    with open(TABLE, newline="") as f:
        return {(r["controller"], r["scenario"]): r for r in csv.DictReader(f)}


@pytest.mark.parametrize("preset", ["nominal", "all"])
@pytest.mark.parametrize("name", sorted(CONTROLLERS))
def test_the_delta_baselines_reproduce_the_committed_table(name, preset):
    row = _committed()[(name, f"random, {preset}")]
    controller = CONTROLLERS[name]()
    assert controller.name == row["gains"]  # the gains the table was made with
    r = run_episodes("delta", controller, episodes=8, seed=2024, perturb=preset)
    # the same arithmetic on every machine but for libm's last bits
    assert r.mean_rmse_sum == pytest.approx(float(row["rmse_sum"]), rel=1e-9)
    assert float(r.pose_rmse_mm.mean()) == pytest.approx(float(row["pose_rmse_mm"]), rel=1e-9)
    assert int(r.failed.sum()) == int(row["failed"])
    assert "; ".join(sorted({s for s in r.failure_reasons if s})) == row["failure_reasons"]
