"""Model-based torque controllers: PD with gravity compensation, and computed torque.

These are the controllers a parallel-robot lab would run, and the baselines a learned torque
controller has to beat. Both use the robot's closed-form dynamics
(:mod:`masac.robots.agile_eye.dynamics`) of a *model* robot: the nominal one unless told
otherwise. When the simulated robot is perturbed
(``perturb=`` on the envs, ``masac evaluate --perturb``) they keep their model, which is how
model error reaches them.

- :class:`PDGravity`: ``tau = Kp e - Kd thetadot + g(theta, bed)``, ``e = theta_ref(t_{k+1}) -
  theta(t_k)`` against the reference the controller is shown (IK noise included), and the
  holding torques ``g`` in the bed's current orientation (from the observed bed angles).
- :class:`ComputedTorque`: ``tau = M(theta) (a_ff + Kp e + Kd edot) + h(theta, thetadot, bed)``:
  the model cancels the robot's dynamics and imposes ``edd + Kd edot + Kp e = 0`` on the error.
  The reference's position, velocity and acceleration come from a
  :class:`~masac.controllers.reference_filter.ReferenceFilter` of the samples shown so far (a
  quadratic fit over the last ``window`` samples shown, up to the preview's ``t_{k+2}``,
  evaluated at ``t_k``, the instant of the measured state it is compared with), and the bed's
  accelerations from the step-to-step change of its observed rates. With ``preview=10`` on an
  env that shows 10 samples ahead (the named ``computed-torque-preview``, the view the learned
  recipes have) the window reaches ``t_{k+10}``: centred on ``t_k``, the fit loses its lag.
- :class:`PredictiveComputedTorque`: computed torque for a known actuation delay: the law is
  applied at the state the nominal model predicts for the instant the command starts to act
  (:func:`predict_motion` under the commands still pending), a Smith-predictor-style forward
  step.

All read only the tracking observation (motor angles and speeds as measured, the reference
preview, the bed state) and follow the learners' ``predict`` interface, so the evaluation treats
them like any other controller. Their default gains were tuned on training seeds 0 and 1 (8
episodes each; never the evaluation seed) with ``scripts/tune_controllers.py``, whose docstring
states the search ranges (results in ``results/model_based/tuning.md``): PD + gravity kp = 20,
kd = 0.22 (0.0063 rad on those episodes); computed torque kp = 3600, kd = 120 (natural frequency
60 rad/s, critically damped, the grid's fastest), window = 20 (0.0035 rad). Faster loops track
the nominal robot better still, up to the 10 ms control period's stability limit (``kd * dt``
near 2): 120 rad/s at damping 0.7 (kp = 14400, kd = 168, window 30) gives 0.0028 on those
episodes and 0.0029 on the evaluation's, 140 rad/s already 0.0066; the published baseline keeps 60 rad/s,
whose figure (0.0036) every table quotes. ``computed-torque-preview`` (:data:`PREVIEW_CT_GAINS`)
was tuned on a grid up to that limit. The same controllers tuned for model error are in
:mod:`masac.controllers.robust_gains`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from masac.controllers.reference_filter import ReferenceFilter
from masac.errors import InvalidValueError
from masac.robots.agile_eye.dynamics import RobotModel


def observed_signals(env, obs: np.ndarray) -> dict[str, np.ndarray]:
    """The tracking observation of a batch env, split per robot (:meth:`~masac.envs.
    RobotBatchEnv.decompose`): ``theta``, ``thetadot``, the reference of ``t_{k+1}``
    (``ref_next``), each ``(n, dof)``, the whole preview ``t_{k+1}``, ``t_{k+2}``, ...
    (``preview``, ``(n, P, dof)``), and the bed's angles and rates ``bed`` ``(n, 6)``."""
    parts = env.decompose(obs)
    return {
        "theta": parts["theta"],
        "thetadot": parts["thetadot"],
        "ref_next": parts["reference"][:, 0],
        "preview": parts["reference"][:, : len(env.preview)],
        "bed": parts["s_d"],
    }


def check_preview_has_window(window, preview) -> None:
    """A controller whose reference filter is optional (``window=None``: none) reads
    ``preview`` only through it: a ``preview`` other than the default 2 without a ``window`` is
    an ``InvalidValueError`` naming ``preview``."""
    if window is None and preview != 2:
        raise InvalidValueError(
            f"preview: read only by the filter, give window= too (got preview={preview!r})"
        )


