"""The environments against their ecosystems' own checkers, plus determinism and bad input."""

from __future__ import annotations

import gymnasium
import masac.envs  # noqa: F401  (registers masac/AgileEye-v0)
import numpy as np
import pytest
from masac import errors
from masac.envs import TRUNCATION_REASONS, AgileEyeBatchEnv, AgileEyeParallelEnv, AgileEyeVectorEnv
from pettingzoo.test import api_test, parallel_api_test, render_test, seed_test
from pettingzoo.utils.conversions import parallel_to_aec

SHORT = dict(episode_steps=60)


def test_parallel_api_test():
    parallel_api_test(AgileEyeParallelEnv(**SHORT), num_cycles=200)


def test_aec_api_test_through_parallel_to_aec():
    api_test(parallel_to_aec(AgileEyeParallelEnv(**SHORT)), num_cycles=100)


def test_seed_test_through_parallel_to_aec():
    seed_test(lambda: parallel_to_aec(AgileEyeParallelEnv(**SHORT)), num_cycles=100)


def test_render_test():
    render_test(
        lambda render_mode=None: parallel_to_aec(AgileEyeParallelEnv(render_mode=render_mode, **SHORT))
    )


def test_rgb_frame_is_an_image_of_the_robot():
    env = AgileEyeParallelEnv(render_mode="rgb_array", **SHORT)
    env.reset(seed=1)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert (frame != frame[0, 0]).any(axis=-1).mean() > 0.02  # something is drawn


def _rollout_parallel(seed: int, episodes: int = 2, policy_seed: int = 7):
    env = AgileEyeParallelEnv(**SHORT)
    rng = np.random.default_rng(policy_seed)
    trace = []
    for e in range(episodes):
        obs, _ = env.reset(seed=seed + e)
        trace.append(np.stack([obs[a] for a in env.possible_agents]))
        while env.agents:
            actions = {a: rng.uniform(-0.2, 0.2, size=1).astype(np.float32) for a in env.agents}
            obs, rew, term, trunc, info = env.step(actions)
            trace.append(np.stack([obs[a] for a in obs]))
            trace.append(np.array([rew[a] for a in rew]))
    return trace


def test_whole_episodes_are_deterministic_given_the_seed():
    a, b = _rollout_parallel(3), _rollout_parallel(3)
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=False):
        np.testing.assert_array_equal(x, y)
    c = _rollout_parallel(4)
    assert any(not np.array_equal(x, y) for x, y in zip(a, c, strict=False))


def test_state_is_the_joint_observation():
    env = AgileEyeParallelEnv(**SHORT)
    obs, _ = env.reset(seed=0)
    s = env.state()
    assert env.state_space.contains(s)
    np.testing.assert_array_equal(s[:3], [obs[a][0] for a in env.possible_agents])


def test_infos_carry_clean_reference_and_camera_angles():
    env = AgileEyeParallelEnv(**SHORT)
    env.reset(seed=0)
    _, _, _, _, infos = env.step({a: np.zeros(1, np.float32) for a in env.agents})
    i = infos["limb_0"]
    assert set(i) >= {"theta_ref_clean", "camera_euler", "camera_euler_ref"}
    assert i["camera_euler"].shape == (3,)


def test_episode_truncates_at_episode_steps_with_reason():
    env = AgileEyeParallelEnv(episode_steps=5, bed=False)
    env.reset(seed=0)
    for _k in range(5):
        # hold still: the PD-free robot is unstable, but 50 ms is too short to fall far
        _, _, _, trunc, infos = env.step({a: np.zeros(1) for a in env.agents})
    assert all(trunc.values()) and TRUNCATION_REASONS[infos["limb_0"]["truncation_reason"]] == "time_limit"
    assert env.agents == []


def test_falling_robot_truncates_at_the_position_limit():
    env = AgileEyeParallelEnv(episode_steps=500, bed=False)
    env.reset(seed=0)
    reason = None
    for _ in range(500):
        _, _, _, trunc, infos = env.step({a: np.ones(1) for a in env.agents})
        if any(trunc.values()):
            reason = TRUNCATION_REASONS[infos["limb_0"]["truncation_reason"]]
            break
    assert reason == "position_limit"


