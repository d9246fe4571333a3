"""The Delta robot through the Python bindings (masac.robots, masac._native.RobotSimBatch):
deterministic episodes, computed torque on the Adept cycle from the exposed closed-form model,
the model-error presets, failures with their reasons and finite states, the Agile Eye through
the same class, and bad robot names, files and arguments as typed errors naming the argument."""

from __future__ import annotations

import numpy as np
import pytest
from masac.errors import ConfigError, DTypeError, InvalidValueError, MasacIOError, NonFiniteError, ShapeError
from masac.robots import available_robots, make_batch, robot_file_text


def _pd_gravity(sim, noisy: bool = True) -> np.ndarray:
    """PD + gravity on the next instant's motor reference from the measured state (the nominal
    model; stiffness 400 / s^2 and damping 40 / s times each motor's inertia)."""
    ref = sim.reference_window([1], clean=not noisy)[:, 0]
    q, qd = sim.measured_theta, sim.measured_thetadot
    inertia = np.diagonal(sim.mass_matrix(q), axis1=-2, axis2=-1)
    return sim.gravity_torque(q) + inertia * (400.0 * (ref - q) - 40.0 * qd)


def _episode(seed: int, steps: int = 40, perturb=None) -> dict[str, np.ndarray]:
    sim = make_batch("delta", num_envs=2, seed=seed, perturb=perturb)
    out: dict[str, list] = {"theta": [], "thetadot": [], "measured_theta": [], "pose": []}
    for _ in range(steps):
        sim.step(_pd_gravity(sim))
        for k in out:
            out[k].append(getattr(sim, k))
    return {k: np.array(v) for k, v in out.items()}


def test_the_delta_is_available_with_its_file():
    assert {"delta", "agile_eye"} <= set(available_robots())
    text = robot_file_text("delta")
    assert 'name = "delta"' in text and "forearm_length = 1.055" in text
    sim = make_batch("delta", seed=0)
    assert (sim.robot_name, sim.dof, sim.task_space, sim.pose_unit) == ("delta", 3, "R^3", "m")
    assert [name for name, _ in sim.limbs] == ["arm 1", "arm 2", "arm 3"]
    assert sim.reference_names == ["random", "home", "adept", "circle", "figure_eight"]
    assert sim.model_error_presets[0] == "nominal" and "payload" in sim.model_error_presets
    assert (sim.physics_dt, sim.control_period) == (0.001, 0.01)
    assert sim.limits["torque_limit"] == [440.0] * 3


def test_episodes_are_deterministic_for_a_seed():
    a = _episode(5, perturb="all")
    b = _episode(5, perturb="all")
    for k in a:
        assert np.array_equal(a[k], b[k]), k
        assert np.isfinite(a[k]).all(), k
    c = _episode(6, perturb="all")
    assert not np.array_equal(a["theta"], c["theta"])
    # Encoder noise (the "all" preset) shows in what the controller reads, not in the truth.
    assert 0 < np.abs(a["measured_theta"] - a["theta"]).max() < 1e-3
    # A reset with the same seed repeats the episode's reference.
    sim = make_batch("delta", num_envs=2, seed=5)
    first = sim.reference_window([0, 100, 200], clean=True)
    sim.step(np.zeros((2, 3)))
    sim.reset(seed=5)
    assert np.array_equal(first, sim.reference_window([0, 100, 200], clean=True))
    assert np.array_equal(sim.time, [0.0, 0.0])


def test_computed_torque_tracks_the_adept_cycle_within_2_mm():
    sim = make_batch("delta", num_envs=1, reference="adept", seed=0)
    dt = sim.control_period
    w = 2 * np.pi * 8.0
    steps = int(round(2 * 0.5 / dt))  # two cycles of 0.5 s
    for _ in range(steps):
        r = sim.reference_window([-1, 0, 1, 2], clean=True)[0]
        rd = (r[2] - r[0]) / (2 * dt)
        # The feedforward acceleration of the middle of the period the torque is held for.
        rdd = (r[3] - r[2] - r[1] + r[0]) / (2 * dt * dt)
        q, qd = sim.theta, sim.thetadot
        acc = rdd + 2 * w * (rd - qd[0]) + w * w * (r[1] - q[0])
        sim.step(sim.inverse_dynamics(q, qd, acc[None]))
        assert np.isfinite(sim.theta).all() and np.isfinite(sim.pose).all()
    per_motor, pose_rmse = sim.tracking_rmse()
    assert not sim.failed[0], sim.failure_reasons
    assert pose_rmse[0] < 2e-3, pose_rmse  # m
    assert (per_motor < 5e-3).all(), per_motor
    assert sim.closure_error[0] < 1e-4
    # The pose error is the distance to the reference pose of this instant, in metres.
    assert sim.pose_error[0] == pytest.approx(np.linalg.norm(sim.pose[0] - sim.reference_pose[0]))


