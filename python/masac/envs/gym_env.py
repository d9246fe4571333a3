"""``RobotEnv``: a parallel robot as a Gymnasium ``Env``, one agent commanding every motor
(``AgileEyeEnv`` by its default robot's name)."""

from __future__ import annotations

from typing import Any

import gymnasium as gym

from masac._arrays import as_f64
from masac.envs._render_mixin import HumanWindow, RenderingMixin
from masac.envs.batch import RobotBatchEnv
from masac.envs.spaces import action_box, observation_box
from masac.errors import InvalidValueError, ShapeError


class RobotEnv(RenderingMixin, gym.Env):
    """Observation ``(theta x dof, thetadot x dof, ref(t_k+1) x dof, ref(t_k+2) x dof, s_d)``
    (``paper`` mode: without the references; ``s_d`` the Agile Eye's bed angles and rates,
    nothing for the Delta), action ``[-1, 1]^dof``, reward the sum of the motors' rewards.
    Registered as ``gymnasium.make("masac/AgileEye-v0", ...)`` and
    ``gymnasium.make("masac/Delta-v0", ...)``; every keyword of
    :class:`~masac.envs.RobotBatchEnv` is accepted.

    The info holds the same numeric fields on every step: ``theta_ref_clean`` ``(dof,)``, the
    platform's pose and its clean reference ``(3,)`` (the Agile Eye: ``camera_euler`` and
    ``camera_euler_ref``; the Delta: ``platform_position`` and ``platform_position_ref``, in
    m) and ``truncation_reason`` (int: 0 while the episode runs, else a code of
    :data:`masac.envs.TRUNCATION_REASONS`).
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 25}

    def __init__(self, render_mode: str | None = None, **kwargs: Any):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise InvalidValueError(
                f"render_mode: expected one of {self.metadata['render_modes']}, got {render_mode!r}"
            )
        self.render_mode = render_mode
        # Gymnasium seeds through reset(seed=...): a seed given here seeds the first reset
        self._initial_seed = kwargs.pop("seed", None)
        self._batch = b = RobotBatchEnv(1, agents="single", autoreset=False, **kwargs)
        self.observation_space = observation_box(
            b.dof, len(b.reference_offsets), b.previous_action, dyn_dim=b.dyn_dim
        )
        self.action_space = action_box(b.dof)
        self._window = HumanWindow() if render_mode == "human" else None
        self._needs_reset = True

    def _info(self, reason: int = 0) -> dict[str, Any]:
        sim = self._batch.sim
        pose, pose_ref = (p[0].copy() for p in sim.task_pose())
        return {
            "theta_ref_clean": sim.theta_ref_clean[0].copy(),
            sim.task_pose_name: pose,
            sim.task_pose_name + "_ref": pose_ref,
            "truncation_reason": int(reason),
        }

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if seed is None:
            seed = self._initial_seed
        self._initial_seed = None
        super().reset(seed=seed)
        episode_seed = int(self.np_random.integers(2**62))
        obs = self._batch.reset(seed=episode_seed)[0, 0]
        self._needs_reset = False
        info = self._info()
        if self.render_mode == "human":
            self.render()
        return obs.copy(), info

    def step(self, action):
        if self._needs_reset:
            raise InvalidValueError("step: the episode is over (or never started); call reset()")
        a = as_f64("action", action)
        dof = self._batch.dof
        if a.shape != (dof,):
            raise ShapeError(f"action: expected shape ({dof},), got {a.shape}")
        obs, rew, term, trunc, binfo = self._batch.step(a.reshape(1, 1, dof))
        if trunc[0]:
            obs = binfo["final_obs"]
            self._needs_reset = True
        info = self._info(int(binfo["reason"][0]))
        if self.render_mode == "human":
            self.render()
        return obs[0, 0].copy(), float(rew[0, 0]), bool(term[0]), bool(trunc[0]), info


#: The Gymnasium env under the name of its default robot (the Agile Eye).
AgileEyeEnv = RobotEnv


def delta_env(render_mode: str | None = None, **kwargs: Any) -> RobotEnv:
    """``gymnasium.make("masac/Delta-v0", ...)``'s entry point: :class:`RobotEnv` of the Delta."""
    return RobotEnv(render_mode=render_mode, robot=kwargs.pop("robot", "delta"), **kwargs)
