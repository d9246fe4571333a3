"""Benchmark: the Agile Eye's episodes, the task as the envs run it (the bed moving, a random
reference with IK noise), in physics steps per second, through ``rollout`` (all control periods in
one call) and ``step`` (one Python call per period). Best of ``--repeat`` runs.

It times whichever masac is on the path, so that two builds can be compared on one machine by
running it alternately under each (``PYTHONPATH=<other checkout>/python``), as BENCHMARKS.md does
for the move of the Agile Eye's episodes into the generic episode layer.

Run: ``python benchmarks/bench_agile_eye_episodes.py [--envs 256] [--threads 1] [--label L]``.
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np
from masac.sim import AgileEyeSim


def rates(num_envs: int, threads: int, periods: int, repeat: int) -> tuple[float, float]:
    sim = AgileEyeSim(num_envs=num_envs, bed=True, reference=True, seed=0, num_threads=threads)
    t = np.arange(periods)[:, None, None] * sim.control_period
    phase = np.random.default_rng(0).uniform(0.0, 2.0 * np.pi, (1, num_envs, 3))
    commands = 0.05 * np.sin(2.0 * np.pi * 3.0 * t + phase)
    physics_steps = num_envs * periods * round(sim.control_period / sim.physics_dt)
    best_rollout = best_step = float("inf")
    for _ in range(repeat):
        sim.reset(seed=0)
        start = time.perf_counter()
        sim.rollout(commands)
        best_rollout = min(best_rollout, time.perf_counter() - start)
        sim.reset(seed=0)
        start = time.perf_counter()
        for k in range(periods):
            sim.step(commands[k])
        best_step = min(best_step, time.perf_counter() - start)
    return physics_steps / best_rollout, physics_steps / best_step


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--envs", type=int, default=256)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--periods", type=int, default=100, help="control periods per run")
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--label", default="this build")
    a = p.parse_args()
    rollout, step = rates(a.envs, a.threads, a.periods, a.repeat)
    print(
        f"{a.label} ({platform.processor() or platform.machine()}): {a.envs} envs, {a.threads} "
        f"thread(s): rollout {rollout:,.0f}, step {step:,.0f} physics steps/s"
    )


if __name__ == "__main__":
    main()