def test_velocity_mode_tracks_the_circle_within_the_servos_droop():
    sim = make_batch("delta", control_mode="velocity", reference="circle", seed=0)
    dt = sim.control_period
    for _ in range(200):  # one turn of 2 s
        r = sim.reference_window([0, 1, 2], clean=True)[0]
        speed = (r[2] - r[0]) / (2 * dt)  # the reference's speed at the next instant
        sim.step((speed + 20.0 * (r[1] - sim.theta[0]))[None])
    _, pose_rmse = sim.tracking_rmse()
    assert not sim.failed[0]
    # The servo's droop against gravity is a few millimetres (docs/robots/delta.md §5).
    assert 1e-4 < pose_rmse[0] < 1e-2, pose_rmse
    limit = np.array(sim.limits["torque_limit"])
    assert (np.abs(sim.motor_torque) <= limit).all()


def test_the_payload_preset_pulls_down_a_robot_held_by_the_nominal_model():
    sags = {}
    for preset in ("nominal", "payload"):
        sim = make_batch("delta", reference="home", seed=0, perturb=preset)
        z0 = sim.pose[0, 2]
        for _ in range(30):
            sim.step(_pd_gravity(sim, noisy=False))
        sags[preset] = sim.pose[0, 2] - z0
    assert abs(sags["nominal"]) < 1e-6
    assert sags["payload"] < -1e-4
    sim = make_batch("delta", reference="home", seed=0, perturb={"payload_mass": 0.5})
    assert sim.limits["torque_constant_scale"] == 1.0


def test_a_failure_is_reported_with_its_reason_and_the_state_stays_finite():
    sim = make_batch("delta", num_envs=2, reference="home", seed=0)
    lim = sim.limits["torque_limit"][0]
    for _ in range(200):
        hold = sim.gravity_torque(sim.theta[1:])
        sim.step(np.concatenate([np.full((1, 3), lim), hold]))
    assert sim.failed == [True, False]
    assert sim.failure_reasons == ["motor beyond its position limit", ""]
    for a in (sim.theta, sim.thetadot, sim.pose, sim.closure_error, sim.motor_torque):
        assert np.isfinite(a).all()
    sim.reset(env_ids=[0])
    assert sim.failed == [False, False]
    # A closure error above the threshold (here set far below what rapier reaches) fails too.
    sim = make_batch("delta", reference="adept", seed=0, closure_threshold=1e-15)
    assert sim.closure_threshold == 1e-15
    sim.step(sim.gravity_torque(sim.theta))
    assert sim.failure_reasons == ["closure error above threshold"]
    assert make_batch("delta", seed=0).closure_threshold == 1e-3  # m, the Delta's own


def test_the_agile_eye_runs_through_the_same_class():
    sim = make_batch("agile_eye", num_envs=2, seed=1)
    assert (sim.dof, sim.task_space, sim.pose_unit, sim.closure_unit) == (3, "SO(3)", "rad", "rad")
    assert sim.pose.shape == (2, 3, 3)
    for _ in range(5):
        sim.step(_pd_gravity(sim))
    assert np.isfinite(sim.theta).all() and not any(sim.failed)
    assert sim.tracking_rmse()[0].shape == (2, 3)


