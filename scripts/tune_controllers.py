"""Tunes the model-based controllers' gains by grid search on training seeds.

The evaluation seed (2024, ``masac evaluate``'s default) is never used here: every candidate is
scored by its RMSE sum (the paper's metric, :func:`masac.evaluation.evaluate`) averaged over the
episodes of the *training* seeds ``--seeds`` (default 0 and 1, 8 episodes each, the standard
scenario with the moving bed), and the best candidate becomes the controller's default.

Search ranges (every combination is tried):

- PD + gravity: ``kp`` in 4..40 N m/rad, ``kd`` in 0.04..0.4 N m s/rad (three grids: a coarse
  one, ``--pd-grid coarse``, one around its best corner, ``fine``, the default, and one around
  that one's best, ``finest``);
- computed torque: natural frequency ``w = sqrt(kp)`` in 40..60 rad/s, damping ratio
  ``zeta = kd / (2 w)`` in 0.7..1, reference-filter window 10..30 samples.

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

PD_GRIDS = {
    "coarse": {"kp": [4.0, 6.0, 8.0, 10.0, 14.0, 20.0, 28.0], "kd": [0.04, 0.06, 0.08, 0.1, 0.14, 0.2]},
    "fine": {"kp": [14.0, 20.0, 28.0, 40.0], "kd": [0.14, 0.2, 0.28, 0.4]},
    "finest": {"kp": [16.0, 18.0, 20.0, 22.0, 24.0], "kd": [0.16, 0.18, 0.2, 0.22]},
}
CT_GRID = {"w": [40.0, 50.0, 60.0], "zeta": [0.7, 1.0], "window": [10, 15, 20, 30]}


def score(make, seeds: list[int], episodes: int) -> float:
    env = AgileEyeBatchEnv(num_envs=episodes, autoreset=False, seed=0)
    sums = [evaluate(make(env), env, seed=s).rmse_sum for s in seeds]
    return float(np.mean(sums))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1], help="training seeds (never 2024)")
    p.add_argument("--episodes", type=int, default=8, help="episodes per seed")
    p.add_argument("--out", type=Path, default=Path("results/model_based"), help="output folder")
    p.add_argument(
        "--controllers",
        nargs="+",
        default=["pd-gravity", "computed-torque"],
        choices=["pd-gravity", "computed-torque"],
        help="which controllers to tune",
    )
    p.add_argument("--pd-grid", default="fine", choices=sorted(PD_GRIDS), help="the PD + gravity grid")
    a = p.parse_args()
    if 2024 in a.seeds:
        p.error("--seeds: 2024 is the evaluation seed; tune on training seeds only")
    a.out.mkdir(parents=True, exist_ok=True)

    t0 = time.perf_counter()
    if "pd-gravity" in a.controllers:
        tune_pd(a, PD_GRIDS[a.pd_grid], t0)
    if "computed-torque" in a.controllers:
        tune_ct(a, t0)
    summarize(a.out)


def tune_pd(a, grid, t0) -> None:
    rows = []
    for kp, kd in itertools.product(grid["kp"], grid["kd"]):
        s = score(lambda env: PDGravity(env, kp=kp, kd=kd), a.seeds, a.episodes)
        rows.append({"kp": kp, "kd": kd, "rmse_sum": s})
        print(f"pd-gravity kp={kp:g} kd={kd:g}: {s:.5f}  ({time.perf_counter() - t0:.0f} s)", flush=True)
    write_csv(a.out / f"tuning_pd_gravity_{a.pd_grid}.csv", rows, a)


def tune_ct(a, t0) -> None:
    rows = []
    for w, zeta, window in itertools.product(CT_GRID["w"], CT_GRID["zeta"], CT_GRID["window"]):
        kp, kd = w * w, 2.0 * zeta * w
        s = score(lambda env: ComputedTorque(env, kp=kp, kd=kd, window=window), a.seeds, a.episodes)
        rows.append({"kp": kp, "kd": kd, "window": window, "w": w, "zeta": zeta, "rmse_sum": s})
        print(
            f"computed-torque kp={kp:g} kd={kd:g} window={window}: {s:.5f}  "
            f"({time.perf_counter() - t0:.0f} s)",
            flush=True,
        )
    write_csv(a.out / "tuning_computed_torque.csv", rows, a)


def write_csv(path: Path, rows: list[dict], a) -> None:
    """Writes the candidates, with the seeds and episodes they were scored on, atomically."""
    tmp = path.with_suffix(".tmp")
    with tmp.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=[*rows[0], "seeds", "episodes"])
        w.writeheader()
        w.writerows([{**r, "seeds": " ".join(map(str, a.seeds)), "episodes": a.episodes} for r in rows])
    tmp.replace(path)


def summarize(out: Path) -> None:
    """``tuning.md``: the best candidate of every grid searched so far."""
    lines = [
        "# Gains of the model-based controllers, tuned on training seeds",
        "",
        "Score: RMSE sum (rad), mean over the episodes of the training seeds (the evaluation "
        "seed 2024 is never used). Made by `python scripts/tune_controllers.py`.",
        "",
        "| grid | candidates | seeds x episodes | best | RMSE sum |",
        "|---|---:|---|---|---:|",
    ]
    for path in sorted(out.glob("tuning_*.csv")):
        with path.open() as f:
            rows = list(csv.DictReader(f))
        best = min(rows, key=lambda r: float(r["rmse_sum"]))
        gains = ", ".join(f"{k} = {float(best[k]):g}" for k in ("kp", "kd", "window") if k in best)
        lines.append(
            f"| {path.stem.removeprefix('tuning_')} | {len(rows)} | {best['seeds']} x "
            f"{best['episodes']} | {gains} | {float(best['rmse_sum']):.5f} |"
        )
    (out / "tuning.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
