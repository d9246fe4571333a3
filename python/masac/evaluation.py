"""Evaluation on the paper's metric: per-motor RMSE against the noise-free reference.

For each evaluation episode, the RMSE of motor i is computed between ``theta_i(t_k)`` and the
noise-free ``theta_ref_i(t_k)`` over ``k = 1..N`` (same instant, ``t_0`` excluded: SPEC §7), by
the task's RMSE in Rust; the table reports each motor and their sum, averaged over episodes run
side by side in one batch of simulated robots.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from masac import kinematics as kin
from masac import task


@dataclass
class EvalResult:
    name: str
    rmse: np.ndarray                 # (episodes, 3) per-motor RMSE (rad)
    completed: np.ndarray            # (episodes,) whether the episode ran to its time limit
    steps: np.ndarray                # (episodes,) control steps actually run
    t: np.ndarray = field(repr=False)            # (N,) times t_1..t_N of episode 0
    theta: np.ndarray = field(repr=False)        # (N, 3) motor angles of episode 0
    theta_ref: np.ndarray = field(repr=False)    # (N, 3) clean references of episode 0
    euler: np.ndarray = field(repr=False)        # (N, 3) camera-frame (yaw, pitch, roll) of episode 0
    euler_ref: np.ndarray = field(repr=False)

    @property
    def rmse_mean(self) -> np.ndarray:
        return self.rmse.mean(axis=0)

    @property
    def rmse_sum(self) -> float:
        return float(self.rmse.sum(axis=1).mean())

    def row(self) -> dict[str, float | str]:
        m = self.rmse_mean
        return {"controller": self.name, "motor1": m[0], "motor2": m[1], "motor3": m[2],
                "sum": self.rmse_sum, "sum_std": float(self.rmse.sum(axis=1).std()),
                "completed": f"{int(self.completed.sum())}/{len(self.completed)}"}


def evaluate(controller, env, seed: int = 2024, name: str | None = None) -> EvalResult:
    """Runs one episode on every robot of ``env`` (an :class:`~masac.envs.AgileEyeBatchEnv` built
    with ``autoreset=False``) under ``controller`` (anything with ``predict(obs)``: a learner or
    a PID) and measures the tracking RMSE."""
    if hasattr(controller, "bind"):
        controller.bind(env)
    n, N = env.num_envs, env.episode_steps
    obs = env.reset(seed=seed)
    theta = np.zeros((N, n, 3))
    ref = np.zeros((N, n, 3))
    alive = np.ones(n, bool)
    steps = np.zeros(n, dtype=np.int64)
    R0 = []
    for k in range(N):
        actions = controller.predict(obs, deterministic=True)
        obs, _, term, trunc, info = env.step(actions)
        theta[k] = env.sim.theta
        ref[k] = info["theta_ref_clean"]
        R0.append(env.sim.platform_R[0].copy())
        steps[alive] += 1
        ended = (term | trunc) & alive
        if k < N - 1 and ended.any():
            alive &= ~ended
        if not alive.any():
            break
    completed = steps >= N
    rmse = np.stack([task.rmse_per_joint(theta[: steps[i], i], ref[: steps[i], i]) for i in range(n)])
    s0 = steps[0]
    t = (np.arange(s0) + 1) * env.sim.control_period
    euler = kin.R_to_camera_euler(np.stack(R0[:s0]))
    euler_ref = kin.R_to_camera_euler(kin.fk(ref[:s0, 0]))
    return EvalResult(name or getattr(controller, "name", type(controller).__name__), rmse, completed,
                      steps, t, theta[:s0, 0], ref[:s0, 0], euler, euler_ref)


def format_table(results: list[EvalResult]) -> str:
    """A Markdown table in the layout of the paper's Table I (RMSE in rad)."""
    lines = ["| controller | motor 1 | motor 2 | motor 3 | sum | completed |",
             "|---|---|---|---|---|---|"]
    for r in results:
        d = r.row()
        lines.append(f"| {d['controller']} | {d['motor1']:.4f} | {d['motor2']:.4f} | {d['motor3']:.4f} "
                     f"| {d['sum']:.4f} ± {d['sum_std']:.4f} | {d['completed']} |")
    return "\n".join(lines)
