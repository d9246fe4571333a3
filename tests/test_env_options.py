"""The batch env's learning-side options: a longer reference preview, residual control, and the
reference the reward compares with."""

import numpy as np
import pytest
from masac.agents.pid import TorquePID
from masac.buffer import EAConfig
from masac.envs import AgileEyeBatchEnv, AgileEyeParallelEnv
from masac.envs.batch import RESIDUAL_BASES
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


# every base but the torque PID, whose own test is above
@pytest.mark.parametrize("base", [b for b in RESIDUAL_BASES if b not in (None, "torque-pid")])
def test_residual_control_with_zero_actions_is_its_base(base):
    from masac.agents.pid import PREVIEW_PD_GAINS, PREVIEW_PID_GAINS
    from masac.controllers import PREVIEW_CT_GAINS, ComputedTorque, PDGravity, TorquePID
    from masac.controllers.robust_gains import ROBUST_CONTROLLERS

    kw = dict(num_envs=2, autoreset=False, episode_steps=200, seed=0, perturb="delay", preview=10)
    res = AgileEyeBatchEnv(residual=base, **kw)
    plain = AgileEyeBatchEnv(**kw)
    controller, gains = {
        "computed-torque": (ComputedTorque, {}),
        "pd-gravity": (PDGravity, {}),
        "computed-torque-preview": (ComputedTorque, PREVIEW_CT_GAINS),
        "pid-torque-preview": (TorquePID, PREVIEW_PID_GAINS),
        "pd-torque-preview": (TorquePID, PREVIEW_PD_GAINS),
    }.get(base) or ROBUST_CONTROLLERS[base]
    a = evaluate(Zero(res), res, seed=5)
    b = evaluate(controller(plain, **gains), plain, seed=5)
    np.testing.assert_array_equal(a.rmse, b.rmse)


def _assert_restores_and_goes_on_alike(make_env) -> None:
    """Robots stepped mid-episode (one autoreset behind each) and an env rebuilt from their
    episode state and actions show the same observations, then go on alike."""
    env = make_env()
    env.reset(seed=4)
    rng = np.random.default_rng(1)
    history = np.zeros((3, 7, 3, 1))
    for _ in range(11):
        a = rng.uniform(-1, 1, (3, 3, 1))
        history[np.arange(3), env.step_in_episode] = a
        obs = env.step(a)[0]
    again = make_env()
    np.testing.assert_array_equal(again.restore_episode_state(env.episode_state(), history), obs)
    for _ in range(5):
        a = rng.uniform(-1, 1, (3, 3, 1))
        np.testing.assert_array_equal(again.step(a)[0], env.step(a)[0])


@pytest.mark.parametrize("base", ["torque-pid", "computed-torque-robust", "pid-torque-preview"])
def test_a_residual_env_restores_its_episode_state_with_its_base_controller(base):
    # the replay runs the base controller too, its memory (integrators, reference filters)
    # restarting where each episode began
    kw = dict(num_envs=3, seed=4, episode_steps=7, residual=base, previous_action=True)
    if base.endswith("-preview"):
        kw["preview"] = 10
    _assert_restores_and_goes_on_alike(lambda: AgileEyeBatchEnv(**kw))


DELTA_BASES = {
    "torque-pid": "pid-torque",
    "pd-gravity": "pd-gravity",
    "computed-torque": "computed-torque",
    "computed-torque-preview": "computed-torque-preview",
}