@pytest.mark.parametrize(
    "actions, exc, text",
    [
        ({"limb_0": [0.0], "limb_1": [0.0]}, errors.InvalidValueError, "limb_2"),
        (
            {"limb_0": [0.0], "limb_1": [0.0], "limb_2": [0.0], "limb_9": [0.0]},
            errors.InvalidValueError,
            "limb_9",
        ),
        ({"limb_0": [0.0, 1.0], "limb_1": [0.0], "limb_2": [0.0]}, errors.ShapeError, "limb_0"),
        ({"limb_0": [np.nan], "limb_1": [0.0], "limb_2": [0.0]}, errors.NonFiniteError, "limb_0"),
        ({"limb_0": ["x"], "limb_1": [0.0], "limb_2": [0.0]}, errors.DTypeError, "limb_0"),
    ],
)
def test_bad_actions_raise_naming_the_agent(actions, exc, text):
    env = AgileEyeParallelEnv(**SHORT)
    env.reset(seed=0)
    theta = env._batch.sim.theta.copy()
    with pytest.raises(exc, match=text):
        env.step(actions)
    np.testing.assert_array_equal(env._batch.sim.theta, theta)  # nothing happened


def test_out_of_range_actions_are_clipped():
    a, b = AgileEyeParallelEnv(**SHORT), AgileEyeParallelEnv(**SHORT)
    a.reset(seed=5)
    b.reset(seed=5)
    oa = a.step({k: np.array([7.0]) for k in a.agents})[0]
    ob = b.step({k: np.array([1.0]) for k in b.agents})[0]
    for k in oa:
        np.testing.assert_array_equal(oa[k], ob[k])


def test_paper_observation_mode_hides_the_reference():
    env = AgileEyeParallelEnv(observation="paper", **SHORT)
    obs, _ = env.reset(seed=0)
    assert obs["limb_0"].shape == (8,)
    assert AgileEyeParallelEnv(**SHORT).observation_space("limb_0").shape == (10,)


def test_gymnasium_check_env():
    from gymnasium.utils.env_checker import check_env

    env = gymnasium.make("masac/AgileEye-v0", **SHORT)
    check_env(env.unwrapped, skip_render_check=False)


def test_gymnasium_make_vec_uses_the_batched_vector_env():
    envs = gymnasium.make_vec(
        "masac/AgileEye-v0", num_envs=4, vectorization_mode="vector_entry_point", **SHORT
    )
    assert isinstance(envs.unwrapped, AgileEyeVectorEnv)
    obs, _ = envs.reset(seed=0)
    assert obs.shape == (4, 18)
    for _ in range(61):
        obs, rew, term, trunc, info = envs.step(envs.action_space.sample() * 0)
    assert obs.shape == (4, 18) and rew.shape == (4,)


def test_vector_env_same_step_autoreset_reports_final_obs():
    envs = AgileEyeVectorEnv(num_envs=3, episode_steps=4)
    envs.reset(seed=1)
    for _k in range(4):
        obs, rew, term, trunc, info = envs.step(np.zeros((3, 3)))
    assert trunc.all() and info["_final_obs"].all()
    assert not np.array_equal(info["final_obs"], obs)  # obs is the first of the next episode


def test_vector_env_matches_single_envs():
    """A robot in the vector env follows the same trajectory as alone in a batch of one."""
    big = AgileEyeBatchEnv(8, agents="single", seed=11, **SHORT)
    small = AgileEyeBatchEnv(1, agents="single", seed=11, **SHORT)
    ob, os_ = big.reset(), small.reset()
    np.testing.assert_array_equal(ob[:1], os_)
    rng = np.random.default_rng(0)
    for _ in range(30):
        a = rng.uniform(-0.1, 0.1, size=(8, 1, 3))
        ob = big.step(a)[0]
        os_ = small.step(a[:1])[0]
        np.testing.assert_array_equal(ob[:1], os_)


def test_stable_baselines3_sac_trains_on_the_registered_env(tmp_path, monkeypatch):
    from stable_baselines3 import SAC
    from stable_baselines3.common.logger import Logger

    # SB3's default logger makes an empty SB3-<date> folder in the system's temp directory per
    # run; a logger without outputs leaves nothing behind.
    monkeypatch.setattr("tempfile.tempdir", str(tmp_path))

    env = gymnasium.make("masac/AgileEye-v0", episode_steps=200)
    model = SAC(
        "MlpPolicy",
        env,
        learning_starts=500,
        batch_size=64,
        seed=0,
        verbose=0,
        policy_kwargs=dict(net_arch=[64, 64]),
    )
    model.set_logger(Logger(folder=None, output_formats=[]))
    model.learn(total_timesteps=2_000)
    assert not list(tmp_path.glob("SB3-*"))
    obs, _ = env.reset(seed=0)
    action, _ = model.predict(obs, deterministic=True)
    assert env.action_space.contains(action.astype(np.float32))


def test_episode_gif_is_written(tmp_path):
    from masac.envs import save_episode

    env = AgileEyeParallelEnv(render_mode="rgb_array", episode_steps=5)
    env.reset(seed=0)
    frames = [env.render()]
    while env.agents:
        env.step({a: np.zeros(1) for a in env.agents})
        frames.append(env.render())
    path = save_episode(frames, tmp_path / "ep.gif")
    assert path.stat().st_size > 1000


