"""The Delta's model-based baselines: gains tuned on training seeds, then the results table.

Four joint-space controllers of :mod:`masac.robots.controllers` (velocity PID, torque PID,
PD + gravity compensation, computed torque with the nominal model), and the velocity PID and
computed torque again with their reference fits reading the 10 samples ahead the learned
recipes are shown (``preview 10``), each tuned by a grid search and then evaluated on episodes
it never saw:

1. **Tuning.** Every candidate of the controller's grid (``GRIDS`` below; every combination is
   tried) runs the random-reference task on the *training* seeds ``--train-seeds`` (default 0
   and 1, ``--train-episodes`` 4 episodes each of ``--train-steps`` 500 control steps, 5 s), on
   the nominal robot; the score is the mean RMSE sum over the motors against the noise-free
   reference (rad), a candidate with a failed episode ranking after every one without. The
   evaluation seed is refused as a training seed.
2. **Evaluation.** The best candidate runs ``--episodes`` 8 episodes of the robot file's 20 s
   (2000 control steps) on ``--eval-seed`` 2024, the random-reference task, nominal and under the
   presets ``--presets`` (payload: 1 kg picked at the platform; mismatch: links +25 %, platform
   -20 %, friction x3, motors -10 %; all: those with one period of actuation delay and encoder
   noise). The controllers keep the nominal model throughout.
3. **The Adept cycle** (25/305/25 mm), ``--adept-episodes`` 4 episodes of ``--adept-cycles`` 4
   cycles each, at the robot file's cycle time (0.5 s) nominal and with the 1 kg payload, and the
   fastest cycle time of ``--cycle-times`` at which the controller tracks the cycle within
   ``--bound-mm`` 2 mm platform RMSE (mean over the episodes, none failing), on the nominal
   robot: a robot file identical to the Delta's but for ``trajectories.adept_cycle_time``.

Every controller reads the motor references with their IK noise (0.002 rad), as a real
controller is shown them; the score is against the noise-free reference.

Writes ``baselines.md``, ``baselines.csv`` (one row per controller and scenario),
``tuning.csv`` (every candidate) and ``baselines.png`` to ``--out`` (``results/delta``)::

    nohup .venv/bin/python scripts/delta_baselines.py > /tmp/delta_baselines.log 2>&1 &
"""

from __future__ import annotations

import argparse
import itertools
import shlex
import sys
import tempfile
import time
import tomllib
from pathlib import Path

import numpy as np
from masac.files import write_csv_atomic, write_text_atomic
from masac.plots import save_figure, subplots
from masac.robots import robot_file_text
from masac.robots.controllers import ComputedTorque, PDGravity, TorquePID, VelocityPID, run_episodes

ROBOT = "delta"

#: The grids searched. Torque gains in N m/rad and N m s/rad; computed torque's as natural
#: frequency ``w`` (rad/s) and damping ratio ``zeta`` (kp = w^2, kd = 2 zeta w); the integral
#: gains as ``ki = kp / ti`` with the integral time ``ti`` (s); ``window``: reference samples
#: fitted for the feedforward (3 = plain finite differences).
GRIDS = {
    "velocity PID": {"kp": [10.0, 20.0, 40.0, 80.0, 160.0], "ti": [0.1, 0.5], "feedforward": [True, False]},
    "torque PID": {"kp": [4000.0, 8000.0, 16000.0, 32000.0], "kd": [40.0, 80.0, 160.0], "ti": [0.125, 0.5]},
    "PD + gravity": {"kp": [2000.0, 4000.0, 8000.0, 16000.0, 32000.0], "kd": [20.0, 40.0, 80.0, 160.0]},
    "computed torque": {"w": [20.0, 30.0, 45.0, 60.0, 90.0], "zeta": [0.7, 1.0], "window": [3, 10, 20]},
    # The same two, their fits reading the 10 samples ahead the learned recipes are shown.
    "velocity PID, preview 10": {"kp": [10.0, 20.0, 40.0], "ti": [0.1, 0.5], "window": [10, 20, 30]},
    "computed torque, preview 10": {
        "w": [45.0, 60.0, 75.0, 90.0, 105.0],
        "zeta": [0.7, 1.0],
        "window": [20, 30, 40],
    },
}

