"""What every robot masac registers must pass, one parametrised set (a new robot joins it by
being in :func:`masac.robots.available_robots`): Gymnasium's and PettingZoo's own API checkers,
the same episodes for the same seed, frames that draw the robot, every named baseline running
on it through the env, and a short training run that measurably improves tracking."""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from masac.agents import MASAC
from masac.envs import RobotBatchEnv, RobotEnv, RobotParallelEnv
from masac.evaluation import Scenario, evaluate
from masac.robots import available_robots
from masac.training import BASELINES, env_for, make_controller

ROBOTS = available_robots()


@pytest.mark.parametrize("robot", ROBOTS)
def test_gymnasium_and_pettingzoo_checkers_pass(robot):
    from pettingzoo.test import parallel_api_test

    check_env(RobotEnv(robot=robot, render_mode="rgb_array", episode_steps=40))
    parallel_api_test(RobotParallelEnv(robot=robot, episode_steps=40), num_cycles=50)


@pytest.mark.parametrize("robot", ROBOTS)
def test_the_same_seed_gives_the_same_episodes_bit_for_bit(robot):
    def episode(seed):
        env = RobotBatchEnv(3, robot=robot, seed=0)
        obs = [env.reset(seed=seed)]
        rng = np.random.default_rng(1)
        for _ in range(30):
            obs.append(env.step(rng.uniform(-0.05, 0.05, (3, env.num_agents, env.agent_act_dim)))[0])
        return np.stack(obs)

    a, b = episode(5), episode(5)
    assert np.array_equal(a, b) and np.isfinite(a).all()
    assert not np.array_equal(a, episode(6))


@pytest.mark.parametrize("robot", ROBOTS)
def test_every_named_baseline_tracks_on_the_robot(robot):
    scenario = Scenario(episodes=2, episode_steps=100)
    for algo in BASELINES:
        env = scenario.env(env_for(algo, 1, robot=robot).spec_dict())
        result = evaluate(make_controller(algo, env), env, seed=scenario.seed)
        assert result.completed.all(), algo
        # within a few hundredths of a radian of the references, summed over the motors
        assert result.rmse_sum < 0.05, (algo, result.rmse_sum)


@pytest.mark.parametrize("robot", ROBOTS)
def test_a_short_training_run_improves_tracking(robot):
    """MASAC from scratch (no prior): the untrained actors' commands make the robot stray far
    from its references; a short run brings it to a fraction of that (measured on episodes it
    did not train on)."""
    env = RobotBatchEnv(4, robot=robot, seed=0, episode_steps=100, preview=10, reward_target="clean")
    model = MASAC(env, seed=0, learning_starts=300, critic_layer_norm=True, gamma=0.8, learning_rate=1e-3)
    scenario = Scenario(episodes=2, episode_steps=100, seed=7)

    def score() -> float:
        env_eval = scenario.env(env.spec_dict())
        return evaluate(model, env_eval, seed=scenario.seed).rmse_sum

    before = score()
    model.learn(1_500)
    after = score()
    assert after < 0.5 * before, (before, after)
