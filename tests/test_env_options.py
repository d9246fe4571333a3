"""The batch env's learning-side options: a longer reference preview, residual control, and the
reference the reward compares with."""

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


def test_the_clean_reward_target_rewards_against_the_metrics_reference():
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (5, 4, 3, 1))
    rewards = {}
    for target in ("shown", "clean"):
        env = AgileEyeBatchEnv(num_envs=4, seed=3, preview=6, reward_target=target)
        env.reset(seed=3)
        got = []
        for a in actions:
            shown_next = env.parts["ref"][..., 1].copy()  # the t_k+1 reference the agents see
            obs, r, _, _, info = env.step(a)
            theta = info["next_parts"]["achieved"][..., 0]
            want = info["theta_ref_clean"].reshape(4, 3) if target == "clean" else shown_next
            np.testing.assert_allclose(r, -np.abs(theta - want), rtol=0, atol=1e-12)
            got.append(r)
        rewards[target] = np.array(got)
    # the IK noise separates the two, and only the reward: the agents see the same observations
    assert np.abs(rewards["shown"] - rewards["clean"]).max() > 1e-4
    a = AgileEyeBatchEnv(num_envs=2, seed=1, reward_target="clean").reset(seed=2)
    b = AgileEyeBatchEnv(num_envs=2, seed=1).reset(seed=2)
    np.testing.assert_array_equal(a, b)
    with pytest.raises(InvalidValueError, match="reward_target"):
        AgileEyeBatchEnv(num_envs=1, reward_target="noisy")


def test_a_model_keeps_its_reward_target():
    env = AgileEyeBatchEnv(num_envs=1, reward_target="clean")
    again = AgileEyeBatchEnv.from_spec_dict(env.spec_dict())
    assert again.reward_target == "clean"
