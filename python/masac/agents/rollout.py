"""What the learning loop carries from one environment step to the next, and its form in a
checkpoint (from which the episodes in progress are replayed exactly on resuming)."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch


class Rollout:
    """What the learning loop carries from one step to the next: the observation, every
    robot's actions since its episode began (what :meth:`AgileEyeBatchEnv.restore_episode_state`
    replays on resuming), the returns of the episodes in progress and the log interval's sums."""

    def __init__(self, env, obs: np.ndarray):
        self.obs = obs
        self.actions = np.zeros((env.num_envs, env.episode_steps, env.num_agents, env.agent_act_dim))
        self.ep_returns = np.zeros(env.num_envs)
        self.finished: list[float] = []
        self.interval_reward = 0.0
        self.interval_steps = 0
        self.mark(env)

    def mark(self, env) -> None:
        """Remembers where the env's episodes stand, to notice if it was used in between."""
        self.where = (env.episode_id.copy(), env.step_in_episode.copy())

    def matches(self, env) -> bool:
        ids, steps = self.where
        return (
            env.num_envs == len(ids)
            and np.array_equal(env.episode_id, ids)
            and np.array_equal(env.step_in_episode, steps)
        )

    def to_state(self, env) -> dict[str, Any]:
        k = int(env.step_in_episode.max(initial=0))
        return {
            "env": env.episode_state(),
            "actions": torch.from_numpy(self.actions[:, :k].copy()),
            "ep_returns": self.ep_returns.tolist(),
            "finished": list(self.finished),
            "interval_reward": self.interval_reward,
            "interval_steps": self.interval_steps,
        }

    @classmethod
    def from_state(cls, env, s: dict[str, Any]) -> Rollout:
        actions = s["actions"].numpy()
        obs = env.restore_episode_state(s["env"], actions)
        ro = cls(env, obs)
        ro.actions[:, : actions.shape[1]] = actions
        ro.ep_returns[:] = s["ep_returns"]
        ro.finished = list(s["finished"])
        ro.interval_reward, ro.interval_steps = s["interval_reward"], s["interval_steps"]
        return ro
