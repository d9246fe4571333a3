"""Environments of the Agile Eye tracking task.

- :class:`AgileEyeParallelEnv`: PettingZoo ``ParallelEnv``, one agent per limb (``limb_0..2``);
- :class:`AgileEyeEnv`: Gymnasium ``Env``, one agent for all three motors
  (``gymnasium.make("masac/AgileEye-v0")``);
- :class:`AgileEyeVectorEnv`: Gymnasium ``VectorEnv`` backed by one batched simulator call
  (``gymnasium.make_vec("masac/AgileEye-v0", num_envs=16)``);
- :class:`AgileEyeBatchEnv`: the batched multi-agent env the learners use (arrays with an agent
  axis), on which the others are built;
- :func:`render_frame`, :func:`frame_of`, :func:`save_episode`: pictures (of a robot of a batch
  env) and GIF/MP4 episodes;
- :data:`TRUNCATION_REASONS`: the names of the integer ``truncation_reason`` codes of the infos.
"""

from __future__ import annotations

import gymnasium

from masac.envs.batch import TRUNCATION_REASONS, AgileEyeBatchEnv
from masac.envs.gym_env import AgileEyeEnv
from masac.envs.parallel import AgileEyeParallelEnv
from masac.envs.render import frame_of, render_frame, save_episode
from masac.envs.vector import AgileEyeVectorEnv

__all__ = [
    "TRUNCATION_REASONS",
    "AgileEyeBatchEnv",
    "AgileEyeEnv",
    "AgileEyeParallelEnv",
    "AgileEyeVectorEnv",
    "frame_of",
    "render_frame",
    "save_episode",
    "parallel_env",
]

if "masac/AgileEye-v0" not in gymnasium.registry:
    gymnasium.register(
        id="masac/AgileEye-v0",
        entry_point="masac.envs.gym_env:AgileEyeEnv",
        vector_entry_point="masac.envs.vector:AgileEyeVectorEnv",
    )


def parallel_env(**kwargs) -> AgileEyeParallelEnv:
    """PettingZoo-style constructor: ``masac.envs.parallel_env(render_mode=..., ...)``."""
    return AgileEyeParallelEnv(**kwargs)
