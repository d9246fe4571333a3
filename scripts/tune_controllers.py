"""Tunes the model-based controllers' gains by grid search on training seeds.

The evaluation seed (2024, ``masac evaluate``'s default) is never used here: every candidate is
scored by its RMSE sum (the paper's metric, :func:`masac.evaluation.evaluate`) averaged over the
episodes of the *training* seeds ``--seeds`` (default 0 and 1, 8 episodes each, the standard
scenario with the moving bed), and the best candidate becomes the controller's default.

Search ranges (every combination is tried):

- PD + gravity: ``kp`` in 4..28 N m/rad, ``kd`` in 0.04..0.2 N m s/rad;
- computed torque: natural frequency ``w = sqrt(kp)`` in 30..70 rad/s, damping ratio
  ``zeta = kd / (2 w)`` in 0.7..1.4, reference-filter window 10..30 samples.

Writes one CSV per controller and ``tuning.md`` to ``--out`` (default
``results/model_based``)::

    python scripts/tune_controllers.py               # ~15 min on a 2-core laptop
"""

from __future__ import annotations

import argparse
import csv
import itertools
import time
from pathlib import Path

import numpy as np

from masac.controllers import ComputedTorque, PDGravity
from masac.envs import AgileEyeBatchEnv
from masac.evaluation import evaluate

PD_GRID = {"kp": [4.0, 6.0, 8.0, 10.0, 14.0, 20.0, 28.0], "kd": [0.04, 0.06, 0.08, 0.1, 0.14, 0.2]}
CT_GRID = {"w": [30.0, 40.0, 50.0, 60.0, 70.0], "zeta": [0.7, 1.0, 1.4], "window": [10, 15, 20, 30]}


def score(make, seeds: list[int], episodes: int) -> float:
    env = AgileEyeBatchEnv(num_envs=episodes, autoreset=False, seed=0)
    sums = [evaluate(make(env), env, seed=s).rmse_sum for s in seeds]
    return float(np.mean(sums))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1], help="training seeds (never 2024)")
    p.add_argument("--episodes", type=int, default=8, help="episodes per seed")
    p.add_argument("--out", type=Path, default=Path("results/model_based"), help="output folder")
    a = p.parse_args()
    if 2024 in a.seeds:
        p.error("--seeds: 2024 is the evaluation seed; tune on training seeds only")
    a.out.mkdir(parents=True, exist_ok=True)
    lines = ["# Gains of the model-based controllers, tuned on training seeds", "",
             f"Seeds {a.seeds}, {a.episodes} episodes each (evaluation seed 2024 not used); "
             "score: RMSE sum (rad), mean over the episodes.", ""]

    rows = []
    t0 = time.perf_counter()
    for kp, kd in itertools.product(PD_GRID["kp"], PD_GRID["kd"]):
        s = score(lambda env: PDGravity(env, kp=kp, kd=kd), a.seeds, a.episodes)
        rows.append({"kp": kp, "kd": kd, "rmse_sum": s})
        print(f"pd-gravity kp={kp:g} kd={kd:g}: {s:.5f}  ({time.perf_counter() - t0:.0f} s)", flush=True)
    best_pd = min(rows, key=lambda r: r["rmse_sum"])
    write_csv(a.out / "tuning_pd_gravity.csv", rows)
    lines.append(f"- **PD + gravity**: kp in {PD_GRID['kp']}, kd in {PD_GRID['kd']}: best kp = "
                 f"{best_pd['kp']:g}, kd = {best_pd['kd']:g}, RMSE sum {best_pd['rmse_sum']:.5f}")

    rows = []
    for w, zeta, window in itertools.product(CT_GRID["w"], CT_GRID["zeta"], CT_GRID["window"]):
        kp, kd = w * w, 2.0 * zeta * w
        s = score(lambda env: ComputedTorque(env, kp=kp, kd=kd, window=window), a.seeds, a.episodes)
        rows.append({"kp": kp, "kd": kd, "window": window, "w": w, "zeta": zeta, "rmse_sum": s})
        print(f"computed-torque kp={kp:g} kd={kd:g} window={window}: {s:.5f}  "
              f"({time.perf_counter() - t0:.0f} s)", flush=True)
    best_ct = min(rows, key=lambda r: r["rmse_sum"])
    write_csv(a.out / "tuning_computed_torque.csv", rows)
    lines.append(f"- **computed torque**: w in {CT_GRID['w']} rad/s, zeta in {CT_GRID['zeta']}, window in "
                 f"{CT_GRID['window']}: best kp = {best_ct['kp']:g}, kd = {best_ct['kd']:g}, window = "
                 f"{best_ct['window']}, RMSE sum {best_ct['rmse_sum']:.5f}")
    lines += ["", f"Command: `python scripts/tune_controllers.py --seeds {' '.join(map(str, a.seeds))} "
              f"--episodes {a.episodes}` ({time.perf_counter() - t0:.0f} s)."]
    (a.out / "tuning.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


def write_csv(path: Path, rows: list[dict]) -> None:
    tmp = path.with_suffix(".tmp")
    with tmp.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    tmp.replace(path)


if __name__ == "__main__":
    main()
