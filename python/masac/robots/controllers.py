"""Joint-space baselines for any robot of :mod:`masac.robots`: torque PID, PD + gravity
compensation, computed torque and a velocity-mode PID, and the episodes that score them.

These are the controllers a lab runs on a parallel robot before anything is learned, written
once for every robot behind the robot interface: they read only what a
:class:`~masac.robots.RobotSim` exposes (its ``dof``, ``control_period``, drive ``limits``, the
encoders' ``measured_theta`` and ``measured_thetadot``, the motor references of its
``reference_window`` and the nominal closed-form model ``mass_matrix``, ``bias``,
``gravity_torque`` and ``inverse_dynamics``, and on a robot whose disturbance bed moves its base,
``make_batch(..., bed=True)``, the bed's ``bed_angles`` and ``bed_rates``, whose loads the
model-based controllers cancel unless built with ``compensate_bed=False``), so nothing here
names a robot. Each motor is
controlled on its own reference (the inverse kinematics of the platform's reference pose, the
task's IK noise included), as the Agile Eye's controllers (:mod:`masac.controllers`,
:mod:`masac.agents.pid`) do.

**What the controllers see.** At control instant ``t_k`` a controller reads the measured motor
state and the motor references up to ``t_{k+2}`` (the preview the Agile Eye's tracking
observation shows), **with their IK noise** unless it is built with ``clean_reference=True``
(an oracle for diagnostics: the noise-free reference is what the score is measured against, no
real controller has it). Where a controller needs the reference's velocity or acceleration it
estimates them from those noisy samples as a real controller would: the derivatives of a
least-squares quadratic through the last ``window`` samples (:func:`masac.reference_fit.
fit_weights`, a Savitzky-Golay differentiator). ``window = 3`` is the plain finite difference of
the three newest samples; longer windows average the noise away and lag a fast reference more.
At an episode's start only the samples since ``t_0`` are fitted. Built with ``preview=P`` (up to
:data:`MAX_PREVIEW`, 10: the samples ahead the learned recipes' observation shows with
``env.preview = 10``), a fit reads the samples up to ``t_{k+P}`` instead: with samples on both
sides of the instant it is asked about it no longer lags the reference (the named
``computed-torque-preview``).

- :class:`TorquePID`: ``tau = kp e + ki int(e) dt - kd thetadot`` (N m), ``e = r(t_{k+1}) -
  theta(t_k)``, the derivative on the measured speed (a derivative of the noisy reference would
  amplify its noise). No model.
- :class:`PDGravity`: ``tau = kp e - kd thetadot + g(theta)`` with the nominal model's holding
  torques ``g``; ``e`` against ``r(t_{k+1})`` as shown, or against its fit (``window``).
- :class:`ComputedTorque`: ``tau = M(theta) (a_r + kp (r - theta) + kd (v_r - thetadot)) +
  h(theta, thetadot)``, the nominal model cancelling the dynamics so that the error obeys
  ``edd + kd edot + kp e = 0``; ``r, v_r`` the fit's position and velocity at ``t_k`` (the
  instant of the measured state), ``a_r`` its acceleration.
- :class:`VelocityPID`: velocity mode, ``omega = v_r + kp e + ki int(e) dt`` (rad/s) through the
  drives' speed servo, ``v_r`` the fit's velocity in the middle of the period the command is
  held for and ``e = r(t_k) - theta(t_k)``; ``feedforward=False`` is the Agile Eye paper's PI,
  ``omega = kp e + ki int(e) dt`` with ``e = r(t_{k+1}) - theta(t_k)`` (the one-step lead is its
  feedforward: ``kp = 1 / dt`` would cover the distance to the next reference in one period).

The default gains are the Delta's, tuned on training seeds by ``scripts/delta_baselines.py``
(grids and scores in ``results/delta/baselines.md``): velocity PID kp = 20 /s, ki = 200 /s^2 with
the feedforward (window 10); torque PID kp = 16000 N m/rad, ki = 32000 N m/(rad s), kd = 160
N m s/rad; PD + gravity kp = 8000, kd = 80; computed torque kp = 8100, kd = 180 (90 rad/s,
critically damped, the grid's fastest), window 20; on the preview of 10
(``computed-torque-preview``, :data:`PREVIEW_CT_GAINS`) kp = 11025, kd = 147 (105 rad/s,
damping ratio 0.7), window 30. Another robot needs its own (the Agile Eye's torques are a
hundred times smaller).

Integrators are clamped so that their term never exceeds the drive's limit (the joint torque
limit, or the speed limit in velocity mode) unless ``integral_limit`` says otherwise.

:func:`run_episodes` runs a controller on a batch of episodes of a robot and returns the metric
of the robot's results tables: the per-motor RMSE against the noise-free reference, its sum over
the motors, and the platform's pose RMSE (in mm for a robot whose poses are in metres), with the
episodes that failed and why.

>>> from masac.robots.controllers import ComputedTorque, run_episodes
>>> res = run_episodes("delta", ComputedTorque(), episodes=2, seed=0, steps=50)
>>> res.rmse_sum.shape, res.pose_unit, bool(res.failed.any())
((2,), 'm', False)
"""

