"""An episode as the viewer shows it: every rigid body's pose at every control instant, read
from the simulator, with the reference, the motors' torques and the tracking error.

:func:`record_episode` runs one controller on one episode of an evaluation scenario exactly as
:func:`masac.evaluation.evaluate` does (same env, same seed, same steps), and keeps, for every
control instant ``t_0 .. t_N``:

- ``poses``: every body's pose in the world frame as the simulator holds it
  (:meth:`masac.robots.agile_eye.sim.AgileEyeSim.body_poses`), the moving bed included;
- ``ghost``: the bodies' poses of the robot placed at the clean reference of that instant (the
  simulator's own placement: a robot reset to the reference's motor angles, its passive joints
  by forward kinematics), carried by the bed like the robot;
- ``theta`` and ``theta_ref`` (the clean reference), ``torque``: the motors' torques of the
  control period that ended at that instant
  (:attr:`masac.robots.agile_eye.sim.AgileEyeSim.motor_torque`; zero at ``t_0``).

Any robot of :mod:`masac.robots` (the Delta, ...) is recorded the same way by
:func:`record_robot_episode`: one of its joint-space controllers (:mod:`masac.robots.controllers`)
on one episode of its batch, the bodies' poses read from its simulator
(:meth:`masac.robots.RobotSim.body_poses`, the robot's base fixed), the ghost placed by a
second simulator of the same robot file reset to the clean reference's motor angles.

Nothing here needs the viewer's library: a recording is numbers, and the RMSE of the metric
(:func:`masac.task.rmse_per_joint` over ``t_1 .. t_N``) is computed from them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from masac import task
from masac.errors import InvalidValueError


@dataclass
class Recording:
    """One controller on one episode (see the module doc); arrays have one row per control
    instant ``t_0 .. t_N``."""

    label: str
    body_names: list[str]
    shapes: dict = field(repr=False)
    t: np.ndarray = field(repr=False)  # (N+1,) s
    poses: np.ndarray = field(repr=False)  # (N+1, bodies, 7): x, y, z, qw, qx, qy, qz
    ghost: np.ndarray = field(repr=False)  # (N+1, bodies, 7)
    theta: np.ndarray = field(repr=False)  # (N+1, dof) rad
    theta_ref: np.ndarray = field(repr=False)  # (N+1, dof) rad, clean
    torque: np.ndarray = field(repr=False)  # (N+1, dof) N*m
    torque_limit: float | np.ndarray = 1.0  # one for every motor, or one per motor (dof,)
    control_period: float = 0.01

    @property
    def steps(self) -> int:
        """Control steps recorded (N)."""
        return len(self.t) - 1

    @property
    def dof(self) -> int:
        """The robot's motors."""
        return int(self.theta.shape[1])

    @property
    def motor_limits(self) -> np.ndarray:
        """Each motor's torque limit ``(dof,)`` (N*m)."""
        return np.broadcast_to(np.asarray(self.torque_limit, dtype=float), (self.dof,))

    @property
    def error(self) -> np.ndarray:
        """``theta - theta_ref`` ``(N+1, dof)`` (rad)."""
        return self.theta - self.theta_ref

    @property
    def rmse(self) -> np.ndarray:
        """Per-motor RMSE over ``t_1 .. t_N`` (rad), the metric of :mod:`masac.evaluation`."""
        if self.steps == 0:
            return np.zeros(self.dof)
        return task.rmse_per_joint(self.theta[1:], self.theta_ref[1:])


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton products of quaternions ``(..., 4)`` (w, x, y, z)."""
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def _quat_rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``v`` ``(..., 3)`` rotated by the unit quaternions ``q`` ``(..., 4)``."""
    w, r = q[..., :1], q[..., 1:]
    t = 2.0 * np.cross(r, v)
    return v + w * t + np.cross(r, t)


def _conj(q: np.ndarray) -> np.ndarray:
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def carried_by(base: np.ndarray, rest_base: np.ndarray, rest_poses: np.ndarray) -> np.ndarray:
    """Poses ``rest_poses`` ``(bodies, 7)`` of a robot whose base is at ``rest_base`` ``(7,)``,
    moved rigidly so that its base is at ``base`` ``(7,)``."""
    q = _quat_mul(base[3:], _conj(rest_base[3:]))
    out = np.empty_like(rest_poses)
    out[:, 3:] = _quat_mul(np.broadcast_to(q, rest_poses[:, 3:].shape), rest_poses[:, 3:])
    out[:, :3] = base[:3] + _quat_rotate(
        np.broadcast_to(q, rest_poses[:, 3:].shape), rest_poses[:, :3] - rest_base[:3]
    )
    return out


class _GhostPlacer:
    """Body poses of the robot at given motor angles: a one-robot simulator of the same robot,
    with the bed at rest, reset to those angles (passive joints by forward kinematics)."""

    def __init__(self, sim):
        from masac.robots.agile_eye.sim import AgileEyeSim

        self._sim = AgileEyeSim(
            num_envs=1,
            control_mode=sim.control_mode,
            bed=False,
            reference=False,
            seed=0,
            robot=sim.robot_toml,
        )

    def poses(self, theta: np.ndarray, base: np.ndarray) -> np.ndarray:
        self._sim.reset(theta=np.asarray(theta, dtype=float)[None], thetadot=np.zeros((1, 3)))
        rest = self._sim.body_poses()[0]
        return carried_by(base, rest[0], rest)