def shown_preview(env, preview) -> int:
    """``preview``, checked against the samples ``env`` shows ahead: an int from 2 to the
    env's preview (``InvalidValueError`` naming ``preview`` otherwise)."""
    shown = len(env.preview)
    is_int = isinstance(preview, (int, np.integer)) and not isinstance(preview, bool)
    if not is_int or not 2 <= preview <= shown:
        hint = " (build the env with a longer preview=)" if is_int and preview > shown else ""
        raise InvalidValueError(
            f"preview: expected an int from 2 to the env's preview ({shown}), got {preview!r}{hint}"
        )
    return int(preview)


class _ModelBased:
    """Binding to an env, episode bookkeeping and the ``predict`` interface."""

    control_mode = "torque"

    def __init__(self, env, robot: Any = None):
        self.model = RobotModel(robot)
        self.bind(env)

    def bind(self, env) -> None:
        """Attaches the controller to a batch env (its period, limits and episode counters)."""
        if env.observation != "tracking":
            raise InvalidValueError(
                f"env: {type(self).__name__} needs the reference: use observation='tracking'"
            )
        if env.control_mode != "torque":
            raise InvalidValueError(
                f"env: {type(self).__name__} runs in torque mode, the env is in {env.control_mode} mode"
            )
        self.env = env
        self.dt = env.sim.control_period
        self._episode = np.full(env.num_envs, -1, dtype=np.int64)
        self._restart(np.ones(env.num_envs, dtype=bool))

    def _restart(self, mask: np.ndarray) -> None:
        """Forgets what robots in ``mask`` remembered of their last episode."""

    def predict(self, observation: np.ndarray, state=None, episode_start=None, deterministic: bool = True):
        """The learners' (Stable-Baselines3's) ``predict``: ``(actions, state)``, actions
        ``(batch, agents, act_dim)`` in ``[-1, 1]`` (torques over ``torque_limit``) for the
        bound env's observations. Deterministic whatever ``deterministic`` says; ``state`` is
        returned as given; the controller's own memory restarts for robots that started a new
        episode (from the env's episode ids) and where ``episode_start`` is true."""
        obs = np.asarray(observation, dtype=np.float64)
        new = self.env.episode_id != self._episode
        if episode_start is not None:
            new = new | np.asarray(episode_start, dtype=bool)
        if new.any():
            self._restart(new)
        self._episode = self.env.episode_id.copy()
        tau = self.torques(observed_signals(self.env, obs), new)
        a = tau / self.env.action_scale
        return np.clip(a, -1.0, 1.0).reshape(obs.shape[0], self.env.num_agents, -1), state

    def torques(self, s: dict[str, np.ndarray], new: np.ndarray) -> np.ndarray:
        raise NotImplementedError


class PDGravity(_ModelBased):
    """PD on each motor angle plus the model's gravity compensation (N m).

    Args:
        env: a tracking-observation, torque-mode :class:`~masac.envs.AgileEyeBatchEnv`.
        kp: proportional gain (N m / rad).
        kd: derivative gain on the measured motor speed (N m s / rad).
        window: None (the default, the published baseline): the error is taken against the
            reference of ``t_{k+1}`` as shown; an int (>= 3): against the position at
            ``t_{k+1}`` of a :class:`~masac.controllers.reference_filter.ReferenceFilter` over
            the last ``window`` samples shown (computed torque's filter), which averages the
            IK noise away.
        preview: with ``window``, samples of the env's preview the filter reads (as
            :class:`ComputedTorque`'s; default 2).
        robot: the model's robot description (``None``: the nominal robot).
    """

    def __init__(
        self,
        env,
        kp: float = 20.0,
        kd: float = 0.22,
        window: int | None = None,
        robot: Any = None,
        *,
        preview: int = 2,
    ):
        check_preview_has_window(window, preview)
        self.kp, self.kd, self.window, self.preview = float(kp), float(kd), window, preview
        extra = ("" if window is None else f", window={window}") + (
            "" if preview == 2 else f", preview={preview}"
        )
        self.name = f"PD+gravity(kp={kp:g}, kd={kd:g}{extra})"
        super().__init__(env, robot)

    def bind(self, env) -> None:
        if self.window is not None:
            ahead = shown_preview(env, self.preview)
            self.filter = ReferenceFilter(env.num_envs, env.sim.control_period, self.window, ahead=ahead)
        super().bind(env)

    def _restart(self, mask):
        if self.window is not None:
            self.filter.restart(mask)

    def torques(self, s, new):
        g = self.model.gravity(s["theta"], s["bed"])
        ref = s["ref_next"] if self.window is None else self.filter.update(s["preview"])[0]
        return self.kp * (ref - s["theta"]) - self.kd * s["thetadot"] + g