from __future__ import annotations

import functools
import math
import operator
from dataclasses import dataclass
from typing import Any

import numpy as np

from masac.errors import InvalidValueError
from masac.reference_fit import fit_weights

__all__ = [
    "JointController",
    "TorquePID",
    "PDGravity",
    "ComputedTorque",
    "VelocityPID",
    "EpisodeResults",
    "run_episodes",
    "EnvPolicy",
    "NAMED_CONTROLLERS",
    "PREVIEW_CT_GAINS",
    "MAX_PREVIEW",
]

#: The newest reference sample a controller reads, in control steps after ``t_k``: the
#: Agile Eye's tracking observation shows ``t_{k+1}`` and ``t_{k+2}``.
PREVIEW = 2
#: The longest preview a controller may read: the learned recipes' (``env.preview = 10``).
MAX_PREVIEW = 10


def _gain(name: str, value: Any) -> float:
    """A finite gain >= 0, else an :class:`InvalidValueError` naming it."""
    if isinstance(value, bool):
        raise InvalidValueError(f"{name}: expected a finite number >= 0, got {value!r}")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InvalidValueError(f"{name}: expected a finite number >= 0, got {value!r}") from None
    if not math.isfinite(v) or v < 0:
        raise InvalidValueError(f"{name}: expected a finite number >= 0, got {value!r}")
    return v


def _window(value: Any, allow_none: bool = False) -> int | None:
    if value is None and allow_none:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 3:
        expected = "None or an int >= 3" if allow_none else "an int >= 3"
        raise InvalidValueError(f"window: expected {expected}, got {value!r}")
    return int(value)


def _preview(value: Any, window: int | None) -> int:
    """The newest reference sample a fit reads, in control steps after ``t_k``: an int from
    ``PREVIEW`` to ``MAX_PREVIEW`` (a fit starts an episode on its first three samples), and a
    ``window`` to read it through (a controller without a fit reads ``t_{k+1}`` alone)."""
    is_int = isinstance(value, (int, np.integer)) and not isinstance(value, bool)
    if not is_int or not PREVIEW <= value <= MAX_PREVIEW:
        raise InvalidValueError(f"preview: expected an int from {PREVIEW} to {MAX_PREVIEW}, got {value!r}")
    if window is None and value != PREVIEW:
        raise InvalidValueError(
            f"preview: read only through the fit, give window= too (got preview={value!r})"
        )
    return int(value)


def _preview_label(preview: int) -> str:
    """How a controller's name shows a preview other than the default."""
    return "" if preview == PREVIEW else f", preview={preview}"


