"""``AgileEyeEnv``: the Agile Eye as a Gymnasium ``Env``, one agent commanding all three motors."""

from __future__ import annotations

from typing import Any

import gymnasium as gym

from masac import kinematics as kin
from masac._arrays import as_f64
from masac.envs._render_mixin import HumanWindow, RenderingMixin
from masac.envs.batch import AgileEyeBatchEnv
from masac.envs.spaces import action_box, observation_box
from masac.errors import InvalidValueError, ShapeError


class AgileEyeEnv(RenderingMixin, gym.Env):
    """Observation ``(theta x3, thetadot x3, ref(t_k+1) x3, ref(t_k+2) x3, bed angles, bed rates)``
    (``paper`` mode: without the references), action ``[-1, 1]^3``, reward the sum of the three
    motors' rewards. Registered as ``gymnasium.make("masac/AgileEye-v0", ...)``; every keyword of
    :class:`~masac.envs.AgileEyeBatchEnv` is accepted.

    The info holds the same numeric fields on every step: ``theta_ref_clean`` ``(3,)``,
    ``camera_euler`` and ``camera_euler_ref`` ``(3,)`` and ``truncation_reason`` (int: 0 while
    the episode runs, else a code of :data:`masac.envs.TRUNCATION_REASONS`).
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
        self._batch = AgileEyeBatchEnv(1, agents="single", autoreset=False, **kwargs)
        self.observation_space = observation_box(
            3, len(self._batch.reference_offsets), self._batch.previous_action
        )
        self.action_space = action_box(3)
        self._window = HumanWindow() if render_mode == "human" else None
        self._needs_reset = True

    def _info(self, reason: int = 0) -> dict[str, Any]:
        sim = self._batch.sim
        ref_clean = sim.theta_ref_clean[0].copy()
        info = {
            "theta_ref_clean": ref_clean,
            "camera_euler": kin.R_to_camera_euler(sim.platform_R[0]),
            "camera_euler_ref": kin.R_to_camera_euler(kin.fk(ref_clean)),
            "truncation_reason": int(reason),
        }
        return info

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
        if a.shape != (3,):
            raise ShapeError(f"action: expected shape (3,), got {a.shape}")
        obs, rew, term, trunc, binfo = self._batch.step(a.reshape(1, 1, 3))
        if trunc[0]:
            obs = binfo["final_obs"]
            self._needs_reset = True
        info = self._info(int(binfo["reason"][0]))
        if self.render_mode == "human":
            self.render()
        return obs[0, 0].copy(), float(rew[0, 0]), bool(term[0]), bool(trunc[0]), info
