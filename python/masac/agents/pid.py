"""Classic baselines: PID controllers on the motor angles.

``VelocityPID`` is the paper's baseline: in velocity mode, each motor's speed command is
``omega_i = Kp e_i + Ki int e_i dt`` (paper: Kp = 30, Ki = 5), ``e_i = theta_ref_i(t_k+1) -
theta_i(t_k)``, the reference every controller is shown. ``TorquePID`` is the same idea in torque
mode, ``tau_i = Kp e_i + Ki int e_i dt - Kd thetadot_i``: the derivative acts on the measured
speed, not on the reference, whose IK noise a derivative would amplify (its gains are ours, tuned
on the training scenario's seeds, not the evaluation's).

``TorquePID(env, window=..., preview=...)`` takes its error against a
:class:`~masac.controllers.reference_filter.ReferenceFilter` of the samples shown instead
(their quadratic fit, evaluated at ``t_k``, the instant of the measured state) and damps the
error's rate, ``tau_i = Kp e_i + Ki int e_i dt + Kd (v_ref_i - thetadot_i)``, ``v_ref`` the
fit's velocity: the same three gains and still no model, with the reference's noise averaged
away and its velocity fed forward. On an env with ``preview=10`` and the filter reading all of
it (the named ``pid-torque-preview``, :data:`PREVIEW_PID_GAINS`) the fit has samples on both
sides of ``t_k`` and does not lag, and the integral's fast gain takes up the gravity and inertia
torques a model would have supplied.

Both read the reference from the ``tracking`` observation and keep one integrator per env and
motor; they follow the learners' ``predict`` interface, so the evaluation treats them alike.
"""

from __future__ import annotations

import numpy as np

from masac.errors import InvalidValueError