@pytest.mark.parametrize("base", sorted(DELTA_BASES))
def test_residual_control_on_the_delta_with_zero_actions_is_its_base(base):
    from masac.envs import RobotBatchEnv
    from masac.envs.batch import ROBOT_RESIDUAL_BASES
    from masac.robots.controllers import NAMED_CONTROLLERS, EnvPolicy

    assert set(ROBOT_RESIDUAL_BASES[1:]) == set(DELTA_BASES)
    kw = dict(num_envs=2, robot="delta", autoreset=False, episode_steps=150, seed=0, perturb="payload")
    if base.endswith("-preview"):
        kw["preview"] = 10  # what its fit reads
    res = RobotBatchEnv(residual=base, **kw)
    plain = RobotBatchEnv(**kw)
    policy = EnvPolicy(NAMED_CONTROLLERS[DELTA_BASES[base]]())
    policy.bind(plain)
    a = evaluate(Zero(res), res, seed=5)
    b = evaluate(policy, plain, seed=5)
    np.testing.assert_array_equal(a.rmse, b.rmse)
    assert a.rmse.sum(axis=-1).max() < 0.05  # it tracks: the base is at work
    # the agents' actions act, within their share of the torque range
    res.reset(seed=5)
    plain.reset(seed=5)
    res.step(np.ones((2, 3, 1)))
    base_action, _ = policy.predict(plain.parts)
    plain.step(np.clip(base_action + 0.2, -1, 1))
    np.testing.assert_array_equal(res.sim.theta, plain.sim.theta)


@pytest.mark.parametrize("base", ["torque-pid", "computed-torque", "computed-torque-preview"])
def test_a_residual_delta_env_restores_its_episode_state_with_its_base_controller(base):
    from masac.envs import RobotBatchEnv

    preview = 10 if base.endswith("-preview") else 3
    kw = dict(num_envs=3, robot="delta", seed=4, episode_steps=7, residual=base, preview=preview)
    _assert_restores_and_goes_on_alike(lambda: RobotBatchEnv(**kw))


def test_residual_control_on_the_delta_refuses_the_agile_eye_bases():
    from masac.envs import RobotBatchEnv

    with pytest.raises(
        InvalidValueError,
        match=r"^residual: the delta has the residual bases \('torque-pid', 'pd-gravity', 'computed-torque', "
        r"'computed-torque-preview'\).*'pd-torque-preview'",
    ):
        RobotBatchEnv(1, robot="delta", residual="pd-torque-preview", preview=10)
    # computed torque on the preview reads the 10 samples ahead: the env must show them
    with pytest.raises(
        InvalidValueError,
        match=r"^residual: 'computed-torque-preview' cannot run on this env: preview: .* up to t_\(k\+10\), "
        r"the env shows 4 samples ahead \(build it with preview=10\)",
    ):
        RobotBatchEnv(1, robot="delta", residual="computed-torque-preview", preview=4)
    with pytest.raises(InvalidValueError, match="^residual: the base controller needs control_mode='torque'"):
        RobotBatchEnv(1, robot="delta", residual="torque-pid", control_mode="velocity")


def test_residual_control_refuses_what_it_cannot_do():
    with pytest.raises(InvalidValueError, match="residual"):
        AgileEyeBatchEnv(num_envs=1, residual="torque-pid", control_mode="velocity")
    with pytest.raises(InvalidValueError, match="residual"):
        AgileEyeBatchEnv(num_envs=1, residual="pd")
    with pytest.raises(InvalidValueError, match="residual"):
        AgileEyeBatchEnv(num_envs=1, residual="computed-torque-robust", observation="paper")
    with pytest.raises(InvalidValueError, match="ea"):
        AgileEyeBatchEnv(num_envs=1, residual="torque-pid").make_buffer(100, ea=EAConfig())
    with pytest.raises(InvalidValueError, match="preview"):
        AgileEyeBatchEnv(num_envs=1, preview=1)
    with pytest.raises(InvalidValueError, match="residual_scale"):
        AgileEyeBatchEnv(num_envs=1, residual="torque-pid", residual_scale=0)
    with pytest.raises(
        InvalidValueError,
        match=r"residual: 'computed-torque-preview' cannot run on this env: preview: .* preview \(2\), got 10",
    ):
        AgileEyeBatchEnv(num_envs=1, residual="computed-torque-preview")
    with pytest.raises(
        InvalidValueError, match=r"residual: 'pid-torque-preview' cannot run on this env: preview"
    ):
        AgileEyeBatchEnv(num_envs=1, residual="pid-torque-preview")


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


