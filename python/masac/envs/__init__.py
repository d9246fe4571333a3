"""Environments of the tracking task, for every robot of :mod:`masac.robots`.

- :class:`RobotParallelEnv` (alias :class:`AgileEyeParallelEnv`): PettingZoo ``ParallelEnv``,
  one agent per limb (``limb_0..``);
- :class:`RobotEnv` (alias :class:`AgileEyeEnv`): Gymnasium ``Env``, one agent for every motor
  (``gymnasium.make("masac/AgileEye-v0")``, ``gymnasium.make("masac/Delta-v0")``);
- :class:`RobotVectorEnv` (alias :class:`AgileEyeVectorEnv`): Gymnasium ``VectorEnv`` backed by
  one batched simulator call (``gymnasium.make_vec("masac/Delta-v0", num_envs=16)``);
- :class:`RobotBatchEnv` (alias :class:`AgileEyeBatchEnv`): the batched multi-agent env the
  learners use (arrays with an agent axis), on which the others are built;
- :func:`render_frame`, :func:`frame_of`, :func:`save_episode`: pictures (of a robot of a batch
  env) and GIF/MP4 episodes;
- :data:`TRUNCATION_REASONS`: the names of the integer ``truncation_reason`` codes of the infos.

Each class takes ``robot=`` (default: the Agile Eye); the ``AgileEye*`` names are the same
classes, kept for the paper's scripts and saved models.
"""

from __future__ import annotations

import gymnasium

from masac.envs.batch import TRUNCATION_REASONS, AgileEyeBatchEnv, RobotBatchEnv
from masac.envs.gym_env import AgileEyeEnv, RobotEnv
from masac.envs.parallel import AgileEyeParallelEnv, RobotParallelEnv
from masac.envs.render import frame_of, render_frame, save_episode
from masac.envs.vector import AgileEyeVectorEnv, RobotVectorEnv

__all__ = [
    "TRUNCATION_REASONS",
    "RobotBatchEnv",
    "RobotEnv",
    "RobotParallelEnv",
    "RobotVectorEnv",
    "AgileEyeBatchEnv",
    "AgileEyeEnv",
    "AgileEyeParallelEnv",
    "AgileEyeVectorEnv",
    "frame_of",
    "render_frame",
    "save_episode",
    "parallel_env",
]

#: the Gymnasium ids masac registers: id -> (entry point, vector entry point)
GYMNASIUM_IDS = {
    "masac/AgileEye-v0": ("masac.envs.gym_env:AgileEyeEnv", "masac.envs.vector:AgileEyeVectorEnv"),
    "masac/Delta-v0": ("masac.envs.gym_env:delta_env", "masac.envs.vector:delta_vector_env"),
}
for _id, (_entry, _vector) in GYMNASIUM_IDS.items():
    if _id not in gymnasium.registry:
        gymnasium.register(id=_id, entry_point=_entry, vector_entry_point=_vector)


def parallel_env(**kwargs) -> RobotParallelEnv:
    """PettingZoo-style constructor: ``masac.envs.parallel_env(render_mode=..., robot=..., ...)``."""
    return RobotParallelEnv(**kwargs)