#: the preview ``computed-torque-preview`` reads (and the env it runs on shows): 10 samples,
#: the learned recipes' ``env.preview``
PREVIEW_CT_SAMPLES = 10
#: ``computed-torque-preview``'s gains and window, tuned on training seeds 0 and 1 like
#: computed torque's (``scripts/tune_controllers.py --controllers computed-torque-preview``,
#: ``results/model_based/tuning.md``)
PREVIEW_CT_GAINS = {"kp": 14400.0, "kd": 168.0, "window": 30, "preview": PREVIEW_CT_SAMPLES}


class ComputedTorque(_ModelBased):
    """Computed torque (inverse dynamics) with a filtered reference feed-forward (N m).

    Args:
        env: a tracking-observation, torque-mode :class:`~masac.envs.AgileEyeBatchEnv`.
        kp, kd: the error dynamics' gains (1/s^2, 1/s): ``edd + kd edot + kp e = 0``.
        window: samples of the reference fitted by the feed-forward's filter.
        preview: samples of the env's preview the filter reads (``t_{k+1}`` .. ``t_{k+preview}``;
            default 2, which every env shows: the published baseline). With the env's whole
            preview (``preview=10`` on an env with ``preview=10``, the named
            ``computed-torque-preview``) the fit has samples on both sides of ``t_k`` and no
            longer lags the reference.
        robot: the model's robot description (``None``: the nominal robot).
    """

    def __init__(
        self,
        env,
        kp: float = 3600.0,
        kd: float = 120.0,
        window: int = 20,
        robot: Any = None,
        *,
        preview: int = 2,
    ):
        self.kp, self.kd, self.window, self.preview = float(kp), float(kd), int(window), preview
        self.name = f"computed torque(kp={kp:g}, kd={kd:g}, window={window}" + (
            ")" if preview == 2 else f", preview={preview})"
        )
        super().__init__(env, robot)

    def bind(self, env) -> None:
        dt = env.sim.control_period
        # the reference at t_k, the instant of the measured state it is compared with
        self.filter = ReferenceFilter(
            env.num_envs, dt, self.window, at=-dt, ahead=shown_preview(env, self.preview)
        )
        self._last_bed = np.zeros((env.num_envs, 6))
        super().bind(env)

    def _restart(self, mask):
        self.filter.restart(mask)
        self._bed_fresh = mask.copy()

    def torques(self, s, new):
        pos, vel, acc = self.filter.update(s["preview"])
        bed9 = self._bed_with_accelerations(s["bed"])
        theta, thetadot = s["theta"], s["thetadot"]
        a_des = acc + self.kp * (pos - theta) + self.kd * (vel - thetadot)
        return self.model.inverse_dynamics(theta, thetadot, a_des, bed9)

    def _bed_with_accelerations(self, bed: np.ndarray) -> np.ndarray:
        """``(n, 9)``: the observed bed state and its accelerations, from the step-to-step
        change of its observed rates (zero on a robot's first step)."""
        bed_acc = (bed[:, 3:] - self._last_bed[:, 3:]) / self.dt
        bed_acc[self._bed_fresh] = 0.0
        self._bed_fresh[:] = False
        self._last_bed = bed.copy()
        return np.concatenate([bed, bed_acc], axis=1)