class _ReferenceFit:
    """The position, velocity and acceleration of the motor references at ``t_k + at`` steps,
    from a least-squares quadratic through the last ``window`` samples shown (up to
    ``t_{k+preview}``). Its weights depend only on how many samples an env has, so they are
    computed once per count."""

    def __init__(self, window: int, dt: float, at: float, preview: int = PREVIEW):
        self.window, self.preview = window, preview
        self.offsets = list(range(preview + 1 - window, preview + 1))
        self.weights = {}
        for m in range(3, window + 1):
            times = (np.arange(preview + 1 - m, preview + 1) - at) * dt
            self.weights[m] = fit_weights(times, degree=2)  # (3, m)

    def __call__(self, robot, clean: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        samples = robot.reference_window(self.offsets, clean=clean)  # (n, window, dof)
        # Control instants since each episode's start: earlier samples do not exist yet.
        k = np.rint(np.asarray(robot.time) / robot.control_period).astype(np.int64)
        count = np.minimum(self.window, k + self.preview + 1)
        out = np.empty((3, *samples.shape[::2]))
        for m in np.unique(count):
            rows = count == m
            out[:, rows] = np.einsum("qm,rmj->qrj", self.weights[int(m)], samples[rows, self.window - m :])
        return out[0], out[1], out[2]


class JointController:
    """What every controller here shares: binding to a robot batch, per-env memory that
    restarts with an episode, and :meth:`command`.

    A controller is built without a robot, then :meth:`reset` binds it to one (and forgets
    every episode); :meth:`command` gives the command of the current control instant,
    ``(num_envs, dof)``, in N m (torque mode) or rad/s (velocity mode).
    """

    control_mode = "torque"

    def __init__(self, clean_reference: bool = False, compensate_bed: bool = True):
        for name, value in (("clean_reference", clean_reference), ("compensate_bed", compensate_bed)):
            if not isinstance(value, (bool, np.bool_)):
                raise InvalidValueError(f"{name}: expected a bool, got {value!r}")
        self.clean_reference = bool(clean_reference)
        self.compensate_bed = bool(compensate_bed)
        self.robot = None

    def reset(self, robot, env_ids: Any = None) -> None:
        """Binds the controller to ``robot`` (a :class:`~masac.robots.RobotSim` in the
        controller's ``control_mode``) and restarts its memory (of every env, or of
        ``env_ids`` when the robot is already bound)."""
        if robot is not self.robot:
            for attr in ("dof", "num_envs", "control_period", "limits", "control_mode", "reference_window"):
                if not hasattr(robot, attr):
                    raise InvalidValueError(
                        f"robot: expected a masac.robots.RobotSim, got {type(robot).__name__}"
                    )
            if robot.control_mode != self.control_mode:
                raise InvalidValueError(
                    f"robot: {type(self).__name__} runs in {self.control_mode} mode, "
                    f"the robot is in {robot.control_mode} mode"
                )
            self.robot = robot
            self.dt = float(robot.control_period)
            # a moving base (a robot's disturbance bed, make_batch(bed=True)) enters the model
            self._bed_moves = self.compensate_bed and bool(getattr(robot, "bed", False))
            self._bed_rates = np.zeros((robot.num_envs, 3))
            self._bed_seen = np.zeros(robot.num_envs, dtype=bool)
            self._bind(robot)
            env_ids = None
        mask = np.zeros(robot.num_envs, dtype=bool)
        if env_ids is None:
            mask[:] = True
        else:
            ids = np.asarray(env_ids)
            if ids.ndim != 1 or (
                ids.size and (ids.dtype.kind not in "iu" or ids.min() < 0 or ids.max() >= mask.size)
            ):
                raise InvalidValueError(f"env_ids: expected indices in [0, {mask.size}), got {env_ids!r}")
            mask[ids] = True
        self._bed_seen[mask] = False
        self._restart(mask)

    def _bind(self, robot) -> None:
        """Sizes the controller's memory and filters for ``robot``."""

    def _restart(self, mask: np.ndarray) -> None:
        """Forgets what the envs of ``mask`` remembered of their episode."""

    def command(self, robot) -> np.ndarray:
        """The command of the current control instant for every env of ``robot`` (the one
        :meth:`reset` bound), ``(num_envs, dof)``."""
        if robot is not self.robot:
            raise InvalidValueError(
                f"robot: {type(self).__name__} is bound to another robot; call reset(robot)"
            )
        return self._command(robot)

    def _command(self, robot) -> np.ndarray:
        raise NotImplementedError

    def _bed(self, robot) -> np.ndarray | None:
        """The state of the robot's moving bed the model compensates, ``(num_envs, 9)``: its
        angles and rates as the robot reports them, and their accelerations estimated from the
        change of the rates since the last command (zero at an episode's first); ``None``
        where the base does not move (or ``compensate_bed=False``)."""
        if not self._bed_moves:
            return None
        angles, rates = robot.bed_angles, robot.bed_rates
        accel = np.where(self._bed_seen[:, None], (rates - self._bed_rates) / self.dt, 0.0)
        self._bed_rates = rates.copy()
        self._bed_seen[:] = True
        return np.concatenate([angles, rates, accel], axis=1)

    def _next_reference(self, robot) -> np.ndarray:
        """The motor references of ``t_{k+1}`` as shown, ``(num_envs, dof)``."""
        return robot.reference_window([1], clean=self.clean_reference)[:, 0]


class _Integrating(JointController):
    """A per-env, per-motor integral of the tracking error, clamped (anti-windup)."""

    #: The key of ``robot.limits`` that bounds the integral term.
    _limit_key = "torque_limit"

    def __init__(self, kp, ki, kd, integral_limit, clean_reference):
        super().__init__(clean_reference)
        self.kp, self.ki, self.kd = _gain("kp", kp), _gain("ki", ki), _gain("kd", kd)
        self.integral_limit = None if integral_limit is None else _gain("integral_limit", integral_limit)

    def _bind(self, robot):
        self.integral = np.zeros((robot.num_envs, robot.dof))
        if self.integral_limit is not None:
            self._clamp = np.full(robot.dof, self.integral_limit)
        elif self.ki > 0:
            self._clamp = np.asarray(robot.limits[self._limit_key], dtype=np.float64) / self.ki
        else:
            self._clamp = np.zeros(robot.dof)

    def _restart(self, mask):
        self.integral[mask] = 0.0

    def _integrate(self, e: np.ndarray) -> np.ndarray:
        self.integral = np.clip(self.integral + e * self.dt, -self._clamp, self._clamp)
        return self.integral


class TorquePID(_Integrating):
    """A torque PID on each motor angle (N m), no model: ``tau = kp e + ki int(e) dt - kd
    thetadot`` with ``e = r(t_{k+1}) - theta(t_k)`` against the reference as shown.

    Args:
        kp: proportional gain (N m / rad).
        ki: integral gain (N m / (rad s)).
        kd: derivative gain on the measured motor speed (N m s / rad).
        integral_limit: bound of the integral (rad s); ``None``: the integral term stays
            within the joint torque limit.
        clean_reference: read the noise-free reference (an oracle; see the module).
    """

    def __init__(
        self,
        kp: float = 16000.0,
        ki: float = 32000.0,
        kd: float = 160.0,
        integral_limit: float | None = None,
        clean_reference: bool = False,
    ):
        super().__init__(kp, ki, kd, integral_limit, clean_reference)
        self.name = f"torque PID(kp={self.kp:g}, ki={self.ki:g}, kd={self.kd:g})"

    def _command(self, robot):
        q, qd = robot.measured_theta, robot.measured_thetadot
        e = self._next_reference(robot) - q
        return self.kp * e + self.ki * self._integrate(e) - self.kd * qd


class PDGravity(JointController):
    """PD on each motor angle plus the nominal model's gravity compensation (N m):
    ``tau = kp e - kd thetadot + g(theta)``.

    Args:
        kp: proportional gain (N m / rad).
        kd: derivative gain on the measured motor speed (N m s / rad).
        window: ``None``: ``e`` against the reference of ``t_{k+1}`` as shown; an int (>= 3):
            against the position at ``t_{k+1}`` of the quadratic fit through the last
            ``window`` samples, which averages the IK noise away.
        preview: with ``window``, the newest sample the fit reads (``t_{k+preview}``, 2 to
            :data:`MAX_PREVIEW`): samples on both sides of ``t_{k+1}`` make the fit's position
            lag the reference less.
        clean_reference: read the noise-free reference (an oracle; see the module).
        compensate_bed: on a robot whose disturbance bed moves its base, hold against gravity
            in the bed's current orientation (``False``: as if the base were at rest).
    """

    def __init__(
        self,
        kp: float = 8000.0,
        kd: float = 80.0,
        window: int | None = None,
        clean_reference: bool = False,
        preview: int = PREVIEW,
        compensate_bed: bool = True,
    ):
        super().__init__(clean_reference, compensate_bed)
        self.kp, self.kd, self.window = _gain("kp", kp), _gain("kd", kd), _window(window, allow_none=True)
        self.preview = _preview(preview, self.window)
        self.name = (
            f"PD+gravity(kp={self.kp:g}, kd={self.kd:g}"
            + ("" if self.window is None else f", window={self.window}")
            + _preview_label(self.preview)
            + ")"
        )

    def _bind(self, robot):
        self._fit = None if self.window is None else _ReferenceFit(self.window, self.dt, 1.0, self.preview)

    def _command(self, robot):
        q, qd = robot.measured_theta, robot.measured_thetadot
        r = self._next_reference(robot) if self._fit is None else self._fit(robot, self.clean_reference)[0]
        return self.kp * (r - q) - self.kd * qd + robot.gravity_torque(q, self._bed(robot))


class ComputedTorque(JointController):
    """Computed torque with the nominal closed-form model (N m): ``tau = M(theta) (a_r + kp
    (r - theta) + kd (v_r - thetadot)) + h(theta, thetadot)``, the reference's position and
    velocity at ``t_k`` and its acceleration from the quadratic fit of the last ``window``
    samples shown.

    Args:
        kp, kd: the error dynamics' gains (1/s^2, 1/s): ``edd + kd edot + kp e = 0``
            (natural frequency ``sqrt(kp)``, damping ratio ``kd / (2 sqrt(kp))``).
        window: reference samples fitted (>= 3; 3 is the plain finite difference).
        preview: the newest sample the fit reads (``t_{k+preview}``, 2 to :data:`MAX_PREVIEW`):
            with samples on both sides of ``t_k`` the fit no longer lags the reference
            (``computed-torque-preview``: :data:`PREVIEW_CT_GAINS`).
        clean_reference: read the noise-free reference (an oracle; see the module).
        compensate_bed: on a robot whose disturbance bed moves its base, cancel the bed's loads
            too (its angles and rates as reported, its accelerations from the change of the
            rates; ``False``: the model of the base at rest).
    """

    def __init__(
        self,
        kp: float = 8100.0,
        kd: float = 180.0,
        window: int = 20,
        clean_reference: bool = False,
        preview: int = PREVIEW,
        compensate_bed: bool = True,
    ):
        super().__init__(clean_reference, compensate_bed)
        self.kp, self.kd, self.window = _gain("kp", kp), _gain("kd", kd), _window(window)
        self.preview = _preview(preview, self.window)
        self.name = (
            f"computed torque(kp={self.kp:g}, kd={self.kd:g}, window={self.window}"
            + _preview_label(self.preview)
            + ")"
        )

    def _bind(self, robot):
        self._fit = _ReferenceFit(self.window, self.dt, 0.0, self.preview)

    def _command(self, robot):
        q, qd = robot.measured_theta, robot.measured_thetadot
        r, v, a = self._fit(robot, self.clean_reference)
        return robot.inverse_dynamics(q, qd, a + self.kp * (r - q) + self.kd * (v - qd), self._bed(robot))


class VelocityPID(_Integrating):
    """A velocity-mode PID on each motor angle (rad/s, through the drives' speed servo):
    ``omega = v_r + kp e + ki int(e) dt - kd thetadot`` with ``e = r(t_k) - theta(t_k)``, or,
    without the feedforward ``v_r``, ``e = r(t_{k+1}) - theta(t_k)`` (the Agile Eye paper's PI).

    Args:
        kp: proportional gain (1/s).
        ki: integral gain (1/s^2).
        kd: gain on the measured motor speed (dimensionless; 0 by default).
        feedforward: add ``v_r``, the reference's speed in the middle of the period the
            command is held for, from the fit of the last ``window`` samples (``False``: the
            Agile Eye paper's PI without it).
        window: reference samples fitted for the feedforward (>= 3).
        integral_limit: bound of the integral (rad s); ``None``: the integral term stays
            within the drives' speed limit.
        clean_reference: read the noise-free reference (an oracle; see the module).
        preview: with the feedforward, the newest sample its fit reads (``t_{k+preview}``, 2
            to :data:`MAX_PREVIEW`).
    """

    control_mode = "velocity"
    _limit_key = "velocity_limit"

    def __init__(
        self,
        kp: float = 20.0,
        ki: float = 200.0,
        kd: float = 0.0,
        feedforward: bool = True,
        window: int = 10,
        integral_limit: float | None = None,
        clean_reference: bool = False,
        preview: int = PREVIEW,
    ):
        super().__init__(kp, ki, kd, integral_limit, clean_reference)
        if not isinstance(feedforward, (bool, np.bool_)):
            raise InvalidValueError(f"feedforward: expected a bool, got {feedforward!r}")
        self.feedforward, self.window = bool(feedforward), _window(window)
        self.preview = _preview(preview, self.window if self.feedforward else None)
        self.name = (
            f"velocity PID(kp={self.kp:g}, ki={self.ki:g}"
            + (f", kd={self.kd:g}" if self.kd else "")
            + (f", feedforward window={self.window}" if self.feedforward else ", no feedforward")
            + _preview_label(self.preview)
            + ")"
        )

    def _bind(self, robot):
        super()._bind(robot)
        self._fit = _ReferenceFit(self.window, self.dt, 0.5, self.preview) if self.feedforward else None

    def _command(self, robot):
        q, qd = robot.measured_theta, robot.measured_thetadot
        if self._fit is None:
            e = self._next_reference(robot) - q
            feedforward = 0.0
        else:
            e = robot.reference_window([0], clean=self.clean_reference)[:, 0] - q
            feedforward = self._fit(robot, self.clean_reference)[1]
        return feedforward + self.kp * e + self.ki * self._integrate(e) - self.kd * qd


@dataclass(frozen=True)
class EpisodeResults:
    """What :func:`run_episodes` measured, one row per episode.

    Attributes:
        per_motor_rmse: ``(episodes, dof)`` RMSE of each motor angle against the noise-free
            reference (rad), over the control instants the episode ran (until its failure).
        rmse_sum: ``(episodes,)`` its sum over the motors (the results tables' metric).
        pose_rmse: ``(episodes,)`` the platform's pose RMSE, in ``pose_unit``.
        pose_unit: ``"m"`` for a position, ``"rad"`` for an orientation.
        failed: ``(episodes,)`` whether the episode failed (its robot stopped early).
        failure_reasons: why each failed (``""`` where it did not).
        steps: control steps each episode was run for.
    """

    per_motor_rmse: np.ndarray
    rmse_sum: np.ndarray
    pose_rmse: np.ndarray
    pose_unit: str
    failed: np.ndarray
    failure_reasons: tuple[str, ...]
    steps: int

    @property
    def pose_rmse_mm(self) -> np.ndarray:
        """The pose RMSE in millimetres (a robot whose poses are positions in metres)."""
        if self.pose_unit != "m":
            raise InvalidValueError(f"pose_unit: the poses are in {self.pose_unit}, not a length")
        return self.pose_rmse * 1e3

    @property
    def mean_rmse_sum(self) -> float:
        """The RMSE sum's mean over the episodes (rad)."""
        return float(self.rmse_sum.mean())


def _positive_int(name: str, value: Any) -> int:
    if isinstance(value, bool):
        raise InvalidValueError(f"{name}: expected an int >= 1, got {value!r}")
    try:
        v = operator.index(value)
    except TypeError:
        raise InvalidValueError(f"{name}: expected an int >= 1, got {value!r}") from None
    if v < 1:
        raise InvalidValueError(f"{name}: expected an int >= 1, got {value!r}")
    return v


def run_episodes(
    robot: Any,
    controller: JointController,
    episodes: int = 8,
    seed: int = 2024,
    reference: str = "random",
    perturb: Any = None,
    *,
    steps: int | None = None,
    num_threads: int = 1,
    bed: bool = False,
) -> EpisodeResults:
    """Runs ``controller`` on ``episodes`` episodes of ``robot`` at once and scores them.

    Args:
        robot: a robot name of :func:`masac.robots.available_robots` or a robot file.
        controller: one of this module's controllers (its ``control_mode`` picks the drives').
        episodes: episodes, run side by side (env ``i`` draws its reference from stream ``i``
            of ``seed``, as :func:`masac.robots.make_batch` does).
        seed: the episodes' seed (the results tables evaluate on 2024 and tune on others).
        reference: ``"random"``, ``"home"`` or a named path of the robot (the Delta's
            ``"adept"``, ``"circle"``, ``"figure_eight"``).
        perturb: the simulated robot's model error (a preset name or a dict of fields); the
            controller's model stays nominal.
        steps: control steps per episode (default: the robot file's ``episode_steps``).
        num_threads: threads spreading the episodes (see :func:`~masac.robots.make_batch`).
        bed: the robot's disturbance bed rocks its base (the Agile Eye's); the model-based
            controllers compensate it unless built with ``compensate_bed=False``.

    Same arguments, same results, bit for bit.
    """
    from masac.robots import make_batch

    if not isinstance(controller, JointController):
        raise InvalidValueError(
            f"controller: expected a controller of masac.robots.controllers, got {type(controller).__name__}"
        )
    episodes = _positive_int("episodes", episodes)
    if steps is not None:
        steps = _positive_int("steps", steps)
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise InvalidValueError(f"seed: expected an int >= 0, got {seed!r}")
    sim = make_batch(
        robot,
        num_envs=episodes,
        control_mode=controller.control_mode,
        reference=reference,
        seed=int(seed),
        perturb=perturb,
        num_threads=num_threads,
        bed=bed,
    )
    n = sim.episode_steps if steps is None else steps
    controller.reset(sim)
    for _ in range(n):
        sim.step(controller.command(sim))
    per_motor, pose = sim.tracking_rmse()
    return EpisodeResults(
        per_motor_rmse=per_motor,
        rmse_sum=per_motor.sum(axis=1),
        pose_rmse=pose,
        pose_unit=sim.pose_unit,
        failed=np.array(sim.failed, dtype=bool),
        failure_reasons=tuple(sim.failure_reasons),
        steps=n,
    )


class EnvPolicy:
    """A controller of this module driving a batch env (:class:`masac.envs.RobotBatchEnv` of a
    robot of :mod:`masac.robots`) through the learners' interface, ``predict(obs)``: it reads
    the env's simulator (the encoders and the references the observation shows, not the
    observation's numbers) and returns its command in action units (``command /
    env.action_scale``, clipped to [-1, 1]), so that the baselines run on exactly the episodes
    a learned policy is evaluated on. A robot whose episode starts again (``step_in_episode ==
    0``) has the controller's memory of it restarted.

    >>> from masac.envs import RobotBatchEnv
    >>> env = RobotBatchEnv(2, robot="delta", autoreset=False)
    >>> policy = EnvPolicy(PDGravity())
    >>> policy.bind(env); obs = env.reset(seed=0)
    >>> policy.predict(obs)[0].shape
    (2, 3, 1)
    """

    def __init__(self, controller: JointController, name: str | None = None):
        if not isinstance(controller, JointController):
            raise InvalidValueError(
                f"controller: expected a controller of masac.robots.controllers, got {type(controller).__name__}"
            )
        self.controller = controller
        self.name = name or controller.name
        self.env = None

    def bind(self, env) -> None:
        """Binds the controller to ``env``'s simulator (same control mode required)."""
        if getattr(env, "robot_name", "agile_eye") == "agile_eye" and not hasattr(env.sim, "dof"):
            raise InvalidValueError(
                "env: the Agile Eye's env has its own baselines (masac.controllers, "
                "masac.agents.pid); EnvPolicy drives the robots of masac.robots"
            )
        if env.control_mode != self.controller.control_mode:
            raise InvalidValueError(
                f"env: {type(self.controller).__name__} runs in {self.controller.control_mode} mode, "
                f"the env is in {env.control_mode} mode"
            )
        # A controller reading further ahead than the default sees no more than the env shows.
        ahead, shown = getattr(self.controller, "preview", PREVIEW), len(getattr(env, "preview", ()))
        if ahead > max(PREVIEW, shown):
            raise InvalidValueError(
                f"preview: {self.name} reads the reference up to t_(k+{ahead}), the env shows "
                f"{shown} samples ahead (build it with preview={ahead})"
            )
        self.env = env
        self.controller.robot = None  # bind anew: the env's simulator may be another one
        self.controller.reset(env.sim)

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        """``(actions, None)``: actions ``(num_envs, agents, act_dim)`` of the env's robots now
        (``observation`` only fixes the batch's size; the controller reads the simulator).
        ``episode_start``: the robots whose episode starts now (default: those the env counts
        at step 0; an env replaying its episodes says which)."""
        env = self.env
        if env is None:
            raise InvalidValueError("predict: call bind(env) first")
        starting = (
            env.step_in_episode == 0 if episode_start is None else np.asarray(episode_start, dtype=bool)
        )
        fresh = np.flatnonzero(starting)
        if fresh.size:
            self.controller.reset(env.sim, env_ids=fresh)
        u = self.controller.command(env.sim) / np.asarray(env.action_scale, dtype=np.float64)
        return np.clip(u, -1.0, 1.0).reshape(env.num_envs, env.num_agents, env.agent_act_dim), None


#: Computed torque whose fit reads the 10 samples ahead the learned recipes are shown (the
#: named ``computed-torque-preview``): the Delta's gains, tuned on training seeds by
#: ``scripts/delta_baselines.py`` (``results/delta/baselines.md``, "computed torque, preview 10":
#: 105 rad/s, damping ratio 0.7, the grid's fastest; 75-90 rad/s score within 0.4 %).
PREVIEW_CT_GAINS = {"kp": 11025.0, "kd": 147.0, "window": 30, "preview": MAX_PREVIEW}

#: The named baselines (``masac.training.BASELINES``, and ``computed-torque-preview`` of
#: ``PREVIEW_BASELINES``) of a robot of :mod:`masac.robots`: name -> a constructor of the
#: controller with its default gains.
NAMED_CONTROLLERS = {
    "pid-velocity": VelocityPID,
    "pid-torque": TorquePID,
    "pd-gravity": PDGravity,
    "computed-torque": ComputedTorque,
    "computed-torque-preview": functools.partial(ComputedTorque, **PREVIEW_CT_GAINS),
}
