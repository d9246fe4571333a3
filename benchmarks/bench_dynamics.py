"""Benchmark: the cost of the closed-form dynamics against the simulator's own step.

A model-based controller calls the dynamics once per control period per robot; this measures
what that costs, per robot state, on one thread, batched (1, 16 and 1024 states per call), for
``mass_matrix``, ``gravity``, ``bias`` and ``inverse_dynamics`` (the computed-torque controller's
call), and, in the same run, the simulator advancing the same number of robots by one control
period (10 physics steps; gravity off so that the robot stays put) and MuJoCo's ``mj_inverse`` on the same robot (when ``mujoco`` is
installed) as the peer.

Run: ``python benchmarks/bench_dynamics.py [--repeat 5] [--json out.json]``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from masac import dynamics  # noqa: E402
from masac.sim import AgileEyeSim, load_robot  # noqa: E402

WEIGHTLESS = {**load_robot(), "simulation": {**load_robot()["simulation"], "gravity": 0.0}}


def best_of(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--repeat", type=int, default=5, help="runs per measurement (best is kept)")
    p.add_argument("--json", type=Path, help="write the results here")
    a = p.parse_args()
    rng = np.random.default_rng(0)
    out: dict[str, dict[str, float]] = {}
    for n in (1, 16, 1024):
        calls = max(1, 20_000 // n)
        theta = rng.uniform(-0.5, 0.5, (n, 3))
        thetadot = rng.uniform(-2, 2, (n, 3))
        bed = rng.uniform(-0.2, 0.2, (n, 9))
        row = {}
        for name, fn in [
            ("mass_matrix", lambda: dynamics.mass_matrix(theta)),
            ("gravity", lambda: dynamics.gravity(theta, bed)),
            ("bias", lambda: dynamics.bias(theta, thetadot, bed)),
            ("inverse_dynamics", lambda: dynamics.inverse_dynamics(theta, thetadot, thetadot, bed)),
        ]:
            t = best_of(lambda: [fn() for _ in range(calls)], a.repeat)
            row[name + "_us_per_state"] = 1e6 * t / (calls * n)
        # gravity off and the bed at rest: with zero torques the robot then stays where it is (a
        # falling robot would reach its limits and stop being simulated); rapier's cost does
        # not depend on the loads
        sim = AgileEyeSim(num_envs=n, bed=False, seed=0, num_threads=1, robot=WEIGHTLESS)
        zeros = np.zeros((n, 3))
        sim_calls = max(1, 2_000 // n)

        def sim_steps():
            for _ in range(sim_calls):
                sim.step(zeros)
            sim.reset(seed=0)

        row["sim_control_period_us_per_robot"] = 1e6 * best_of(sim_steps, a.repeat) / (sim_calls * n)
        row["inverse_dynamics_over_sim_step"] = (
            row["inverse_dynamics_us_per_state"] / row["sim_control_period_us_per_robot"]
        )
        out[f"n={n}"] = row
    try:
        import mujoco
        from mujoco_agile_eye import AgileEyeMujoco

        mj = AgileEyeMujoco()
        model, data = mj.model, mj.data
        calls = 20_000
        t = best_of(lambda: [mujoco.mj_inverse(model, data) for _ in range(calls)], a.repeat)
        out["mujoco_mj_inverse"] = {"us_per_state": 1e6 * t / calls}
    except Exception as exc:  # MuJoCo is an optional peer (the bench extra)
        out["mujoco_mj_inverse"] = {"skipped": str(exc)}
    print(json.dumps(out, indent=2))
    if a.json:
        a.json.write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
