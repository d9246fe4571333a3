"""The Agile Eye's committed figures stay what they were when the robot interface and the Delta
came in: the four baselines on the standard evaluation episodes (8 episodes, seed 2024, the bed
moving; the episodes every results table uses) give the numbers of the committed table
``results/demo_native_zen5/rmse.csv`` (made before the envs were generalised over robots), and
the nominal column of the model-error table."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest
from masac.evaluation import Scenario, evaluate
from masac.training import BASELINE_LABELS, BASELINES, env_for, make_controller

RESULTS = Path(__file__).resolve().parents[1] / "results"


def _committed(path: Path) -> dict[str, dict[str, str]]:
    with open(path, newline="") as f:
        return {row["controller"]: row for row in csv.DictReader(f)}


def test_the_baselines_reproduce_the_committed_seed_2024_table():
    table = _committed(RESULTS / "demo_native_zen5" / "rmse.csv")
    errors = _committed(RESULTS / "model_error" / "baselines.csv")
    scenario = Scenario()  # 8 episodes, seed 2024, bed on: the standard scenario
    for algo in BASELINES:
        label = BASELINE_LABELS[algo]
        env = scenario.env(env_for(algo, 1).spec_dict())
        result = evaluate(make_controller(algo, env), env, seed=scenario.seed, name=label)
        row = result.row()
        for key in ("motor1", "motor2", "motor3", "sum", "sum_std"):
            # the same arithmetic on every machine but for libm's and NumPy's last bits
            assert row[key] == pytest.approx(float(table[label][key]), rel=1e-9), (label, key)
        assert row["completed"] == table[label]["completed"]
        assert result.rmse_sum == pytest.approx(float(errors[label]["nominal"]), rel=1e-9), label