#: The newest reference sample the ``preview 10`` controllers' fits read (``t_{k+10}``).
PREVIEW_SAMPLES = 10


def build(name: str, p: dict, planned_path: bool = False):
    """The controller ``name`` with the grid point ``p``. ``planned_path``: shown the noise-free
    motor references of a planned path, its feedforward from plain finite differences
    (``window`` 3) since there is no noise to average away."""
    view = {"clean_reference": True} if planned_path else {}
    # A planned path's setpoints need no filter: the preview controllers run them as the others.
    ahead = {} if planned_path or "preview" not in name else {"preview": PREVIEW_SAMPLES}
    if name.startswith("velocity PID"):
        fd = {"window": 3} if planned_path else {"window": p["window"]} if "window" in p else {}
        feedforward = p.get("feedforward", True)
        return VelocityPID(kp=p["kp"], ki=p["kp"] / p["ti"], feedforward=feedforward, **fd, **view, **ahead)
    if name == "torque PID":
        return TorquePID(kp=p["kp"], ki=p["kp"] / p["ti"], kd=p["kd"], **view)
    if name == "PD + gravity":
        return PDGravity(kp=p["kp"], kd=p["kd"], **view)
    window = 3 if planned_path else p["window"]
    return ComputedTorque(kp=p["w"] ** 2, kd=2.0 * p["zeta"] * p["w"], window=window, **view, **ahead)


def tune(name: str, a, log) -> tuple[dict, list[dict]]:
    grid = GRIDS[name]
    rows = []
    for values in itertools.product(*grid.values()):
        p = dict(zip(grid, values, strict=True))
        ctrl = build(name, p)
        res = [run_episodes(ROBOT, ctrl, a.train_episodes, s, steps=a.train_steps) for s in a.train_seeds]
        rows.append(
            {
                "controller": name,
                **{k: p[k] for k in grid},
                "gains": ctrl.name,
                "rmse_sum": float(np.mean([r.mean_rmse_sum for r in res])),
                "pose_rmse_mm": float(np.mean([r.pose_rmse_mm.mean() for r in res])),
                "failed": int(sum(r.failed.sum() for r in res)),
                "train_seeds": " ".join(map(str, a.train_seeds)),
                "episodes_per_seed": a.train_episodes,
                "steps": a.train_steps,
            }
        )
        log(f"tune {ctrl.name}: {rows[-1]['rmse_sum']:.5f} rad, {rows[-1]['failed']} failed")
    best = min(rows, key=lambda r: (r["failed"], r["rmse_sum"]))
    return {k: best[k] for k in grid}, rows


def robot_file_with_cycle(cycle_time: float, folder: Path) -> Path:
    """The Delta's robot file with the Adept cycle at ``cycle_time`` s."""
    text = robot_file_text(ROBOT)
    key = "adept_cycle_time = "
    line = next(ln for ln in text.splitlines() if ln.startswith(key))
    path = folder / f"delta_adept_{cycle_time:g}.toml"
    path.write_text(text.replace(line, f"{key}{cycle_time!r}"))
    assert tomllib.loads(path.read_text())["trajectories"]["adept_cycle_time"] == cycle_time
    return path


def cycle_time_of_file() -> float:
    return float(tomllib.loads(robot_file_text(ROBOT))["trajectories"]["adept_cycle_time"])


def cpu_line() -> str:
    """This machine's CPU (:func:`masac.machine.cpu_info`) and its CPU count."""
    import os

    from masac.machine import cpu_info

    return f"{cpu_info().label()}, {os.cpu_count()} logical CPUs"