def test_bad_robots_and_arguments_are_typed_errors_naming_the_argument(tmp_path):
    with pytest.raises(InvalidValueError, match='robot: unknown robot "deltaa"'):
        make_batch("deltaa")
    with pytest.raises(MasacIOError, match="robot: "):
        make_batch(str(tmp_path / "missing.toml"))
    bad = tmp_path / "delta.toml"
    bad.write_text(robot_file_text("delta").replace("gear_ratio = 55.0", "gear_ratio = -55.0"))
    with pytest.raises(ConfigError, match="actuators.gear_ratio"):
        make_batch(bad)
    with pytest.raises(InvalidValueError, match="reference"):
        make_batch("delta", reference="square")
    with pytest.raises(InvalidValueError, match="reference"):
        make_batch("agile_eye", reference="adept")
    with pytest.raises(InvalidValueError, match="perturb"):
        make_batch("delta", perturb="heavy")
    with pytest.raises(InvalidValueError, match="perturb"):
        make_batch("delta", perturb={"payload_kg": 1.0})
    with pytest.raises(InvalidValueError, match="control_mode"):
        make_batch("delta", control_mode="position")
    with pytest.raises(InvalidValueError, match="num_envs"):
        make_batch("delta", num_envs=0)
    with pytest.raises(InvalidValueError, match="closure_threshold"):
        make_batch("delta", closure_threshold=-1.0)
    sim = make_batch("delta", num_envs=2, seed=0)
    with pytest.raises(ShapeError, match="command"):
        sim.step(np.zeros((2, 2)))
    with pytest.raises(NonFiniteError, match="command"):
        sim.step(np.array([[0.0, np.nan, 0.0], [0.0, 0.0, 0.0]]))
    assert np.array_equal(sim.time, [0.0, 0.0])
    with pytest.raises(ShapeError, match="thetadot"):
        sim.bias(np.zeros((4, 3)), np.zeros((3, 3)))
    with pytest.raises(NonFiniteError, match="theta"):
        sim.gravity_torque(np.array([[0.1, np.inf, 0.1]]))
    with pytest.raises(InvalidValueError, match="env_ids"):
        sim.reset(env_ids=[5])
    with pytest.raises(InvalidValueError, match="offsets"):
        sim.reference_window([10**9])
    with pytest.raises(InvalidValueError, match="offsets"):
        sim.reference_window([1.5])
    with pytest.raises(InvalidValueError, match="seed"):
        sim.reset(seed=-1)
    with pytest.raises(DTypeError, match="command"):
        sim.step([["a", "b", "c"], ["d", "e", "f"]])
    with pytest.raises(ShapeError, match="theta"):
        sim.reset(theta=np.zeros((2, 2)))
    # Lists and float32 are read as float64.
    sim.step(np.zeros((2, 3), dtype=np.float32))
    sim.step([[0, 0, 0], [0, 0, 0]])
    assert np.allclose(sim.time, 0.02)


def test_a_reset_takes_the_env_ids_and_seeds_as_the_agile_eye_s_does():
    from masac.sim import AgileEyeSim

    for sim in (make_batch("delta", num_envs=3, seed=0), AgileEyeSim(num_envs=3, seed=0)):
        sim.reset(seed=4)
        sim.step(np.zeros((3, 3)))
        stepped = np.array(sim.theta)
        mask = np.array([False, True, False])
        sim.reset(env_ids=mask, seed=[4])  # a mask, one seed per reset env
        after = np.array(sim.theta)
        np.testing.assert_array_equal(after[[0, 2]], stepped[[0, 2]])  # the others run on
        sim.step(np.zeros((3, 3)))
        sim.reset(env_ids=mask, seed=[4])
        np.testing.assert_array_equal(np.array(sim.theta)[1], after[1])  # the same seed, the same start
        with pytest.raises(ShapeError, match="^env_ids: a mask must have shape"):
            sim.reset(env_ids=[True, False])
        with pytest.raises(ShapeError, match="^seed: expected one seed per reset env"):
            sim.reset(env_ids=[0, 2], seed=[1])
        with pytest.raises(InvalidValueError, match="^seed: expected an int"):
            sim.reset(seed=[1.5, 2.0, 3.0])


def _circle(home: np.ndarray, steps: int, period: float, radius: float = 0.05) -> np.ndarray:
    """A horizontal circle through ``home`` (m), ``steps`` control instants of 10 ms."""
    t = np.arange(steps) * 0.01
    a = 2 * np.pi * t / period
    return home + np.stack([radius * np.sin(a), radius * (np.cos(a) - 1.0), 0.0 * t], axis=1)