def predict_motion(
    model: RobotModel,
    theta: np.ndarray,
    thetadot: np.ndarray,
    tau: np.ndarray,
    bed9: np.ndarray,
    duration: float,
    substeps: int = 2,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The motor angles and speeds ``duration`` seconds ahead under the torques ``tau``, held,
    by the model's forward dynamics (classic Runge-Kutta, ``substeps`` steps), with the bed
    moving at constant acceleration from ``bed9`` (angles, rates, accelerations, ``(n, 9)``).

    Returns ``(theta, thetadot, bed9)`` at the end of the interval, each ``(n, 3)`` and
    ``(n, 9)``. This is the forward step of a Smith predictor: where the model says the robot
    will be when a command issued now starts to act."""
    h = duration / substeps

    def bed_at(t: float) -> np.ndarray:
        angles = bed9[:, :3] + bed9[:, 3:6] * t + 0.5 * bed9[:, 6:] * t * t
        return np.concatenate([angles, bed9[:, 3:6] + bed9[:, 6:] * t, bed9[:, 6:]], axis=1)

    def accel(q, qd, t):
        return model.forward_dynamics(q, qd, tau, bed_at(t))

    q, qd = np.array(theta, dtype=np.float64), np.array(thetadot, dtype=np.float64)
    for i in range(substeps):
        t = i * h
        k1q, k1v = qd, accel(q, qd, t)
        k2q, k2v = qd + 0.5 * h * k1v, accel(q + 0.5 * h * k1q, qd + 0.5 * h * k1v, t + 0.5 * h)
        k3q, k3v = qd + 0.5 * h * k2v, accel(q + 0.5 * h * k2q, qd + 0.5 * h * k2v, t + 0.5 * h)
        k4q, k4v = qd + h * k3v, accel(q + h * k3q, qd + h * k3v, t + h)
        q = q + h / 6.0 * (k1q + 2 * k2q + 2 * k3q + k4q)
        qd = qd + h / 6.0 * (k1v + 2 * k2v + 2 * k3v + k4v)
    return q, qd, bed_at(duration)


class PredictiveComputedTorque(ComputedTorque):
    """Computed torque for a known actuation delay, on a predicted state (N m).

    With ``delay`` control periods of actuation delay the motors act, during step ``k``, on the
    command of step ``k - delay``: a command issued at ``t_k`` acts from ``t_{k+delay}`` on.
    This controller keeps the torques it has commanded but the motors have not yet received
    (clipped to the torque limit, as the motors get them; zero before an episode's first
    command, as the simulator applies), integrates the nominal model under them from the
    measured state (:func:`predict_motion`, one control period per pending command), and applies
    the computed-torque law at the predicted state of ``t_{k+delay}`` against the filtered
    reference of that instant: the textbook delay compensation (a Smith-predictor-style forward
    step). It cancels the delay exactly when the model is right and the delay is the one it was
    told; on a robot without delay it acts ``delay`` periods early.

    Args:
        env, kp, kd, window, preview, robot: as :class:`ComputedTorque` (the same defaults).
        delay: control periods of actuation delay compensated (an int >= 1).
    """

    def __init__(
        self,
        env,
        kp: float = 3600.0,
        kd: float = 120.0,
        window: int = 20,
        delay: int = 1,
        robot: Any = None,
        *,
        preview: int = 2,
    ):
        if isinstance(delay, bool) or not isinstance(delay, (int, np.integer)) or delay < 1:
            raise InvalidValueError(f"delay: expected an int >= 1 (control periods), got {delay!r}")
        self.delay = int(delay)
        super().__init__(env, kp=kp, kd=kd, window=window, preview=preview, robot=robot)
        self.name = f"predictive computed torque(kp={kp:g}, kd={kd:g}, window={window}, delay={delay})"

    def bind(self, env) -> None:
        dt = env.sim.control_period
        ahead = shown_preview(env, self.preview)
        self.filter = ReferenceFilter(env.num_envs, dt, self.window, at=(self.delay - 1) * dt, ahead=ahead)
        self._last_bed = np.zeros((env.num_envs, 6))
        self._pending = np.zeros((self.delay, env.num_envs, env.dof))  # oldest first
        _ModelBased.bind(self, env)

    def _restart(self, mask):
        super()._restart(mask)
        self._pending[:, mask] = 0.0

    def torques(self, s, new):
        pos, vel, acc = self.filter.update(s["preview"])
        theta, thetadot = s["theta"], s["thetadot"]
        bed9 = self._bed_with_accelerations(s["bed"])
        for tau in self._pending:
            theta, thetadot, bed9 = predict_motion(self.model, theta, thetadot, tau, bed9, self.dt)
        a_des = acc + self.kp * (pos - theta) + self.kd * (vel - thetadot)
        tau = self.model.inverse_dynamics(theta, thetadot, a_des, bed9)
        limit = self.env.action_scale
        self._pending = np.concatenate([self._pending[1:], np.clip(tau, -limit, limit)[None]])
        return tau