def fmt(r: dict) -> str:
    """A table cell: the RMSE sum (rad) and the platform's RMSE (mm), or 'falls'."""
    cell = f"{r['rmse_sum']:.4f} / {r['pose_rmse_mm']:.2f} mm"
    if r["failed"]:
        cell = f"falls {r['failed']}/{r['episodes']} ({cell})"
    return cell


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--train-seeds", type=int, nargs="+", default=[0, 1])
    p.add_argument("--train-episodes", type=int, default=4)
    p.add_argument("--train-steps", type=int, default=500)
    p.add_argument("--eval-seed", type=int, default=2024)
    p.add_argument("--episodes", type=int, default=8)
    p.add_argument("--steps", type=int, default=None, help="evaluation steps (default: the robot file's)")
    p.add_argument("--presets", nargs="+", default=["nominal", "payload", "mismatch", "all"])
    p.add_argument("--adept-episodes", type=int, default=4)
    p.add_argument("--adept-cycles", type=int, default=4)
    p.add_argument(
        "--cycle-times",
        type=float,
        nargs="+",
        default=[0.3, 0.35, 0.4, 0.45, 0.5, 0.6, 0.8, 1.0, 1.5, 2.0, 3.0],
    )
    p.add_argument("--bound-mm", type=float, default=2.0)
    p.add_argument("--controllers", nargs="+", default=list(GRIDS), choices=list(GRIDS))
    p.add_argument("--out", type=Path, default=Path("results/delta"))
    a = p.parse_args()
    if a.eval_seed in a.train_seeds:
        p.error(f"--train-seeds: {a.eval_seed} is the evaluation seed; tune on other seeds")
    for name in ("train_episodes", "train_steps", "episodes", "adept_episodes", "adept_cycles"):
        if getattr(a, name) < 1:
            p.error(f"--{name.replace('_', '-')}: expected an int >= 1")
    if a.steps is not None and a.steps < 1:
        p.error("--steps: expected an int >= 1")
    if a.bound_mm <= 0 or any(t <= 0 for t in a.cycle_times):
        p.error("--bound-mm, --cycle-times: expected positive numbers")

    t0 = time.perf_counter()

    def log(msg: str) -> None:
        print(f"[{time.perf_counter() - t0:6.0f} s] {msg}", flush=True)

    tuning_rows, rows, best = [], [], {}
    for name in a.controllers:
        best[name], cand = tune(name, a, log)
        tuning_rows += cand
    write_csv_atomic(a.out / "tuning.csv", tuning_rows)

    dt_ctrl = 0.01
    file_cycle = cycle_time_of_file()
    with tempfile.TemporaryDirectory() as tmp:
        for name in a.controllers:
            ctrl = build(name, best[name])
            for preset in a.presets:
                r = run_episodes(ROBOT, ctrl, a.episodes, a.eval_seed, perturb=preset, steps=a.steps)
                rows.append(row(name, ctrl, f"random, {preset}", r, a.eval_seed))
                log(f"{ctrl.name} {preset}: {fmt(rows[-1])}")
            adept_steps = int(round(a.adept_cycles * file_cycle / dt_ctrl))
            planned = build(name, best[name], planned_path=True)
            for view, c, preset in (
                ("IK noise", ctrl, "nominal"),
                ("planned", planned, "nominal"),
                ("planned", planned, "payload"),
            ):
                r = run_episodes(
                    ROBOT,
                    c,
                    a.adept_episodes,
                    a.eval_seed,
                    reference="adept",
                    perturb=preset,
                    steps=adept_steps,
                )
                rows.append(row(name, c, f"adept {file_cycle:g} s, {view}, {preset}", r, a.eval_seed))
                log(f"{c.name} adept {view} {preset}: {fmt(rows[-1])}")
            for T in sorted(a.cycle_times):
                path = robot_file_with_cycle(T, Path(tmp))
                steps = int(round(a.adept_cycles * T / dt_ctrl))
                r = run_episodes(path, planned, a.adept_episodes, a.eval_seed, reference="adept", steps=steps)
                rows.append(
                    row(name, planned, f"adept sweep {T:g} s, planned, nominal", r, a.eval_seed, cycle_time=T)
                )
                log(f"{planned.name} adept at {T:g} s: {fmt(rows[-1])}")
    write_csv_atomic(a.out / "baselines.csv", rows)
    elapsed = time.perf_counter() - t0
    write_text_atomic(a.out / "baselines.md", report(a, rows, tuning_rows, best, file_cycle, elapsed))
    plot(a, rows)
    log(f"done: {a.out}/baselines.md")