def test_a_reset_follows_a_trajectory_of_your_own_until_the_next_reset():
    from masac.robots.controllers import ComputedTorque

    sim = make_batch("delta", num_envs=3, reference="home", seed=0)
    home = sim.reference_pose[0].copy()
    fast, slow = _circle(home, 150, 1.0), _circle(home, 150, 3.0)
    # one trajectory for every env, then one each (env 2 keeps the batch's reference)
    sim.reset(env_ids=[0, 1], reference=np.stack([fast, slow]))
    ctrl = ComputedTorque()
    ctrl.reset(sim)
    poses = []
    for _ in range(200):  # past the trajectories' end: their last pose is held
        poses.append(sim.reference_pose.copy())
        sim.step(ctrl.command(sim))
    poses = np.array(poses)
    np.testing.assert_array_equal(poses[:150, 0], fast)
    np.testing.assert_array_equal(poses[:150, 1], slow)
    np.testing.assert_array_equal(poses[150:, 0], np.broadcast_to(fast[-1], (50, 3)))
    np.testing.assert_array_equal(poses[:, 2], np.broadcast_to(home, (200, 3)))
    # the motors' reference is the trajectory's inverse kinematics, and the metric scores it
    np.testing.assert_allclose(sim.reference_window([0], clean=True)[0, 0], sim.ik(fast[-1]), atol=1e-12)
    per_motor, pose_rmse = sim.tracking_rmse()
    assert not any(sim.failed) and 1e-5 < pose_rmse[0] < 2e-3, pose_rmse
    assert pose_rmse[0] > pose_rmse[1]  # the faster circle is the harder one
    # a trajectory moves none of the task's draws: the IK noise on it is the batch's
    a, b = make_batch("delta", num_envs=1, seed=3), make_batch("delta", num_envs=1, seed=3)
    b.reset(seed=3, reference=fast)
    a.reset(seed=3)
    offsets = list(range(8))
    noise = [s.reference_window(offsets) - s.reference_window(offsets, clean=True) for s in (a, b)]
    np.testing.assert_allclose(noise[0], noise[1], atol=1e-12)
    assert np.abs(noise[0]).max() > 1e-4
    # a reset without a trajectory goes back to the batch's reference
    sim.reset(env_ids=[0])
    np.testing.assert_array_equal(sim.reference_pose[0], home)
    # the same trajectory, the same bits
    again = make_batch("delta", num_envs=3, reference="home", seed=0)
    again.reset(env_ids=[0, 1], reference=np.stack([fast, slow]))
    np.testing.assert_array_equal(again.reference_window([0, 5], clean=True), _fresh_window(fast, slow))


def _fresh_window(fast, slow):
    sim = make_batch("delta", num_envs=3, reference="home", seed=0)
    sim.reset(env_ids=[0, 1], reference=np.stack([fast, slow]))
    return sim.reference_window([0, 5], clean=True)


def test_a_trajectory_of_your_own_is_checked_naming_reference():
    sim = make_batch("delta", num_envs=2, reference="home", seed=0)
    home = sim.reference_pose[0]
    for bad, error, match in [
        (np.zeros((0, 3)), InvalidValueError, "needs >= 1 pose"),
        (np.zeros((5, 2)), ShapeError, r"expected shape \(T, 3\) or \(2, T, 3\), got \(5, 2\)"),
        (np.zeros((3, 5, 3)), ShapeError, r"expected shape \(T, 3\) or \(2, T, 3\)"),
        (np.tile(home, (4, 1)) + [0.0, 0.0, 5.0], InvalidValueError, "trajectory 0, pose 0 is not reachable"),
        (
            np.where(np.arange(12).reshape(4, 3) == 7, np.nan, np.tile(home, (4, 1))),
            NonFiniteError,
            r"index \[2, 1\]",
        ),
        ([["a", "b", "c"]], DTypeError, ""),
    ]:
        with pytest.raises(error, match=f"^reference: .*{match}"):
            sim.reset(reference=bad)
    # the Agile Eye's poses are rotations: a matrix that is not one is refused
    eye = make_batch("agile_eye", num_envs=1, reference="home", seed=0)
    with pytest.raises(InvalidValueError, match="^reference: .*not a rotation matrix"):
        eye.reset(reference=np.full((2, 3, 3), 0.5))
    eye.reset(reference=np.eye(3)[None])
    np.testing.assert_array_equal(eye.reference_pose[0], np.eye(3))
