"""Classic baselines: PID controllers on the motor angles.

``VelocityPID`` is the paper's baseline: in velocity mode, each motor's speed command is
``omega_i = Kp e_i + Ki int e_i dt`` (paper: Kp = 30, Ki = 5), ``e_i = theta_ref_i(t_k+1) -
theta_i(t_k)``, the reference every controller is shown. ``TorquePID`` is the same idea in torque
mode, ``tau_i = Kp e_i + Ki int e_i dt - Kd thetadot_i``: the derivative acts on the measured
speed, not on the reference, whose IK noise a derivative would amplify (its gains are ours, tuned
on the training scenario's seeds, not the evaluation's). Both read the reference from the ``tracking`` observation and keep one integrator per
env and motor; they follow the learners' ``predict`` interface, so the evaluation treats them alike.
"""

from __future__ import annotations

import numpy as np

from masac.errors import InvalidValueError


class _PIDBase:
    control_mode = "torque"

    def __init__(self, env, kp: float, ki: float, kd: float = 0.0, integral_limit: float = 1.0):
        self.kp, self.ki, self.kd = float(kp), float(ki), float(kd)
        self.integral_limit = float(integral_limit)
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
        self._episode = env.episode_id.copy()

    def _split(self, obs: np.ndarray):
        """theta, thetadot, ref(t_k+1), ref(t_k+2) per motor, each (n, dof), from batch-env obs."""
        from masac.controllers.model_based import observed_signals

        s = observed_signals(self.env, obs)
        return s["theta"], s["thetadot"], s["ref_next"], s["preview"][:, 1]

    def predict(self, observation: np.ndarray, state=None, episode_start=None, deterministic: bool = True):
        """The learners' (Stable-Baselines3's) ``predict``: ``(actions, state)``, actions
        ``(batch, agents, act_dim)`` for the bound env's observations. The controller is
        deterministic whatever ``deterministic`` says; its integrators are its own state
        (``state`` is returned as given). They restart for robots that started a new episode
        (read from the env's episode ids) and where ``episode_start`` ``(batch,)`` is true."""
        obs = np.asarray(observation)
        theta, thetadot, ref1, _ = self._split(obs)
        new = self.env.episode_id != self._episode  # a robot started a new episode
        if episode_start is not None:
            new = new | np.asarray(episode_start, dtype=bool)
        self.integral[new] = 0.0
        self._episode = self.env.episode_id.copy()
        e = ref1 - theta
        self.integral = np.clip(self.integral + e * self.dt, -self.integral_limit, self.integral_limit)
        u = self.kp * e + self.ki * self.integral - self.kd * thetadot
        a = u / self.env.action_scale
        return np.clip(a, -1.0, 1.0).reshape(obs.shape[0], self.env.num_agents, -1), state


class VelocityPID(_PIDBase):
    """The paper's velocity-mode PI(D): motor speed commands (rad/s)."""

    control_mode = "velocity"

    def __init__(self, env, kp: float = 30.0, ki: float = 5.0, kd: float = 0.0, integral_limit: float = 1.0):
        super().__init__(env, kp, ki, kd, integral_limit)


class TorquePID(_PIDBase):
    """A torque-mode PID on each motor angle (N*m), derivative on the measured speed."""

    control_mode = "torque"

    def __init__(
        self, env, kp: float = 20.0, ki: float = 100.0, kd: float = 0.2, integral_limit: float = 0.05
    ):
        super().__init__(env, kp, ki, kd, integral_limit)