def test_the_previous_action_is_observed_clipped_and_zero_at_each_episode_start():
    rng = np.random.default_rng(4)
    kw = dict(num_envs=3, seed=2, preview=3, episode_steps=4)
    env = AgileEyeBatchEnv(previous_action=True, **kw)
    plain = AgileEyeBatchEnv(**kw)
    obs, ref_obs = env.reset(seed=2), plain.reset(seed=2)
    assert obs.shape == (3, 3, 2 + 3 + 1 + 6)
    np.testing.assert_array_equal(obs[..., 5], 0.0)
    for k in range(10):
        a = rng.uniform(-1.5, 1.5, (3, 3, 1))
        obs, r, _, trunc, info = env.step(a)
        ref_obs, ref_r, *_ = plain.step(a)
        # the robot, the reward and every other component are those of the env without it
        np.testing.assert_array_equal(np.delete(obs, 5, axis=-1), ref_obs)
        np.testing.assert_array_equal(r, ref_r)
        # the replay buffer's next state carries the action just taken, clipped
        np.testing.assert_array_equal(info["next_parts"]["obs"][..., 2:], np.clip(a, -1, 1))
        if trunc.any():  # autoreset: a new episode starts with no last action
            np.testing.assert_array_equal(obs[trunc][..., 5], 0.0)
            np.testing.assert_array_equal(info["final_obs"][..., 5], np.clip(a, -1, 1)[trunc][..., 0])
        else:
            np.testing.assert_array_equal(obs[..., 5], np.clip(a, -1, 1)[..., 0])
    assert k >= 4  # at least one autoreset was checked
    single = AgileEyeBatchEnv(num_envs=2, seed=0, agents="single", previous_action=True)
    assert single.reset(seed=1).shape == (2, 1, 3 * 2 + 3 * 2 + 3 + 6)
    with pytest.raises(InvalidValueError, match="previous_action"):
        AgileEyeBatchEnv(num_envs=1, previous_action="yes")


def test_the_previous_action_and_the_history_are_restored_with_the_episode_state():
    kw = dict(num_envs=2, seed=5, previous_action=True, history=4)
    env = AgileEyeBatchEnv(**kw)
    env.reset(seed=5)
    rng = np.random.default_rng(0)
    acts = rng.uniform(-1, 1, (2, 6, 3, 1))
    for t in range(6):
        obs = env.step(acts[:, t])[0]
    again = AgileEyeBatchEnv(**kw)
    np.testing.assert_array_equal(again.restore_episode_state(env.episode_state(), acts), obs)


def test_the_wrappers_and_the_pd_prior_know_the_previous_action():
    from gymnasium.utils.env_checker import check_env
    from masac.envs import AgileEyeEnv
    from pettingzoo.test import parallel_api_test

    penv = AgileEyeParallelEnv(preview=3, previous_action=True, episode_steps=30)
    obs, _ = penv.reset(seed=0)
    assert penv.observation_space("limb_0").contains(obs["limb_0"]) and obs["limb_0"].shape == (12,)
    obs, *_ = penv.step({a: np.array([0.5], dtype=np.float32) for a in penv.agents})
    assert obs["limb_1"][5] == 0.5 and penv.state()[3 * 5 : 3 * 6].tolist() == [0.5] * 3
    parallel_api_test(AgileEyeParallelEnv(previous_action=True, episode_steps=30), num_cycles=40)
    genv = AgileEyeEnv(previous_action=True, episode_steps=30)
    check_env(genv, skip_render_check=True)
    # the PD prior reads (theta, thetadot, ref(t_k+1)), wherever the last action sits
    env = AgileEyeBatchEnv(2, seed=0, previous_action=True)
    env.reset(seed=1)
    obs = env.step(np.full((2, 3, 1), 0.7))[0]
    pd = (20.0 * (obs[..., 2] - obs[..., 0]) - 0.2 * obs[..., 1]) / env.action_scale
    np.testing.assert_allclose((env.normalize(obs) @ env.pd_prior(20.0, 0.2))[..., 0], pd, atol=1e-12)


