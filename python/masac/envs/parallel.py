"""``RobotParallelEnv``: a parallel robot as a PettingZoo ``ParallelEnv``, one agent per limb
(``AgileEyeParallelEnv`` by its default robot's name)."""

from __future__ import annotations

import functools
from typing import Any

import numpy as np
from pettingzoo import ParallelEnv

from masac._arrays import as_f64
from masac.envs._render_mixin import HumanWindow, RenderingMixin
from masac.envs.batch import RobotBatchEnv
from masac.envs.spaces import action_box, observation_box
from masac.errors import InvalidValueError, NonFiniteError, ShapeError


class RobotParallelEnv(RenderingMixin, ParallelEnv):
    """One agent per motor, ``limb_0..limb_{dof-1}`` (three for the Agile Eye and the Delta);
    agent i commands motor i with an action in ``[-1, 1]``.

    Every keyword of :class:`~masac.envs.RobotBatchEnv` is accepted (``robot``,
    ``observation``, ``control_mode``, ``bed``, ``reference``, ``episode_steps``, ``reward``,
    ``reward_scale``, ``seed``, ``physics_dt``, ``control_period``). ``state()`` is the joint
    state for centralised critics (the single-agent observation of all the limbs).

    Infos of every agent hold the same numeric fields on every step (a client can preallocate
    them from the reset's infos): ``theta_ref_clean`` (float: its noise-free reference at the
    current instant), the platform's pose and its clean reference (arrays ``(3,)``; the Agile
    Eye: ``camera_euler`` and ``camera_euler_ref``, its camera-frame (yaw, pitch, roll); the
    Delta: ``platform_position`` and ``platform_position_ref``, in m) and ``truncation_reason``
    (int: 0 while the episode runs, else why it was truncated: 1 time limit, 2 position limit,
    3 numerical failure; names in :data:`masac.envs.TRUNCATION_REASONS`).
    """

    metadata = {
        "render_modes": ["human", "rgb_array"],
        "name": "agile_eye_v0",
        "is_parallelizable": True,
        "render_fps": 25,
    }

    def __init__(self, render_mode: str | None = None, **kwargs: Any):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise InvalidValueError(
                f"render_mode: expected one of {self.metadata['render_modes']}, got {render_mode!r}"
            )
        self.render_mode = render_mode
        self._batch = RobotBatchEnv(1, agents="per_limb", autoreset=False, **kwargs)
        b = self._batch
        self.metadata = {**self.metadata, "name": f"{b.robot_name}_v0"}
        self.possible_agents = [f"limb_{i}" for i in range(b.dof)]
        self.agents: list[str] = []
        refs = len(b.reference_offsets)
        self._obs_space = observation_box(1, refs, b.previous_action, dyn_dim=b.dyn_dim)
        self.state_space = observation_box(b.dof, refs, b.previous_action, dyn_dim=b.dyn_dim)
        self._act_space = action_box(1)
        self._window = HumanWindow() if render_mode == "human" else None
        self._needs_reset = True

    @functools.cache
    def observation_space(self, agent: str):
        return self._obs_space

    @functools.cache
    def action_space(self, agent: str):
        return self._act_space

    # -------------------------------------------------------------------------------------------
    def _infos(self, reason: int = 0) -> dict[str, dict[str, Any]]:
        sim = self._batch.sim
        ref_clean = sim.theta_ref_clean[0]
        pose, pose_ref = (p[0] for p in sim.task_pose())
        name = sim.task_pose_name
        out = {}
        for i, a in enumerate(self.possible_agents):
            out[a] = {
                "theta_ref_clean": float(ref_clean[i]),
                name: pose.copy(),
                name + "_ref": pose_ref.copy(),
                "truncation_reason": int(reason),
            }
        return out

    def reset(self, seed: int | None = None, options: dict | None = None):
        """Starts an episode. ``seed`` restarts the env's episode stream; without it the stream
        goes on (the next episode: a new reference, bed motion and initial state)."""
        obs = self._batch.reset(seed=seed)[0]
        self.agents = list(self.possible_agents)
        self._needs_reset = False
        if self.render_mode == "human":
            self.render()
        return {a: obs[i].copy() for i, a in enumerate(self.agents)}, self._infos()

    def _action_array(self, actions: dict) -> np.ndarray:
        if not isinstance(actions, dict):
            raise InvalidValueError(f"actions: expected a dict keyed by agent, got {type(actions).__name__}")
        missing = [a for a in self.agents if a not in actions]
        unknown = [a for a in actions if a not in self.possible_agents]
        if missing or unknown:
            raise InvalidValueError(f"actions: missing agents {missing}, unknown agents {unknown}")
        out = np.zeros((1, self._batch.dof, 1))
        for i, a in enumerate(self.possible_agents):
            x = as_f64(f"actions[{a!r}]", actions[a])
            if x.size != 1 or x.ndim > 1:
                raise ShapeError(f"actions[{a!r}]: expected shape (1,), got {x.shape}")
            if not np.isfinite(x).all():
                raise NonFiniteError(f"actions[{a!r}]: non-finite value {x.ravel()[0]}")
            out[0, i, 0] = x.ravel()[0]
        return out

    def step(self, actions: dict):
        if self._needs_reset:
            raise InvalidValueError("step: the episode is over (or never started); call reset()")
        obs, rew, term, trunc, info = self._batch.step(self._action_array(actions))
        reason = int(info["reason"][0])
        if trunc[0]:
            obs = info["final_obs"]
        agents = self.agents
        observations = {a: obs[0, i].copy() for i, a in enumerate(agents)}
        rewards = {a: float(rew[0, i]) for i, a in enumerate(agents)}
        terminations = {a: bool(term[0]) for a in agents}
        truncations = {a: bool(trunc[0]) for a in agents}
        infos = self._infos(reason)
        if trunc[0] or term[0]:
            self.agents = []
            self._needs_reset = True
        if self.render_mode == "human":
            self.render()
        return observations, rewards, terminations, truncations, infos

    def state(self) -> np.ndarray:
        p = self._batch.parts
        if p is None:
            raise InvalidValueError("state: call reset() first")
        o = p["obs"][0]  # (dof, 2 or 3): theta_i, thetadot_i[, last action_i]
        preview = p["ref"][0][:, 1:]  # (dof, P + H): the preview and the history
        parts = [o[:, 0], o[:, 1]] + [preview[:, k] for k in range(preview.shape[1])]
        parts += [o[:, 2]] if self._batch.previous_action else []
        parts += [p["dyn"][0]]
        return np.concatenate(parts).astype(np.float64)


#: The PettingZoo env under the name of its default robot (the Agile Eye).
AgileEyeParallelEnv = RobotParallelEnv
