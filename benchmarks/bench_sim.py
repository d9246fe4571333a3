"""Benchmark: masac's rapier simulator against MuJoCo on the same Agile Eye, same physics_dt.

Both are built from the same robot file (MuJoCo through ``benchmarks/mujoco_agile_eye.py``,
loops closed by ``<connect>`` with solimp close to 1). Measured in one run, side by side:

* physics steps per second per core: a single env, and batches of 1/16/256 envs through
  ``rollout`` (all control steps in one call) and through ``step`` (one Python call per control
  period), on one thread and on both cores;
* the closure error each reaches: over the timing workload, and over a 20 s closed-loop episode
  (PD + random torques, gravity on).

Timing workload: gravity off (an open-loop torque sequence cannot keep the top-heavy robot up
for seconds; gravity is one force per body in both engines, so it does not change the cost),
torques ``0.05 sin(2 pi 3 t + phase)`` per motor, a random phase per env, 200 control periods
(2000 physics steps) per env. Best of ``--repeat`` runs.

Run: ``python benchmarks/bench_sim.py [--quick] [--json out.json]``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import mujoco  # noqa: E402
from masac.sim import AgileEyeSim, load_robot, robot_toml_text  # noqa: E402
from mujoco import rollout as mj_rollout  # noqa: E402
from mujoco_agile_eye import AgileEyeMujoco  # noqa: E402


def workload(n_envs: int, steps: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    phase = rng.uniform(0, 2 * np.pi, (1, n_envs, 1)) + np.array([0.0, 2.1, 4.2])[None, None]
    t = (np.arange(steps) * 0.01)[:, None, None]
    return 0.05 * np.sin(2 * np.pi * 3.0 * t + phase)


def best(fn, repeat: int) -> float:
    out = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        out = min(out, time.perf_counter() - t0)
    return out


def rapier_runs(robot: dict, sizes, steps: int, repeat: int) -> list[dict]:
    rows = []
    for n in sizes:
        cmds = workload(n, steps)
        for threads in (1, 2):
            if n == 1 and threads == 2:
                continue
            sim = AgileEyeSim(num_envs=n, bed=False, robot=robot, seed=0, num_threads=threads)
            th0 = np.zeros((n, 3))

            def run_rollout():
                sim.reset(theta=th0)
                sim.rollout(cmds)

            def run_step():
                sim.reset(theta=th0)
                for k in range(steps):
                    sim.step(cmds[k])

            for api, fn in (("rollout", run_rollout), ("step", run_step)):
                el = best(fn, repeat)
                assert not sim.failed.any(), "the timing workload must not fail an env"
                sps = n * steps * sim.control_period / sim.physics_dt / el
                rows.append(
                    dict(
                        engine="rapier (masac)",
                        api=api,
                        envs=n,
                        threads=threads,
                        steps_per_s=sps,
                        per_core=sps / threads,
                        closure=float(sim.closure_error.max()),
                        drift=float(sim.max_drift.max()),
                    )
                )
    return rows


def mujoco_runs(toml_path: str, sizes, steps: int, repeat: int) -> list[dict]:
    rows = []
    mj = AgileEyeMujoco(robot_toml_path=toml_path)
    m = mj.model
    nsub = round(mj.control_period / mj.physics_dt)
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    mj.reset(theta=np.zeros(3))
    s0 = np.empty(mujoco.mj_stateSize(m, spec))
    mujoco.mj_getState(m, mj.data, s0, spec)
    for n in sizes:
        cmds = workload(n, steps)
        ctrl = np.repeat(np.transpose(cmds, (1, 0, 2)), nsub, axis=1)  # (n, steps*nsub, 3)
        ctrl = np.ascontiguousarray(ctrl)
        init = np.repeat(s0[None], n, axis=0)
        for threads in (1, 2):
            if n == 1 and threads == 2:
                continue
            datas = [mujoco.MjData(m) for _ in range(threads)]
            out = {}

            def run_rollout():
                st, _ = mj_rollout.rollout(
                    m,
                    datas if threads > 1 else datas[0],
                    init,
                    ctrl,
                    nstep=steps * nsub,
                    persistent_pool=threads > 1,
                )
                out["state"] = st

            el = best(run_rollout, repeat)
            # Closure error of env 0 at the end of every control period.
            st = out["state"][0, nsub - 1 :: nsub]
            worst = 0.0
            for k in range(0, steps, 5):
                mujoco.mj_setState(m, mj.data, st[k], spec)
                mj.data_changed()
                worst = max(worst, mj.closure_error)
            sps = n * steps * nsub / el
            rows.append(
                dict(
                    engine="MuJoCo " + mujoco.__version__,
                    api="rollout",
                    envs=n,
                    threads=threads,
                    steps_per_s=sps,
                    per_core=sps / threads,
                    closure=worst,
                    drift=float("nan"),
                )
            )
        # The step API: one Python call per env and control period (single thread).
        envs = [mujoco.MjData(m) for _ in range(n)]

        def run_step():
            for d in envs:
                mujoco.mj_setState(m, d, s0, spec)
            for k in range(steps):
                for j, d in enumerate(envs):
                    d.ctrl[:3] = cmds[k, j]
                    mujoco.mj_step(m, d, nsub)

        el = best(run_step, repeat)
        sps = n * steps * nsub / el
        rows.append(
            dict(
                engine="MuJoCo " + mujoco.__version__,
                api="step",
                envs=n,
                threads=1,
                steps_per_s=sps,
                per_core=sps,
                closure=float("nan"),
                drift=float("nan"),
            )
        )
    return rows


def closure_episode(seconds: float, seed: int = 1) -> dict:
    """20 s with gravity on: PD (kp 2, kd 0.1) around targets changing every 0.5 s plus uniform
    +-0.3 N m torque noise, the same torque law in both engines."""
    rng = np.random.default_rng(seed)
    steps = int(round(seconds / 0.01))
    noise = rng.uniform(-0.3, 0.3, (steps, 3))
    targets = rng.uniform(-0.6, 0.6, (steps // 50 + 1, 3))

    def worst_closure(sim) -> float:
        sim.reset(theta=np.zeros((1, 3)))
        worst = 0.0
        for k in range(steps):
            tau = 2.0 * (targets[k // 50] - sim.theta[0]) - 0.1 * sim.thetadot[0] + noise[k]
            sim.step(np.clip(tau, -1, 1)[None])
            worst = max(worst, float(sim.closure_error[0]))
        return worst

    res = {}
    sim = AgileEyeSim(num_envs=1, bed=False, seed=0)
    res["rapier (masac), projection"] = dict(closure=worst_closure(sim), drift=float(sim.max_drift[0]))
    for sub in (1, 4, 8):
        worst = worst_closure(AgileEyeSim(num_envs=1, bed=False, seed=0, projection=False, substeps=sub))
        res[f"rapier (masac), no projection, {sub} substep(s)"] = dict(closure=worst, drift=worst)
    for dt, solref in MUJOCO_VARIANTS:
        mj = AgileEyeMujoco(physics_dt=dt, solref=solref)
        mj.reset(theta=np.zeros(3))
        n = round(0.01 / dt)
        worst = 0.0
        for k in range(steps):
            tau = 2.0 * (targets[k // 50] - mj.theta) - 0.1 * mj.thetadot + noise[k]
            mj.step(tau, n=n)
            worst = max(worst, mj.closure_error)
        res[f"MuJoCo {mujoco.__version__}, dt {dt:g}, solref {solref}"] = dict(closure=worst, drift=worst)
    return res


#: MuJoCo settings: the default (dt 1 ms, solref 0.02) and stiffer closures at smaller steps
#: (solref's time constant at its minimum, 2 dt), to find the step that matches rapier's closure.
MUJOCO_VARIANTS = ((1e-3, (0.02, 1.0)), (1e-3, (0.002, 1.0)), (2.5e-4, (5e-4, 1.0)), (1e-4, (2e-4, 1.0)))


def agreement(seconds: float = 1.0, seed: int = 3) -> dict:
    """Cross-check of the dynamics: the same closed-loop torque law (PD + noise, gravity on) in
    both engines from the same state; max |theta_rapier - theta_mujoco| over the run."""
    rng = np.random.default_rng(seed)
    steps = int(round(seconds / 0.01))
    noise = rng.uniform(-0.3, 0.3, (steps, 3))
    th0 = np.array([0.2, -0.1, 0.3])

    def law(th, thd, k):
        return np.clip(2.0 * (th0 - th) - 0.1 * thd + noise[k], -1, 1)

    out = {}
    trajs = {}
    sim = AgileEyeSim(num_envs=1, bed=False, seed=0)
    sim.reset(theta=th0[None])
    tr = []
    for k in range(steps):
        sim.step(law(sim.theta[0], sim.thetadot[0], k)[None])
        tr.append(sim.theta[0].copy())
    trajs["rapier"] = np.array(tr)
    for dt, solref in (MUJOCO_VARIANTS[0], MUJOCO_VARIANTS[-1]):
        mj = AgileEyeMujoco(physics_dt=dt, solref=solref)
        mj.reset(theta=th0)
        n = round(0.01 / dt)
        tr = []
        for k in range(steps):
            mj.step(law(mj.theta, mj.thetadot, k), n=n)
            tr.append(mj.theta.copy())
        trajs[f"MuJoCo dt {dt:g}"] = np.array(tr)
    keys = list(trajs)
    for i in range(len(keys)):
        for j in range(i + 1, len(keys)):
            out[f"{keys[i]} vs {keys[j]}"] = float(np.abs(trajs[keys[i]] - trajs[keys[j]]).max())
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--quick", action="store_true", help="fewer steps and repeats")
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--json", help="write the results here")
    args = p.parse_args(argv)
    steps = 50 if args.quick else 200
    repeat = 1 if args.quick else args.repeat
    sizes = (1, 16, 256)
    robot = load_robot()
    robot["simulation"]["gravity"] = 0.0
    with tempfile.NamedTemporaryFile("w", suffix=".toml", delete=False) as f:
        f.write(robot_toml_text(robot))
        toml_path = f.name
    try:
        rows = rapier_runs(robot, sizes, steps, repeat) + mujoco_runs(toml_path, sizes, steps, repeat)
    finally:
        os.unlink(toml_path)
    print(
        f"machine: {os.cpu_count()} cores; physics_dt 1 ms; {steps} control periods x 10 physics steps per env\n"
    )
    print("| engine | API | envs | threads | physics steps/s | per core | closure error (end) |")
    print("|---|---|---:|---:|---:|---:|---:|")
    for r in rows:
        print(
            f"| {r['engine']} | {r['api']} | {r['envs']} | {r['threads']} | "
            f"{r['steps_per_s']:,.0f} | {r['per_core']:,.0f} | {r['closure']:.1e} |"
        )
    ref = {(r["api"], r["envs"], r["threads"]): r for r in rows if r["engine"].startswith("MuJoCo")}
    print("\nratio rapier / MuJoCo (steps/s per core):")
    for r in rows:
        if r["engine"].startswith("rapier"):
            k = (r["api"], r["envs"], r["threads"])
            if k in ref:
                print(
                    f"  {r['api']:8s} envs {r['envs']:4d} threads {r['threads']}: "
                    f"{r['per_core'] / ref[k]['per_core']:.2f}"
                )
    ep = closure_episode(5.0 if args.quick else 20.0)
    print("\nclosure error over a closed-loop episode (gravity on):")
    for k, v in ep.items():
        extra = (
            f" (rapier before projection: {v['drift']:.2e})"
            if "projection" in k and "no projection" not in k
            else ""
        )
        print(f"  {k}: max {v['closure']:.2e} rad{extra}")
    ag = agreement()
    print("\ntrajectory agreement over 1 s of PD + random torques (gravity on), max |delta theta|:")
    for k, v in ag.items():
        print(f"  {k}: {v:.2e} rad")
    # Throughput at matched closure error: MuJoCo needs dt = 0.1 ms and solref 2 dt for < 1e-5.
    mj = AgileEyeMujoco(physics_dt=1e-4, solref=(2e-4, 1.0))
    m = mj.model
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    s0 = np.empty(mujoco.mj_stateSize(m, spec))
    mujoco.mj_getState(m, mj.data, s0, spec)
    nstep = 2000 if args.quick else 20000
    ctrl = np.zeros((1, nstep, 3))
    d = mujoco.MjData(m)
    el = best(lambda: mj_rollout.rollout(m, d, s0[None], ctrl, nstep=nstep), repeat)
    r1 = next(
        r for r in rows if r["engine"].startswith("rapier") and r["api"] == "rollout" and r["envs"] == 1
    )
    sim_s_rapier = r1["steps_per_s"] * 1e-3
    sim_s_mj = nstep / el * 1e-4
    print(
        f"\nsimulated seconds per wall second, single env, one core, closure error < 1e-5 rad:"
        f"\n  rapier (dt 1 ms, projection): {sim_s_rapier:.1f}"
        f"\n  MuJoCo (dt 0.1 ms, solref 2 dt): {sim_s_mj:.1f}  ({nstep / el:,.0f} steps/s)"
        f"\n  ratio {sim_s_rapier / sim_s_mj:.2f}"
    )
    if args.json:
        Path(args.json).write_text(
            json.dumps(
                {
                    "rows": rows,
                    "closure_episode": ep,
                    "agreement": ag,
                    "sim_seconds_per_second": {"rapier": sim_s_rapier, "mujoco_matched": sim_s_mj},
                },
                indent=1,
            )
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
