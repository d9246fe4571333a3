"""The Delta through the envs every robot shares: the batched env the learners use, Gymnasium
(``masac/Delta-v0``, checked by Gymnasium's own checker), PettingZoo (its API test), the vector
env; the baselines as env policies on the same episodes as a learner; the evaluation's motor and
platform RMSE against the simulator's own; the Agile Eye's options refused by name; and a
learner built, saved and loaded on the Delta."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from masac.envs import AgileEyeBatchEnv, RobotBatchEnv, RobotParallelEnv
from masac.errors import InvalidValueError
from masac.evaluation import Scenario, evaluate, format_seed_table, format_table, summarize_seeds
from masac.robots import robot_file_text, robot_kind
from masac.robots.controllers import ComputedTorque, EnvPolicy, PDGravity
from masac.training import BASELINES, env_for, make_controller


def test_the_batch_env_sizes_itself_from_the_robot():
    env = RobotBatchEnv(2, robot="delta", seed=0)
    obs = env.reset(seed=1)
    # three agents of one motor each; no bed: (theta, thetadot, 2 preview samples), s_d empty
    assert (env.robot_name, env.dof, env.num_agents, env.dyn_dim) == ("delta", 3, 3, 0)
    assert obs.shape == (2, 3, 4) and np.isfinite(obs).all()
    assert env.action_scale == 440.0  # the joint torque limit through the gearbox
    single = RobotBatchEnv(2, robot="delta", agents="single", seed=0)
    assert single.reset(seed=1).shape == (2, 1, 12)
    # the same class is the Agile Eye's, bed included, by default
    eye = AgileEyeBatchEnv(1, seed=0)
    assert eye.robot_name == "agile_eye" and eye.dyn_dim == 6 and eye.spec_dict()["bed"] is True


def test_robot_files_are_recognised_by_their_geometry(tmp_path):
    path = tmp_path / "my_delta.toml"
    path.write_text(robot_file_text("delta"))
    assert robot_kind(str(path)) == "delta"
    assert robot_kind(None) == robot_kind("agile_eye") == "agile_eye"
    env = RobotBatchEnv(1, robot=str(path), seed=0)
    assert env.robot_name == "delta" and env.reset(seed=0).shape == (1, 3, 4)
    with pytest.raises(InvalidValueError, match="robot: unknown robot 'scara'"):
        RobotBatchEnv(1, robot="scara")


def test_an_option_only_the_agile_eye_has_is_refused_by_name():
    with pytest.raises(InvalidValueError, match="^bed: the delta has no disturbance bed"):
        RobotBatchEnv(1, robot="delta", bed=True)


def test_the_delta_env_takes_the_robot_files_periods_replaced():
    env = RobotBatchEnv(1, robot="delta", physics_dt=0.0005, control_period=0.02, seed=0)
    env.reset(seed=0)
    assert (env.sim.physics_dt, env.sim.control_period, env.sim.steps_per_control) == (0.0005, 0.02, 40)
    env.step(np.zeros((1, 3, 1), np.float32))
    assert env.sim.time[0] == pytest.approx(0.02, abs=1e-15)
    with pytest.raises(InvalidValueError, match="^control_period: "):
        RobotBatchEnv(1, robot="delta", control_period=0.0105)


def test_a_delta_reference_is_one_of_its_named_paths():
    env = RobotBatchEnv(1, robot="delta", reference="adept", seed=0)
    env.reset(seed=0)
    assert env.sim.reference == "adept"
    with pytest.raises(InvalidValueError, match="^reference: the delta takes a reference name"):
        RobotBatchEnv(1, robot="delta", reference=np.zeros((10, 3)))


def test_gymnasium_make_and_its_checker():
    env = gymnasium.make("masac/Delta-v0", episode_steps=30)
    check_env(env.unwrapped, skip_render_check=True)
    obs, info = env.reset(seed=3)
    assert obs.shape == (12,) and env.action_space.shape == (3,)
    assert set(info) == {"theta_ref_clean", "platform_position", "platform_position_ref", "truncation_reason"}
    # the platform hangs below the base, near its noise-free reference
    assert info["platform_position"][2] < -0.5
    assert np.linalg.norm(info["platform_position"] - info["platform_position_ref"]) < 0.02
    for _ in range(30):
        obs, reward, terminated, truncated, info = env.step(np.zeros(3))
    assert truncated and info["truncation_reason"] == 1 and reward < 0
    vec = gymnasium.make_vec("masac/Delta-v0", num_envs=3, episode_steps=30)
    obs, _ = vec.reset(seed=0)
    assert obs.shape == (3, 12)


def test_pettingzoo_parallel_api():
    from pettingzoo.test import parallel_api_test

    env = RobotParallelEnv(robot="delta", episode_steps=40)
    parallel_api_test(env, num_cycles=50)
    obs, infos = env.reset(seed=0)
    assert env.possible_agents == ["limb_0", "limb_1", "limb_2"]
    assert env.state().shape == env.state_space.shape == (12,)
    assert env.metadata["name"] == "delta_v0"
    assert "platform_position" in infos["limb_0"]


def test_the_evaluation_scores_agree_with_the_simulators_own():
    """evaluate() records each step's motor angles, clean references and pose error and computes
    the RMSE itself; the simulator keeps its own RMSE of the same episode (Rust): they agree."""
    scenario = Scenario(episodes=3, episode_steps=150)
    env = scenario.env(env_for("computed-torque", 1, robot="delta").spec_dict())
    result = evaluate(EnvPolicy(ComputedTorque()), env, seed=scenario.seed)
    per_motor, pose = env.sim.tracking_rmse()
    np.testing.assert_allclose(result.rmse, per_motor, rtol=1e-9)
    np.testing.assert_allclose(result.pose_rmse, pose, rtol=1e-9)
    assert result.pose_unit == "m" and result.pose_name == "platform_position"
    value, unit = result.pose_rmse_display
    assert unit == "mm" and value == pytest.approx(1e3 * pose.mean())
    assert result.completed.all() and result.pose.shape == (150, 3)


def test_every_named_baseline_runs_on_the_delta_and_the_table_shows_the_platform():
    scenario = Scenario(episodes=2, episode_steps=120)
    results = []
    for algo in BASELINES:
        env = scenario.env(env_for(algo, 1, robot="delta").spec_dict())
        results.append(evaluate(make_controller(algo, env), env, seed=scenario.seed, name=algo))
    table = format_table(results)
    assert "platform (mm)" in table.splitlines()[0]
    sums = {r.name: r.rmse_sum for r in results}
    # the model-based controllers track better than the model-free torque PID
    assert sums["computed-torque"] < sums["pd-gravity"] < sums["pid-torque"]
    assert all(r.completed.all() for r in results)
    seeds = format_seed_table(summarize_seeds(results))
    assert "platform (mm)" in seeds
    with pytest.raises(InvalidValueError, match="tuned for the Agile Eye"):
        make_controller("pd-gravity-robust", env)


def test_computed_torque_on_the_preview_runs_on_the_delta_in_the_env_it_needs():
    """``computed-torque-preview`` gets an env that shows the 10 samples ahead its fit reads,
    tracks the Delta closer than computed torque on the same episodes, and is refused by an
    env that shows fewer."""
    scenario = Scenario(episodes=2, episode_steps=200)
    sums = {}
    for algo in ("computed-torque", "computed-torque-preview"):
        env = scenario.env(env_for(algo, 1, robot="delta").spec_dict())
        assert len(env.preview) == (10 if algo.endswith("-preview") else 2)
        sums[algo] = evaluate(make_controller(algo, env), env, seed=scenario.seed, name=algo).rmse_sum
    assert np.all(np.asarray(sums["computed-torque-preview"]) < 0.85 * np.asarray(sums["computed-torque"])), (
        sums
    )
    short = scenario.env(env_for("computed-torque", 1, robot="delta").spec_dict())
    with pytest.raises(InvalidValueError, match=r"^preview: .* the env shows 2 samples ahead"):
        make_controller("computed-torque-preview", short)


def test_an_env_policy_restarts_its_memory_with_each_episode():
    env = RobotBatchEnv(2, robot="delta", autoreset=True, episode_steps=20, seed=0)
    policy = EnvPolicy(PDGravity())
    policy.bind(env)
    obs = env.reset(seed=0)
    for _ in range(45):  # two episode ends under autoreset
        actions, _ = policy.predict(obs)
        assert actions.shape == (2, 3, 1) and np.abs(actions).max() <= 1.0
        obs, *_ = env.step(actions)
    with pytest.raises(InvalidValueError, match="velocity mode"):
        EnvPolicy(PDGravity()).bind(RobotBatchEnv(1, robot="delta", control_mode="velocity"))


def test_a_learner_on_the_delta_saves_and_loads_with_its_robot(tmp_path):
    from masac.agents import MASAC

    env = RobotBatchEnv(2, robot="delta", seed=0, preview=3)
    model = MASAC(env, seed=0, learning_starts=50, batch_size=32, actor_prior="pd", precision="fp32")
    model.learn(120)
    path = model.save(tmp_path / "delta.pt")
    loaded = MASAC.load(path)
    assert loaded.env.robot_name == "delta" and loaded.env.spec_dict()["robot"] == "delta"
    obs = loaded.env.reset(seed=4)
    act = dict(deterministic=True)
    np.testing.assert_array_equal(model.predict(obs, **act)[0], loaded.predict(obs, **act)[0])


def test_the_pd_prior_uses_the_robot_s_own_gains():
    """With actor_prior='pd' and no gains given, the actors start from the robot's PD gains: on
    the Delta (torques ~100x the Agile Eye's) its PD + gravity gains, (8000, 80)."""
    env = RobotBatchEnv(1, robot="delta", seed=0)
    assert env.default_prior_gains == (8000.0, 80.0)
    assert AgileEyeBatchEnv(1, seed=0).default_prior_gains == (20.0, 0.2)
    obs = env.reset(seed=2)
    w = env.pd_prior(*env.default_prior_gains)
    action = env.normalize(obs) @ w  # (1, 3, 1): each motor's PD command / torque limit
    q, qd = env.sim.measured_theta, env.sim.measured_thetadot
    ref = env.sim.reference_window([1])[:, 0]
    expected = (8000.0 * (ref - q) - 80.0 * qd) / 440.0
    np.testing.assert_allclose(action[..., 0], expected, atol=1e-9)


def test_rgb_frames_draw_the_delta_from_its_body_poses():
    """render_mode='rgb_array' draws the simulator's bodies (not the Agile Eye's picture): a
    non-blank frame that changes as the robot moves; Gymnasium's checker renders it too."""
    env = gymnasium.make("masac/Delta-v0", render_mode="rgb_array", reference="adept", episode_steps=200)
    check_env(env.unwrapped)
    env.reset(seed=0)
    first = env.render()
    assert first.shape == (360, 360, 3) and first.dtype == np.uint8
    assert (first < 240).mean() > 0.02  # the robot covers part of the white picture
    for _ in range(20):  # unpowered, the arms start to fall
        *_, truncated, _ = env.step(np.zeros(3))
        assert not truncated
    assert np.abs(env.render().astype(int) - first).sum() > 0


@pytest.mark.parametrize("robot", ["agile_eye", "delta"])
@pytest.mark.parametrize(
    ("agents", "previous_action", "history"), [("per_limb", True, 3), ("single", False, 0)]
)
def test_decompose_is_the_inverse_of_compose(robot, agents, previous_action, history):
    env = RobotBatchEnv(
        2, robot=robot, agents=agents, previous_action=previous_action, history=history, seed=0
    )
    obs = env.reset(seed=1)
    obs, *_ = env.step(np.full((2, env.num_agents, env.agent_act_dim), 0.01))
    parts = env.decompose(obs)
    np.testing.assert_array_equal(parts["theta"], env.sim.measured_theta)
    np.testing.assert_array_equal(parts["thetadot"], env.sim.measured_thetadot)
    np.testing.assert_array_equal(parts["reference"], env.sim.reference_window(list(env.reference_offsets)))
    np.testing.assert_array_equal(parts["s_d"], env.sim.s_d)
    if previous_action:
        np.testing.assert_array_equal(parts["last_action"], np.full((2, 3), 0.01))
    else:
        assert parts["last_action"] is None


def test_the_plots_show_the_delta_s_platform_in_mm(tmp_path):
    from masac.plots import platform_error, plot_euler_error, plot_rmse, plot_tracking

    scenario = Scenario(episodes=1, episode_steps=60)
    env = scenario.env(env_for("pd-gravity", 1, robot="delta").spec_dict())
    result = evaluate(make_controller("pd-gravity", env), env, seed=scenario.seed, name="PD + gravity")
    error, unit = platform_error(result)
    assert unit == "mm" and error.shape == (60,)
    # the distance to the reference, in mm, of the positions evaluate() recorded
    np.testing.assert_allclose(error, 1e3 * np.linalg.norm(result.pose - result.pose_ref, axis=1))
    for plot, name in (
        (plot_tracking, "tracking.png"),
        (plot_euler_error, "error.png"),
        (plot_rmse, "rmse.png"),
    ):
        arg = result if plot is plot_tracking else [result]
        assert plot(arg, tmp_path / name).stat().st_size > 10_000


def test_a_delta_policy_exports_with_its_robot_and_motors(tmp_path):
    import onnxruntime as ort
    from masac.agents import MASAC
    from masac.workflow.export import export_policy, metadata

    env = RobotBatchEnv(2, robot="delta", seed=0)
    model = MASAC(env, seed=0, learning_starts=20, batch_size=16, precision="fp32")
    model.learn(40)
    meta = metadata(model)
    assert meta["robot"] == "delta" and meta["outputs"]["commands"]["shape"] == ["batch", 3]
    assert meta["inputs"]["observations"]["per_agent"] == ["theta", "thetadot", "ref[t+1]", "ref[t+2]"]
    path = export_policy(model, tmp_path / "delta.onnx", format="onnx")
    obs = env.reset(seed=3).astype(np.float32)
    session = ort.InferenceSession(str(path))
    actions, commands = session.run(None, {session.get_inputs()[0].name: obs})
    expected = model.predict(obs.astype(np.float64), deterministic=True)[0]
    np.testing.assert_allclose(actions, expected, atol=1e-5)
    np.testing.assert_allclose(commands, actions.reshape(2, 3) * 440.0, rtol=1e-6)


@pytest.mark.parametrize("robot", ["agile_eye", "delta"])
def test_closed_form_kinematics_of_any_robot_from_python(robot):
    """RobotSim.ik/fk/jacobian/singularity_measure: FK of the simulated motor angles is the
    simulator's platform pose, IK undoes FK, the Jacobian matches central differences of FK
    (positions for the Delta; the rotation's small angles for the Agile Eye), and a wrong
    shape or a NaN is an error naming the argument."""
    from masac.errors import NonFiniteError, ShapeError
    from masac.robots import make_batch

    sim = make_batch(robot, num_envs=3, seed=1)
    for _ in range(20):
        sim.step(sim.gravity_torque(sim.theta))
    q = sim.theta
    pose = sim.fk(q)
    np.testing.assert_allclose(pose, sim.pose, atol=1e-6)  # within the closure error
    np.testing.assert_allclose(sim.ik(pose), q, atol=1e-10)
    J = sim.jacobian(q)
    h = 1e-6
    for j in range(3):
        dq = np.zeros(3)
        dq[j] = h
        plus, minus = sim.fk(q + dq), sim.fk(q - dq)
        if robot == "delta":
            column = (plus - minus) / (2 * h)
        else:  # the angular velocity of R(q): vee((dR/dq_j) R^T)
            dR = (plus - minus) / (2 * h) @ np.swapaxes(pose, -1, -2)
            column = np.stack([dR[:, 2, 1], dR[:, 0, 2], dR[:, 1, 0]], axis=-1)
        np.testing.assert_allclose(J[:, :, j], column, atol=1e-5)
    assert (sim.singularity_measure(q) > 0).all() and sim.singularity_measure(q[0]).shape == ()
    with pytest.raises(ShapeError, match="theta"):
        sim.fk(np.zeros((2, 4)))
    with pytest.raises(NonFiniteError, match="pose"):
        sim.ik(np.full(pose.shape, np.nan))