def test_batch_env_step_before_reset_is_a_clear_error():
    with pytest.raises(errors.InvalidValueError, match="reset"):
        AgileEyeBatchEnv(2).step(np.zeros((2, 3, 1)))


# ---------------------------------------------------------------------------------------------
# unseeded resets continue the seeded stream
# ---------------------------------------------------------------------------------------------
def _episode_parallel(env, seed=None, steps=5):
    """The start of an episode: its first observations and infos, then a few still steps."""
    obs, infos = env.reset(seed=seed)
    trace = [np.stack([obs[a] for a in env.possible_agents]), infos["limb_0"]["camera_euler_ref"]]
    for _ in range(steps):
        obs, *_ = env.step({a: np.zeros(1) for a in env.agents})
        trace.append(np.stack([obs[a] for a in env.possible_agents]))
    return np.concatenate([x.ravel() for x in trace])


def _episode_gym(env, seed=None, steps=5):
    obs, info = env.reset(seed=seed)
    trace = [obs, info["camera_euler_ref"]]
    for _ in range(steps):
        trace.append(env.step(np.zeros(3))[0])
    return np.concatenate([x.ravel() for x in trace])


def _episode_vector(env, seed=None, steps=5):
    obs, _ = env.reset(seed=seed)
    trace = [obs]
    for _ in range(steps):
        trace.append(env.step(np.zeros((env.num_envs, 3)))[0])
    return np.concatenate([x.ravel() for x in trace])


def _episode_batch(env, seed=None, steps=5):
    trace = [env.reset(seed=seed)]
    for _ in range(steps):
        trace.append(env.step(np.zeros((env.num_envs, env.num_agents, env.agent_act_dim)))[0])
    return np.concatenate([x.ravel() for x in trace])


ENVS = {
    "parallel": (lambda: AgileEyeParallelEnv(**SHORT), _episode_parallel),
    "gym": (lambda: gymnasium.make("masac/AgileEye-v0", **SHORT).unwrapped, _episode_gym),
    "vector": (lambda: AgileEyeVectorEnv(num_envs=2, **SHORT), _episode_vector),
    "batch": (lambda: AgileEyeBatchEnv(2, **SHORT), _episode_batch),
}


@pytest.mark.parametrize("kind", list(ENVS))
def test_unseeded_resets_start_new_episodes(kind):
    make, episode = ENVS[kind]
    env = make()
    first = episode(env, seed=3)
    later = [episode(env) for _ in range(5)]
    runs = [first, *later]
    for i in range(len(runs)):
        for j in range(i):
            assert not np.array_equal(runs[i], runs[j]), (i, j)


@pytest.mark.parametrize("kind", list(ENVS))
def test_a_seed_replays_its_episode_and_the_unseeded_ones_after_it(kind):
    make, episode = ENVS[kind]
    a, b = make(), make()
    np.testing.assert_array_equal(episode(a, seed=3), episode(a, seed=3))
    run_a = [episode(a, seed=5)] + [episode(a) for _ in range(3)]
    run_b = [episode(b, seed=5)] + [episode(b) for _ in range(3)]
    for x, y in zip(run_a, run_b, strict=True):
        np.testing.assert_array_equal(x, y)


SEEDED = {
    "parallel": lambda **kw: AgileEyeParallelEnv(**kw, **SHORT),
    "gym": lambda **kw: gymnasium.make("masac/AgileEye-v0", **kw, **SHORT).unwrapped,
    "vector": lambda **kw: AgileEyeVectorEnv(num_envs=2, **kw, **SHORT),
    "batch": lambda **kw: AgileEyeBatchEnv(2, **kw, **SHORT),
}


@pytest.mark.parametrize("kind", list(ENVS))
def test_the_seed_given_at_construction_starts_the_stream(kind):
    """``env(seed=s).reset()`` is ``env().reset(seed=s)``, and the stream goes on from there."""
    a, b, episode = SEEDED[kind](seed=9), SEEDED[kind](), ENVS[kind][1]
    np.testing.assert_array_equal(episode(a), episode(b, seed=9))
    np.testing.assert_array_equal(episode(a), episode(b))


def test_never_seeded_envs_differ():
    assert not np.array_equal(
        _episode_parallel(AgileEyeParallelEnv(**SHORT)), _episode_parallel(AgileEyeParallelEnv(**SHORT))
    )


@pytest.mark.parametrize("seed", [-1, 1.5, "3", True])
def test_a_bad_reset_seed_is_a_clear_error(seed):
    with pytest.raises(errors.InvalidValueError, match="seed"):
        AgileEyeBatchEnv(1, **SHORT).reset(seed=seed)


def test_state_before_reset_is_a_clear_error():
    with pytest.raises(errors.InvalidValueError, match="reset"):
        AgileEyeParallelEnv(**SHORT).state()
