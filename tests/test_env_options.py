"""The batch env's learning-side options: a longer reference preview, and residual control."""

import numpy as np
import pytest
from masac.agents.pid import TorquePID
from masac.buffer import EAConfig
from masac.envs import AgileEyeBatchEnv, AgileEyeParallelEnv
from masac.errors import InvalidValueError
from masac.evaluation import evaluate


class Zero:
    """A policy that adds nothing."""

    def __init__(self, env):
        self.env = env

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        return np.zeros((self.env.num_envs, self.env.num_agents, self.env.agent_act_dim)), state


def test_a_longer_preview_shows_the_next_references_as_measured():
    env = AgileEyeBatchEnv(num_envs=2, seed=0, preview=5)
    obs = env.reset(seed=1)
    assert obs.shape == (2, 3, 2 + 5 + 6)
    window = env.sim.reference_window([1, 2, 3, 4, 5])  # (n, 5, 3), IK noise included
    np.testing.assert_array_equal(obs[:, :, 2:7], window.transpose(0, 2, 1))
    single = AgileEyeBatchEnv(num_envs=2, seed=0, preview=5, agents="single")
    assert single.reset(seed=1).shape == (2, 1, 3 * 7 + 6)


def test_residual_control_with_zero_actions_is_the_torque_pid():
    kw = dict(num_envs=3, autoreset=False, episode_steps=300, seed=0)
    res = AgileEyeBatchEnv(residual="torque-pid", **kw)
    plain = AgileEyeBatchEnv(**kw)
    a = evaluate(Zero(res), res, seed=5)
    b = evaluate(TorquePID(plain), plain, seed=5)
    np.testing.assert_array_equal(a.rmse, b.rmse)
    # and the agents' actions do act, within their share of the torque range
    res.reset(seed=5)
    plain.reset(seed=5)
    before = res.sim.theta.copy()
    res.step(np.ones((3, 3, 1)))
    pid, _ = TorquePID(plain).predict(plain.reset(seed=5))
    plain.step(np.clip(pid + 0.2, -1, 1))
    np.testing.assert_array_equal(res.sim.theta, plain.sim.theta)
    assert not np.array_equal(before, res.sim.theta)


def test_residual_control_refuses_what_it_cannot_do():
    with pytest.raises(InvalidValueError, match="residual"):
        AgileEyeBatchEnv(num_envs=1, residual="torque-pid", control_mode="velocity")
    with pytest.raises(InvalidValueError, match="residual"):
        AgileEyeBatchEnv(num_envs=1, residual="pd")
    with pytest.raises(InvalidValueError, match="ea"):
        AgileEyeBatchEnv(num_envs=1, residual="torque-pid").make_buffer(100, ea=EAConfig())
    with pytest.raises(InvalidValueError, match="preview"):
        AgileEyeBatchEnv(num_envs=1, preview=1)
    with pytest.raises(InvalidValueError, match="residual_scale"):
        AgileEyeBatchEnv(num_envs=1, residual="torque-pid", residual_scale=0)


def test_the_pettingzoo_env_takes_the_options():
    from pettingzoo.test import parallel_api_test

    env = AgileEyeParallelEnv(preview=4, residual="torque-pid", episode_steps=50)
    obs, _ = env.reset(seed=0)
    assert {k: v.shape for k, v in obs.items()} == {f"limb_{i}": (2 + 4 + 6,) for i in range(3)}
    parallel_api_test(AgileEyeParallelEnv(preview=4, residual="torque-pid", episode_steps=50), num_cycles=60)