class _PIDBase:
    control_mode = "torque"

    def __init__(self, env, kp: float, ki: float, kd: float = 0.0, integral_limit: float | None = 1.0):
        self.kp, self.ki, self.kd = float(kp), float(ki), float(kd)
        self.integral_limit = None if integral_limit is None else float(integral_limit)
        self.name = f"{type(self).__name__}(kp={kp:g}, ki={ki:g}" + (f", kd={kd:g})" if kd else ")")
        self.bind(env)

    def bind(self, env) -> None:
        """Attaches the controller to a (batch) env: its period, limits and episode counters."""
        if env.observation != "tracking":
            raise InvalidValueError("env: a PID needs the reference: use observation='tracking'")
        if env.control_mode != self.control_mode:
            raise InvalidValueError(
                f"env: {type(self).__name__} runs in {self.control_mode} mode, "
                f"the env is in {env.control_mode} mode"
            )
        self.env = env
        self.dt = env.sim.control_period
        self.integral = np.zeros((env.num_envs, env.dof))
        if self.integral_limit is not None:
            self._integral_bound = self.integral_limit
        else:  # anti-windup: the integral term within the drive's limit (torque or speed)
            self._integral_bound = np.asarray(env.action_scale) / self.ki if self.ki else 0.0
        self._episode = env.episode_id.copy()

    def _error(self, s: dict[str, np.ndarray], new: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(e, edot)`` per motor from the observed signals (:func:`~masac.controllers.
        model_based.observed_signals`): the error against the reference of ``t_{k+1}`` as shown
        and, for the derivative term, minus the measured speed; ``new`` marks the robots that
        started an episode."""
        return s["ref_next"] - s["theta"], -s["thetadot"]

    def predict(self, observation: np.ndarray, state=None, episode_start=None, deterministic: bool = True):
        """The learners' (Stable-Baselines3's) ``predict``: ``(actions, state)``, actions
        ``(batch, agents, act_dim)`` for the bound env's observations. The controller is
        deterministic whatever ``deterministic`` says; its integrators are its own state
        (``state`` is returned as given). They restart for robots that started a new episode
        (read from the env's episode ids) and where ``episode_start`` ``(batch,)`` is true."""
        from masac.controllers.model_based import observed_signals

        obs = np.asarray(observation)
        new = self.env.episode_id != self._episode  # a robot started a new episode
        if episode_start is not None:
            new = new | np.asarray(episode_start, dtype=bool)
        self.integral[new] = 0.0
        self._episode = self.env.episode_id.copy()
        e, edot = self._error(observed_signals(self.env, obs), new)
        self.integral = np.clip(self.integral + e * self.dt, -self._integral_bound, self._integral_bound)
        u = self.kp * e + self.ki * self.integral + self.kd * edot
        a = u / self.env.action_scale
        return np.clip(a, -1.0, 1.0).reshape(obs.shape[0], self.env.num_agents, -1), state


class VelocityPID(_PIDBase):
    """The paper's velocity-mode PI(D): motor speed commands (rad/s)."""

    control_mode = "velocity"

    def __init__(self, env, kp: float = 30.0, ki: float = 5.0, kd: float = 0.0, integral_limit: float = 1.0):
        super().__init__(env, kp, ki, kd, integral_limit)


class TorquePID(_PIDBase):
    """A torque-mode PID on each motor angle (N*m), derivative on the measured speed; no model.

    Args:
        env: a tracking-observation, torque-mode :class:`~masac.envs.AgileEyeBatchEnv`.
        kp: proportional gain (N m / rad).
        ki: integral gain (N m / (rad s)).
        kd: derivative gain (N m s / rad).
        integral_limit: bound of the integral (rad s); ``None``: its term stays within the
            torque limit (``torque_limit / ki``, anti-windup).
        window: ``None`` (the default, the published ``pid-torque``): the error is taken
            against the reference of ``t_{k+1}`` as shown and the derivative acts on the
            measured speed; an int (>= 3): against the position at ``t_k`` of a
            :class:`~masac.controllers.reference_filter.ReferenceFilter` over the last
            ``window`` samples shown, the derivative on the fit's velocity minus the measured
            speed.
        preview: with ``window``, samples of the env's preview the filter reads (default 2, the
            shortest preview every env shows; 10 for ``pid-torque-preview``).
    """

    control_mode = "torque"

    def __init__(
        self,
        env,
        kp: float = 20.0,
        ki: float = 100.0,
        kd: float = 0.2,
        integral_limit: float | None = 0.05,
        window: int | None = None,
        *,
        preview: int = 2,
    ):
        from masac.controllers.model_based import check_preview_has_window

        check_preview_has_window(window, preview)
        self.window, self.preview = window, preview
        super().__init__(env, kp, ki, kd, integral_limit)
        if window is not None:  # the filter's settings join the gains in the name
            extra = f", window={window}" + ("" if preview == 2 else f", preview={preview}")
            self.name = f"{self.name[:-1]}{extra})"

    def bind(self, env) -> None:
        super().bind(env)
        if self.window is not None:
            from masac.controllers.model_based import shown_preview
            from masac.controllers.reference_filter import ReferenceFilter

            ahead = shown_preview(env, self.preview)
            # evaluated at t_k (``at`` counts from t_{k+1}), the instant of the measured state
            self.filter = ReferenceFilter(env.num_envs, self.dt, self.window, ahead=ahead, at=-self.dt)

    def _error(self, s, new):
        if self.window is None:
            return super()._error(s, new)
        self.filter.restart(new)
        r, v, _ = self.filter.update(s["preview"])
        return r - s["theta"], v - s["thetadot"]


#: ``pid-torque-preview``'s gains and window, tuned on training seeds 0 and 1
#: (``scripts/tune_controllers.py --controllers pid-torque-preview``,
#: ``results/model_based/tuning.md``); its filter reads the whole preview of 10 that
#: ``computed-torque-preview``'s env shows (``PREVIEW_CT_SAMPLES``), and its integral is bounded
#: so that its term stays within the torque limit (anti-windup)
PREVIEW_PID_GAINS = {
    "kp": 15.0,
    "ki": 1400.0,
    "kd": 0.22,
    "integral_limit": None,
    "window": 30,
    "preview": 10,
}
#: ``pd-torque-preview``: the same filter without the integral (a PD on the fit, its velocity fed
#: forward), the base of the model-free residual recipe ``pd-preview-residual``, which learns the
#: gravity and inertia torques the integral would take up; kp and kd tuned on training seeds 0
#: and 1 (``scripts/tune_controllers.py --controllers pd-torque-preview``; kp = 60 and above
#: oscillate)
PREVIEW_PD_GAINS = {"kp": 40.0, "ki": 0.0, "kd": 0.2, "window": 30, "preview": 10}
