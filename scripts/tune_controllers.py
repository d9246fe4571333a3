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
  ``zeta = kd / (2 w)`` in 0.7..1, reference-filter window 10..30 samples;
- computed torque on the whole preview (``computed-torque-preview``: an env with a preview of
  10, the filter reading all of it): ``w`` in 50..120 rad/s, ``zeta`` in 0.7..1, window 20..40
  (a first grid, ``w`` 40..90 and window 15..40, found its best at ``w`` 90, on its edge);
- the torque PID on the whole preview (``pid-torque-preview``, no model: the error against the
  same filter's fit at ``t_k``, the derivative on its velocity minus the measured speed):
  ``kp`` in 10..20 N m/rad, ``ki`` in 700..2000 N m/(rad s), ``kd`` in 0.2..0.22 N m s/rad
  (the 10 ms period's limit is near 0.25, where the loop starts to ring), window 25..35 (a first
  grid, ``kp`` 15..30, ``ki`` 500..1400, ``kd`` 0.18..0.22 and window 20..40, found its best at
  ``kp`` 15 and ``ki`` 1400, on its edge, and window 30); the integral bounded so that its term
  stays within the torque limit (anti-windup).
- the same without its integral (``pd-torque-preview``, the base of the model-free residual
  recipe): ``kp`` in 30..80 N m/rad, ``kd`` in 0.2..0.22, window 30.

Tuned for model error (the ``-robust`` controllers, ``masac.controllers.robust_gains``): the
same controllers' gains for the robots the learned ``robust`` recipe trains on, a new perturbed
robot each episode drawn from ``--randomize`` (default ``default``: payload, masses, friction,
torque constant, 0-1 periods of actuation delay, sensor noise; the learner's
``randomize="default"``), on the same training seeds. Objective: the mean over those episodes
of each episode's RMSE sum plus ``--fall-penalty`` (default 1 rad) if the robot fell (reached
its position limit before the episode's end), so that no gain that makes some drawn robot fall
can win on a low RMSE before the fall. Search ranges:

- ``pd-gravity-robust``: ``kp`` in 1.5..4, ``kd`` in 0.03..0.08;
- ``computed-torque-robust``: ``w`` in 35..60 rad/s, ``zeta`` in 0.4..1, window 20;
- ``pid-torque-robust`` (the torque PID, integral limit 0.05 as its default): ``kp`` in
  1.5..2.5, ``ki`` in 10..80, ``kd`` in 0.04..0.08 (a first grid, ``kp`` 2..4 and ``ki`` 0..20,
  found its best at ``kp`` 2 and ``ki`` 20, on its edge).

Writes one CSV per controller and ``tuning.md`` to ``--out`` (default
``results/model_based``)::

    python scripts/tune_controllers.py               # ~15 min on a 2-core laptop
    python scripts/tune_controllers.py --seeds 0 1 2 \
        --controllers pd-gravity-robust computed-torque-robust pid-torque-robust
"""

from __future__ import annotations

import argparse
import csv
import itertools
import time
from pathlib import Path

import numpy as np
from masac.agents.pid import PREVIEW_PID_GAINS
from masac.controllers import PREVIEW_CT_SAMPLES, ComputedTorque, PDGravity, TorquePID
from masac.envs import AgileEyeBatchEnv
from masac.evaluation import evaluate
from masac.files import write_text_atomic

PD_GRIDS = {
    "coarse": {"kp": [4.0, 6.0, 8.0, 10.0, 14.0, 20.0, 28.0], "kd": [0.04, 0.06, 0.08, 0.1, 0.14, 0.2]},
    "fine": {"kp": [14.0, 20.0, 28.0, 40.0], "kd": [0.14, 0.2, 0.28, 0.4]},
    "finest": {"kp": [16.0, 18.0, 20.0, 22.0, 24.0], "kd": [0.16, 0.18, 0.2, 0.22]},
}
CT_GRID = {"w": [40.0, 50.0, 60.0], "zeta": [0.7, 1.0], "window": [10, 15, 20, 30]}
#: computed torque reading a preview of PREVIEW_CT_SAMPLES samples (``computed-torque-preview``)
CT_PREVIEW_GRID = {
    "w": [50.0, 60.0, 70.0, 80.0, 90.0, 100.0, 110.0, 120.0],
    "zeta": [0.7, 1.0],
    "window": [20, 25, 30, 40],
}
#: the torque PID reading a preview of PREVIEW_CT_SAMPLES samples (``pid-torque-preview``)
PID_PREVIEW_GRID = {
    "kp": [10.0, 15.0, 20.0],
    "ki": [700.0, 1000.0, 1400.0, 2000.0],
    "kd": [0.2, 0.22],
    "window": [25, 30, 35],
}
#: the PD on the same preview (``pd-torque-preview``: the torque PID with ki = 0)
PD_PREVIEW_GRID = {"kp": [30.0, 40.0, 60.0, 80.0], "ki": [0.0], "kd": [0.2, 0.22], "window": [30]}
#: the grids tuned for model error, and how a candidate's values become the controller's gains
ROBUST_GRIDS = {
    "pd-gravity-robust": {"kp": [1.5, 2.0, 2.5, 3.0, 3.5, 4.0], "kd": [0.03, 0.04, 0.05, 0.06, 0.08]},
    "computed-torque-robust": {
        "w": [35.0, 40.0, 45.0, 50.0, 55.0, 60.0],
        "zeta": [0.4, 0.5, 0.6, 0.7, 0.85, 1.0],
        "window": [20],
    },
    "pid-torque-robust": {"kp": [1.5, 2.0, 2.5], "ki": [10.0, 20.0, 40.0, 80.0], "kd": [0.04, 0.06, 0.08]},
}
ROBUST_MAKERS = {
    "pd-gravity-robust": lambda env, c: PDGravity(env, kp=c["kp"], kd=c["kd"]),
    "computed-torque-robust": lambda env, c: ComputedTorque(
        env, kp=c["w"] ** 2, kd=2.0 * c["zeta"] * c["w"], window=int(c["window"])
    ),
    "pid-torque-robust": lambda env, c: TorquePID(env, kp=c["kp"], ki=c["ki"], kd=c["kd"]),
}


def score(make, seeds: list[int], episodes: int, **env_kwargs) -> float:
    env = AgileEyeBatchEnv(num_envs=episodes, autoreset=False, seed=0, **env_kwargs)
    sums = [evaluate(make(env), env, seed=s).rmse_sum for s in seeds]
    return float(np.mean(sums))


def score_robust(
    make, seeds: list[int], episodes: int, randomize, fall_penalty: float
) -> tuple[float, float, int]:
    """``(objective, mean RMSE sum, episodes fallen)`` over the episodes of ``seeds`` on robots
    drawn from ``randomize``: the objective is the mean of each episode's RMSE sum plus
    ``fall_penalty`` if it fell."""
    sums, fell = [], []
    for s in seeds:
        env = AgileEyeBatchEnv(num_envs=episodes, autoreset=False, seed=0, randomize=randomize)
        r = evaluate(make(env), env, seed=s)
        sums.append(r.rmse.sum(axis=1))
        fell.append(~r.completed)
    sums, fell = np.concatenate(sums), np.concatenate(fell)
    return float(np.mean(sums + fall_penalty * fell)), float(sums.mean()), int(fell.sum())


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1], help="training seeds (never 2024)")
    p.add_argument("--episodes", type=int, default=8, help="episodes per seed")
    p.add_argument("--out", type=Path, default=Path("results/model_based"), help="output folder")
    p.add_argument(
        "--controllers",
        nargs="+",
        default=["pd-gravity", "computed-torque"],
        choices=[
            "pd-gravity",
            "computed-torque",
            "computed-torque-preview",
            "pid-torque-preview",
            "pd-torque-preview",
            *ROBUST_GRIDS,
        ],
        help="which controllers to tune (the -robust ones for --randomize)",
    )
    p.add_argument("--pd-grid", default="fine", choices=sorted(PD_GRIDS), help="the PD + gravity grid")
    p.add_argument(
        "--randomize",
        default="default",
        help="the robots the -robust controllers are tuned for (the envs' randomize=; default: "
        "'default', what the learned robust recipe trains on)",
    )
    p.add_argument(
        "--fall-penalty",
        type=float,
        default=1.0,
        help="rad added to a -robust candidate's episode that falls (default 1)",
    )
    a = p.parse_args()
    if 2024 in a.seeds:
        p.error("--seeds: 2024 is the evaluation seed; tune on training seeds only")
    a.out.mkdir(parents=True, exist_ok=True)

    t0 = time.perf_counter()
    if "pd-gravity" in a.controllers:
        tune_pd(a, PD_GRIDS[a.pd_grid], t0)
    if "computed-torque" in a.controllers:
        tune_ct(a, t0)
    if "computed-torque-preview" in a.controllers:
        tune_ct(a, t0, preview=PREVIEW_CT_SAMPLES)
    if "pid-torque-preview" in a.controllers:
        tune_pid_preview(a, t0, "pid-torque-preview", PID_PREVIEW_GRID)
    if "pd-torque-preview" in a.controllers:
        tune_pid_preview(a, t0, "pd-torque-preview", PD_PREVIEW_GRID)
    for name in ROBUST_GRIDS:
        if name in a.controllers:
            tune_robust(a, name, t0)
    summarize(a.out)


def tune_pd(a, grid, t0) -> None:
    rows = []
    for kp, kd in itertools.product(grid["kp"], grid["kd"]):
        s = score(lambda env: PDGravity(env, kp=kp, kd=kd), a.seeds, a.episodes)
        rows.append({"kp": kp, "kd": kd, "rmse_sum": s})
        print(f"pd-gravity kp={kp:g} kd={kd:g}: {s:.5f}  ({time.perf_counter() - t0:.0f} s)", flush=True)
    write_csv(a.out / f"tuning_pd_gravity_{a.pd_grid}.csv", rows, a)


def tune_ct(a, t0, preview: int = 2) -> None:
    """Computed torque's grid; with ``preview`` > 2 on an env showing that many samples ahead,
    the filter reading all of them (``computed-torque-preview``)."""
    rows, grid = [], CT_GRID if preview == 2 else CT_PREVIEW_GRID
    for w, zeta, window in itertools.product(grid["w"], grid["zeta"], grid["window"]):
        kp, kd = w * w, 2.0 * zeta * w
        s = score(
            lambda env: ComputedTorque(env, kp=kp, kd=kd, window=window, preview=preview),
            a.seeds,
            a.episodes,
            preview=preview,
        )
        rows.append({"kp": kp, "kd": kd, "window": window, "w": w, "zeta": zeta, "rmse_sum": s})
        print(
            f"computed-torque kp={kp:g} kd={kd:g} window={window} preview={preview}: {s:.5f}  "
            f"({time.perf_counter() - t0:.0f} s)",
            flush=True,
        )
    name = "tuning_computed_torque.csv" if preview == 2 else "tuning_computed_torque_preview.csv"
    write_csv(a.out / name, rows, a)


def tune_pid_preview(a, t0, name: str, grid: dict) -> None:
    """The torque PID's ``grid`` on an env showing PREVIEW_CT_SAMPLES samples ahead, its filter
    reading all of them (``name``: ``pid-torque-preview``, or ``pd-torque-preview`` with ki =
    0)."""
    rows, preview = [], PREVIEW_PID_GAINS["preview"]
    for kp, ki, kd, window in itertools.product(*grid.values()):
        s = score(  # integral_limit None: the integral term within the torque limit (anti-windup)
            lambda env: TorquePID(
                env, kp=kp, ki=ki, kd=kd, window=window, preview=preview, integral_limit=None
            ),
            a.seeds,
            a.episodes,
            preview=PREVIEW_CT_SAMPLES,
        )
        rows.append({"kp": kp, "ki": ki, "kd": kd, "window": window, "rmse_sum": s})
        print(
            f"{name} kp={kp:g} ki={ki:g} kd={kd:g} window={window}: {s:.5f}  "
            f"({time.perf_counter() - t0:.0f} s)",
            flush=True,
        )
    write_csv(a.out / f"tuning_{name.replace('-', '_')}.csv", rows, a)


def tune_robust(a, name: str, t0) -> None:
    """Every candidate of ``ROBUST_GRIDS[name]`` on robots drawn from ``--randomize``."""
    grid, rows = ROBUST_GRIDS[name], []
    for values in itertools.product(*grid.values()):
        c = dict(zip(grid, values, strict=True))
        objective, rmse, fell = score_robust(
            lambda env, c=c: ROBUST_MAKERS[name](env, c), a.seeds, a.episodes, a.randomize, a.fall_penalty
        )
        rows.append({**c, "objective": objective, "rmse_sum": rmse, "fell": fell})
        print(
            f"{name} {' '.join(f'{k}={v:g}' for k, v in c.items())}: {objective:.5f} "
            f"(RMSE {rmse:.5f}, {fell} fell)  ({time.perf_counter() - t0:.0f} s)",
            flush=True,
        )
    extra = {"randomize": a.randomize, "fall_penalty": a.fall_penalty}
    write_csv(a.out / f"tuning_{name.replace('-', '_')}.csv", [{**r, **extra} for r in rows], a)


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
        "# Gains of the baselines, tuned on training seeds",
        "",
        "Score: RMSE sum (rad), mean over the episodes of the training seeds (the evaluation "
        "seed 2024 is never used). Made by `python scripts/tune_controllers.py`.",
        "",
        "| grid | candidates | seeds x episodes | best | RMSE sum |",
        "|---|---:|---|---|---:|",
    ]
    robust = sorted(out.glob("tuning_*_robust.csv"))
    for path in sorted(set(out.glob("tuning_*.csv")) - set(robust)):
        with path.open() as f:
            rows = list(csv.DictReader(f))
        best = min(rows, key=lambda r: float(r["rmse_sum"]))
        gains = ", ".join(f"{k} = {float(best[k]):g}" for k in ("kp", "ki", "kd", "window") if k in best)
        lines.append(
            f"| {path.stem.removeprefix('tuning_')} | {len(rows)} | {best['seeds']} x "
            f"{best['episodes']} | {gains} | {float(best['rmse_sum']):.5f} |"
        )
    if robust:
        lines += [
            "",
            "## Tuned for model error (the `-robust` controllers)",
            "",
            "Robots drawn from `randomize=` (a new perturbed robot each episode, actuation delay "
            "included), on the same training seeds. Objective: the mean over the episodes of each "
            "one's RMSE sum plus the fall penalty (rad) if it fell. Made by `python "
            "scripts/tune_controllers.py --seeds 0 1 2 --controllers pd-gravity-robust "
            "computed-torque-robust pid-torque-robust`; search ranges in the script's docstring.",
            "",
            "| controller | candidates | randomize | seeds x episodes | fall penalty | best | "
            "objective | RMSE sum | episodes fallen |",
            "|---|---:|---|---|---:|---|---:|---:|---:|",
        ]
    for path in robust:
        with path.open() as f:
            rows = list(csv.DictReader(f))
        best = min(rows, key=lambda r: float(r["objective"]))
        keys = [
            k
            for k in rows[0]
            if k not in ("objective", "rmse_sum", "fell", "randomize", "fall_penalty", "seeds", "episodes")
        ]
        gains = ", ".join(f"{k} = {float(best[k]):g}" for k in keys)
        episodes = len(best["seeds"].split()) * int(best["episodes"])
        lines.append(
            f"| {path.stem.removeprefix('tuning_').replace('_', '-')} | {len(rows)} | "
            f"{best['randomize']} | {best['seeds']} x {best['episodes']} | {float(best['fall_penalty']):g} | "
            f"{gains} | {float(best['objective']):.5f} | {float(best['rmse_sum']):.5f} | "
            f"{best['fell']}/{episodes} |"
        )
    write_text_atomic(out / "tuning.md", "\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