def record_episode(
    controller, env, seed: int, episode: int = 0, label: str | None = None, seconds: float | None = None
) -> Recording:
    """Runs ``controller`` (anything with ``predict``) on every robot of the batch env ``env``
    (built with ``autoreset=False``, as :meth:`masac.evaluation.Scenario.env` builds it) from
    ``env.reset(seed=seed)``, and records robot ``episode`` of the batch until its episode ends
    (its time limit, or a truncation), or for its first ``seconds``."""
    if not 0 <= episode < env.num_envs:
        raise InvalidValueError(f"episode: expected 0 <= episode < {env.num_envs}, got {episode}")
    if hasattr(controller, "bind"):
        controller.bind(env)
    obs = env.reset(seed=seed)
    recorder = _Recorder(env.sim, episode, env.episode_steps, seconds)
    for _ in range(recorder.steps):
        actions, _ = controller.predict(obs, deterministic=True)
        obs, _, term, trunc, _ = env.step(actions)
        recorder.snapshot()
        if term[episode] or trunc[episode]:
            break
    return recorder.recording(label or getattr(controller, "name", type(controller).__name__))


class _Recorder:
    """The rows of env ``episode`` of ``sim``, one per control instant from now on (its first
    ``seconds``, or ``episode_steps`` steps): each body's pose, the ghost's, the motors and their
    clean reference, the torques of the period that ended there."""

    def __init__(self, sim, episode: int, episode_steps: int, seconds: float | None):
        from masac.robots.agile_eye.sim import AgileEyeSim

        self.sim, self.episode = sim, episode
        # a robot of masac.robots stands on a base that does not move
        self.ghost = _GhostPlacer(sim) if isinstance(sim, AgileEyeSim) else _RobotGhostPlacer(sim)
        self.steps = episode_steps
        if seconds is not None:
            self.steps = min(self.steps, max(1, int(round(seconds / sim.control_period))))
        self.rows: list[tuple] = []
        self.snapshot()

    def snapshot(self) -> None:
        sim, e = self.sim, self.episode
        poses = sim.body_poses()[e]
        ref = sim.theta_ref_clean[e]
        torque = sim.motor_torque[e].copy() if self.rows else np.zeros(ref.shape)  # zero at t_0
        self.rows.append(
            (
                float(sim.time[e]),
                poses,
                self.ghost.poses(ref, poses[0]),
                sim.theta[e].copy(),
                ref.copy(),
                torque,
            )
        )

    def recording(self, label: str) -> Recording:
        sim = self.sim
        t, poses, ghosts, theta, ref, torque = (
            np.stack([np.asarray(r[j]) for r in self.rows]) for j in range(6)
        )
        return Recording(
            label=label,
            body_names=list(sim.body_names),
            shapes=sim.body_shapes(),
            t=t,
            poses=poses,
            ghost=ghosts,
            theta=theta,
            theta_ref=ref,
            torque=torque,
            torque_limit=np.asarray(sim.limits["torque_limit"], dtype=float),
            control_period=float(sim.control_period),
        )


class _RobotGhostPlacer:
    """Body poses of a robot of :mod:`masac.robots` at given motor angles: a one-robot batch of
    the same robot file, reset to those angles (its passive joints by forward kinematics)."""

    def __init__(self, sim):
        import os
        import tempfile

        from masac.robots import make_batch

        fd, path = tempfile.mkstemp(suffix=".toml", prefix="masac-ghost-")
        try:
            with os.fdopen(fd, "w") as f:
                f.write(sim.robot_toml)
            self._sim = make_batch(path, num_envs=1, control_mode=sim.control_mode, reference="home", seed=0)
        finally:
            os.unlink(path)

    def poses(self, theta: np.ndarray, base: np.ndarray | None = None) -> np.ndarray:
        """The bodies at ``theta`` (``base``: unused, the base stays where it is)."""
        self._sim.reset(theta=np.asarray(theta, dtype=float)[None])
        return self._sim.body_poses()[0]


def record_robot_episode(
    controller, sim, episode: int = 0, label: str | None = None, seconds: float | None = None
) -> Recording:
    """Runs ``controller`` (a :class:`masac.robots.controllers.JointController`) on every episode
    of ``sim`` (a :class:`masac.robots.RobotSim`, as :func:`masac.robots.make_batch` built it:
    each env starts its episode there) and records env ``episode`` until its episode ends (the
    robot file's ``episode_steps``, or a failure), or for its first ``seconds``. The RMSE of the
    recording is the batch's own metric of that env (``sim.tracking_rmse()``; tested)."""
    if not 0 <= episode < sim.num_envs:
        raise InvalidValueError(f"episode: expected 0 <= episode < {sim.num_envs}, got {episode}")
    controller.reset(sim)
    recorder = _Recorder(sim, episode, sim.episode_steps, seconds)
    for _ in range(recorder.steps):
        sim.step(controller.command(sim))
        if sim.failed[episode]:
            break  # the failed step's state is not the episode's (the robot stays at its last good one)
        recorder.snapshot()
    return recorder.recording(label or type(controller).__name__)