def row(name, ctrl, scenario, r, seed, cycle_time=None) -> dict:
    return {
        "controller": name,
        "gains": ctrl.name,
        "scenario": scenario,
        "cycle_time": "" if cycle_time is None else cycle_time,
        "rmse_sum": r.mean_rmse_sum,
        "rmse_sum_std": float(r.rmse_sum.std()),
        "pose_rmse_mm": float(r.pose_rmse_mm.mean()),
        "pose_rmse_mm_max": float(r.pose_rmse_mm.max()),
        "failed": int(r.failed.sum()),
        "failure_reasons": "; ".join(sorted({s for s in r.failure_reasons if s})),
        "episodes": len(r.rmse_sum),
        "seed": seed,
        "steps": r.steps,
    }


def fastest_cycle(rows, name, bound_mm) -> str:
    ok = [
        r["cycle_time"]
        for r in rows
        if r["controller"] == name
        and r["cycle_time"] != ""
        and not r["failed"]
        and r["pose_rmse_mm"] <= bound_mm
    ]
    return f"{min(ok):g} s" if ok else "none tried"


def report(a, rows, tuning_rows, best, file_cycle, elapsed) -> str:
    cmd = "python scripts/delta_baselines.py" + ("" if len(sys.argv) == 1 else " " + shlex.join(sys.argv[1:]))
    cell = {(r["controller"], r["scenario"]): r for r in rows}
    lines = [
        "# The Delta's model-based baselines",
        "",
        f"Made by `{cmd}` in {elapsed / 60:.1f} min on {cpu_line()} (shared with other jobs).",
        "",
        f"Robot: the CIIRC Autonox24 Delta (`crates/delta_sim/delta.toml`, `docs/robots/delta.md`). "
        f"Each cell: the RMSE sum over the three motors against the noise-free reference (rad) / the "
        f"platform's position RMSE (mm), means over {a.episodes} episodes of "
        f"{'20 s' if a.steps is None else f'{a.steps} steps'} on seed {a.eval_seed}; "
        "the controllers are shown the motor references with their IK noise (0.002 rad) and keep "
        'the nominal model under every preset. "falls k/n": k episodes failed (the figure is '
        "their RMSE until then).",
        "",
        "| controller | gains (tuned) | " + " | ".join(a.presets) + " |",
        "|---|---|" + "---:|" * len(a.presets),
    ]
    for name in a.controllers:
        g = cell[(name, f"random, {a.presets[0]}")]["gains"]
        lines.append(
            f"| {name} | `{g}` | " + " | ".join(fmt(cell[(name, f"random, {p}")]) for p in a.presets) + " |"
        )
    lines += [
        "",
        "## The Adept cycle (25/305/25 mm)",
        "",
        f"{a.adept_episodes} episodes of {a.adept_cycles} cycles on seed {a.eval_seed} (RMSE sum / "
        "platform RMSE, from the start of the first cycle). *IK noise*: the controllers as tuned, "
        "shown the cycle's motor references with the task's IK noise. *Planned path*: shown the "
        "noise-free motor references, as a pick-and-place controller computes its setpoints from "
        "the planned path, the same gains with the feedforward from plain finite differences "
        "(window 3). The fastest cycle time is the shortest of "
        f"{', '.join(f'{t:g}' for t in sorted(a.cycle_times))} s at which the platform's RMSE "
        f"(mean over the episodes) is within {a.bound_mm:g} mm with no episode failing (planned "
        "path, nominal robot).",
        "",
        f"| controller | {file_cycle:g} s, IK noise | {file_cycle:g} s, planned path | {file_cycle:g} s, "
        f"planned path, 1 kg payload | fastest cycle within {a.bound_mm:g} mm |",
        "|---|---:|---:|---:|---:|",
    ]
    for name in a.controllers:
        c = [
            cell[(name, f"adept {file_cycle:g} s, {v}")]
            for v in ("IK noise, nominal", "planned, nominal", "planned, payload")
        ]
        lines.append(
            f"| {name} | " + " | ".join(fmt(x) for x in c) + f" | {fastest_cycle(rows, name, a.bound_mm)} |"
        )
    lines += [
        "",
        "Platform RMSE (mm) at each cycle time of the sweep (planned path, nominal):",
        "",
        "| controller | " + " | ".join(f"{t:g} s" for t in sorted(a.cycle_times)) + " |",
        "|---|" + "---:|" * len(a.cycle_times),
    ]
    for name in a.controllers:
        cells = []
        for t in sorted(a.cycle_times):
            r = cell[(name, f"adept sweep {t:g} s, planned, nominal")]
            cells.append(("falls " if r["failed"] else "") + f"{r['pose_rmse_mm']:.2f}")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "## Tuning",
        "",
        f"Grid search on training seeds {' '.join(map(str, a.train_seeds))} ({a.train_episodes} episodes "
        f"each of {a.train_steps} control steps, random references, nominal robot; never seed "
        f"{a.eval_seed}); score: the mean RMSE sum, candidates with a failed episode ranked last. "
        "Every candidate is in `tuning.csv`.",
        "",
        "| controller | grid | candidates | best | training RMSE sum (rad) |",
        "|---|---|---:|---|---:|",
    ]
    for name in a.controllers:
        cand = [r for r in tuning_rows if r["controller"] == name]
        b = min(cand, key=lambda r: (r["failed"], r["rmse_sum"]))
        grid = "; ".join(f"{k} {', '.join(map(str, v))}" for k, v in GRIDS[name].items())
        lines.append(f"| {name} | {grid} | {len(cand)} | `{b['gains']}` | {b['rmse_sum']:.5f} |")
    lines += [
        "",
        "Grid units: torque gains in N m/rad, N m s/rad; `ti` the integral time (s, ki = kp / ti); "
        "computed torque's `w` (rad/s) and `zeta` (kp = w², kd = 2 zeta w); `window` the reference "
        "samples fitted for the feedforward (3: plain finite differences). The *preview 10* "
        f"controllers' fits read the samples up to t_(k+{PREVIEW_SAMPLES}), the view the learned "
        "recipes' observation shows (`env.preview = 10`); the others' up to t_(k+2). On a planned "
        "path they run as the others (window 3, no filter needed).",
        "",
    ]
    return "\n".join(lines)


def plot(a, rows) -> None:
    fig, ax = subplots(figsize=(8, 4))
    width = 0.8 / len(a.presets)
    x = np.arange(len(a.controllers))
    for i, preset in enumerate(a.presets):
        vals = [
            next(r for r in rows if r["controller"] == n and r["scenario"] == f"random, {preset}")
            for n in a.controllers
        ]
        bars = ax.bar(x + i * width, [v["pose_rmse_mm"] for v in vals], width, label=preset)
        for b, v in zip(bars, vals, strict=True):
            if v["failed"]:
                b.set_hatch("//")
    ax.set_xticks(x + width * (len(a.presets) - 1) / 2, a.controllers)
    ax.set_yscale("log")
    ax.set_ylabel("platform position RMSE (mm)")
    ax.set_title(f"Delta, random references: {a.episodes} episodes, seed {a.eval_seed} (hatched: falls)")
    ax.legend()
    fig.tight_layout()
    save_figure(fig, a.out / "baselines.png")


if __name__ == "__main__":
    main()