def test_the_history_shows_the_references_of_the_present_and_the_past_as_they_were_shown():
    kw = dict(num_envs=2, seed=3, preview=2, episode_steps=6)
    env, plain = AgileEyeBatchEnv(history=3, **kw), AgileEyeBatchEnv(**kw)
    obs, ref_obs = env.reset(seed=3), plain.reset(seed=3)
    assert env.reference_offsets == (1, 2, 0, -1, -2) and obs.shape == (2, 3, 2 + 2 + 3 + 6)
    first = env.sim.reference_window([0])[:, 0]  # (n, 3)
    # at an episode's start the past is its first reference
    for h in range(3):
        np.testing.assert_array_equal(obs[..., 4 + h], first)
    shown = [first]
    rng = np.random.default_rng(1)
    for k in range(8):
        a = rng.uniform(-0.3, 0.3, (2, 3, 1))
        obs, r, _, trunc, info = env.step(a)
        ref_obs, ref_r, *_ = plain.step(a)
        # the robot, the reward and every other component are those of the env without it
        np.testing.assert_array_equal(np.delete(obs, [4, 5, 6], axis=-1), ref_obs)
        np.testing.assert_array_equal(r, ref_r)
        if trunc.any():
            assert trunc.all()  # same-length episodes: the check starts over
            shown = [env.sim.reference_window([0])[:, 0]]
            continue
        shown.append(env.sim.reference_window([0])[:, 0])
        for h in range(3):  # ref(t_k - h), bit for bit what was shown h steps ago
            np.testing.assert_array_equal(obs[..., 4 + h], shown[max(len(shown) - 1 - h, 0)])
    assert k == 7
    # the network inputs: each history sample as its change to the next newer sample, x 100
    x = env.normalize(obs)
    np.testing.assert_allclose(x[..., 4], 100 * (obs[..., 2] - obs[..., 4]), rtol=1e-12)
    np.testing.assert_allclose(x[..., 5], 100 * (obs[..., 4] - obs[..., 5]), rtol=1e-12)
    # the PD prior still reads (theta, thetadot, ref(t_k+1))
    pd = (20.0 * (obs[..., 2] - obs[..., 0]) - 0.2 * obs[..., 1]) / env.action_scale
    np.testing.assert_allclose((x @ env.pd_prior(20.0, 0.2))[..., 0], pd, atol=1e-12)
    single = AgileEyeBatchEnv(num_envs=2, seed=0, agents="single", history=2, previous_action=True)
    assert single.reset(seed=1).shape == (2, 1, 3 * 2 + 3 * (2 + 2) + 3 + 6)
    for bad in (-1, 51, 2.0, True):
        with pytest.raises(InvalidValueError, match="history: expected an int in 0..50"):
            AgileEyeBatchEnv(num_envs=1, history=bad)
    with pytest.raises(InvalidValueError, match="history: the 'paper' observation"):
        AgileEyeBatchEnv(num_envs=1, history=2, observation="paper")


