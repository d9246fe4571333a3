"""``RobotVectorEnv``: a Gymnasium ``VectorEnv`` of single-agent parallel robots, one Rust call per
step for all of them (no Python loop over envs); ``AgileEyeVectorEnv`` by its default robot's
name.

Autoreset mode: ``SAME_STEP`` (``metadata["autoreset_mode"]``). When a robot's episode ends, the
observation returned for it is the first of its next episode; the last observation of the ended
episode is in ``infos["final_obs"]`` (with the mask ``infos["_final_obs"]``), which is what an
off-policy learner stores as the next observation. ``infos["truncation_reason"]`` holds every
robot's reason code on every step (0: running; see :data:`masac.envs.TRUNCATION_REASONS`).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from masac.envs.batch import RobotBatchEnv
from masac.envs.render import frame_of
from masac.envs.spaces import action_box, observation_box


class RobotVectorEnv(VectorEnv):
    """``num_envs`` single-agent robots; keywords as :class:`~masac.envs.RobotBatchEnv`
    (``robot="delta"`` for the Delta: ``gymnasium.make_vec("masac/Delta-v0", num_envs=16)``)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 25, "autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(self, num_envs: int = 1, render_mode: str | None = None, **kwargs: Any):
        self._batch = b = RobotBatchEnv(num_envs, agents="single", autoreset=True, **kwargs)
        self.num_envs = int(num_envs)
        self.render_mode = render_mode
        self.single_observation_space = observation_box(
            b.dof, len(b.reference_offsets), b.previous_action, dyn_dim=b.dyn_dim
        )
        self.single_action_space = action_box(b.dof)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        self._np_random_seed = seed
        obs = self._batch.reset(seed=seed)[:, 0]
        return obs.copy(), {}

    def step(self, actions):
        dof = self._batch.dof
        a = (
            np.asarray(actions, dtype=np.float64).reshape(self.num_envs, 1, dof)
            if np.shape(actions) == (self.num_envs, dof)
            else actions
        )
        obs, rew, term, trunc, binfo = self._batch.step(a)
        infos: dict[str, Any] = {
            "truncation_reason": binfo["reason"].astype(np.int64),
            "_truncation_reason": np.ones(self.num_envs, bool),
        }
        if "final_obs" in binfo:
            final = np.zeros((self.num_envs, self._batch.agent_obs_dim))
            final[binfo["done_ids"]] = binfo["final_obs"][:, 0]
            mask = np.zeros(self.num_envs, bool)
            mask[binfo["done_ids"]] = True
            infos["final_obs"] = final
            infos["_final_obs"] = mask
        return obs[:, 0].copy(), rew[:, 0].copy(), term.copy(), trunc.copy(), infos

    def render(self):
        return frame_of(self._batch, 0) if self.render_mode == "rgb_array" else None


#: The vector env under the name of its default robot (the Agile Eye).
AgileEyeVectorEnv = RobotVectorEnv


def delta_vector_env(num_envs: int = 1, render_mode: str | None = None, **kwargs: Any) -> RobotVectorEnv:
    """``gymnasium.make_vec("masac/Delta-v0", ...)``'s entry point: the Delta's vector env."""
    return RobotVectorEnv(num_envs, render_mode=render_mode, robot=kwargs.pop("robot", "delta"), **kwargs)