def test_the_wrappers_the_buffer_and_the_export_know_the_history():
    from gymnasium.utils.env_checker import check_env
    from masac.envs import AgileEyeEnv
    from masac.workflow.export import observation_layout
    from pettingzoo.test import parallel_api_test

    penv = AgileEyeParallelEnv(history=2, previous_action=True, episode_steps=30)
    obs, _ = penv.reset(seed=0)
    assert penv.observation_space("limb_0").contains(obs["limb_0"]) and obs["limb_0"].shape == (13,)
    assert penv.state().shape == penv.state_space.shape == (3 * (2 + 4 + 1) + 6,)
    parallel_api_test(AgileEyeParallelEnv(history=2, episode_steps=30), num_cycles=40)
    check_env(AgileEyeEnv(history=2, episode_steps=30), skip_render_check=True)
    env = AgileEyeBatchEnv(2, seed=0, history=2, previous_action=True)
    assert observation_layout(env)[2:7] == ["ref[t+1]", "ref[t+2]", "ref[t]", "ref[t-1]", "last_action"]
    # the buffer's relabelled rows compose the same observations (the history travels with the
    # reference it belongs to)
    env.reset(seed=1)
    obs, _, _, _, info = env.step(np.zeros((2, 3, 1)))
    np.testing.assert_array_equal(env.compose(info["next_parts"]), obs)


def test_fitted_reference_features_read_a_smooth_reference_exactly_and_invert():
    env = AgileEyeBatchEnv(1, seed=0, preview=6, history=5, reference_features="fit")
    steps = AgileEyeBatchEnv(1, seed=0, preview=6, history=5)
    assert env.spec_dict()["reference_features"] == "fit"
    dt = env.sim.control_period
    o = np.asarray(env.reference_offsets, dtype=float)  # steps after t_k
    theta, speed, ref_next, vel, acc = 0.05, 0.3, 0.2, -0.7, 2.5
    tau = (o - 1) * dt  # seconds after t_k+1
    refs = ref_next + vel * tau + 0.5 * acc * tau**2  # a noise-free quadratic reference
    obs = np.zeros((1, 3, env.agent_obs_dim))
    obs[..., 0], obs[..., 1], obs[..., 2 : 2 + len(o)] = theta, speed, refs
    x = env.normalize(obs)[0, 0]
    np.testing.assert_allclose(x[2:5], [10 * (ref_next - theta), vel, 0.1 * acc], atol=1e-9)
    np.testing.assert_allclose(x[5 : 2 + len(o)], 0.0, atol=1e-9)  # no residual on a quadratic
    np.testing.assert_allclose(x[:2], env.normalize(obs)[0, 0, :2])  # theta and speed as before
    assert not np.allclose(x, steps.normalize(obs)[0, 0])
    # a basis change, not a loss: the map is invertible, so the PD prior still fits in it
    assert np.linalg.cond(env._feature) < 1e4
    w = env.pd_prior(20.0, 0.2)
    np.testing.assert_allclose(
        env.normalize(obs)[0, 0] @ w, steps.normalize(obs)[0, 0] @ steps.pd_prior(20.0, 0.2)
    )
    with pytest.raises(InvalidValueError, match="reference_features: 'fit' .* >= 3, got 2"):
        AgileEyeBatchEnv(1, reference_features="fit")
    with pytest.raises(InvalidValueError, match="reference_features: expected one of"):
        AgileEyeBatchEnv(1, reference_features="smooth")


def test_a_learner_on_fitted_features_trains_saves_and_exports(tmp_path):
    from masac.agents import MASAC
    from masac.workflow.export import export_policy

    env = AgileEyeBatchEnv(2, seed=0, preview=4, history=4, reference_features="fit", episode_steps=40)
    m = MASAC(env, seed=1, actor_prior="pd-filtered", hidden=(16, 16), batch_size=32, learning_starts=40)
    m.learn(120, log_interval=40)
    assert m.num_updates > 0
    again = MASAC.load(m.save(tmp_path / "m.pt"))
    assert again.env.spec_dict()["reference_features"] == "fit"
    obs = env.reset(seed=5)
    np.testing.assert_array_equal(
        again.predict(obs, deterministic=True)[0], m.predict(obs, deterministic=True)[0]
    )
    from masac.workflow.export import load_policy

    policy = load_policy(export_policy(m, tmp_path / "policy.onnx"))  # the fitted features inside
    np.testing.assert_allclose(policy(obs)[0], m.predict(obs, deterministic=True)[0], atol=1e-5)
