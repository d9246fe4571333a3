"""What every robot's episodes take besides the task (``masac.robots.make_batch``, the native
``RobotSimBatch`` the Agile Eye's class wraps too): the robot file's timing and the solver
replaced, a rollout in one call, the bed's signal, the kinetic energy, the simulated robot's
file, and a robot given as TOML text. Each robot is checked, and each mistake names its
argument."""

import numpy as np
import pytest
from masac import _native
from masac.errors import InvalidValueError, NonFiniteError, NotARotationError, ShapeError, SingularityError
from masac.robots import available_robots, make_batch, robot_file_text
from masac.robots.agile_eye.sim import AgileEyeSim


@pytest.mark.parametrize("robot", available_robots())
def test_the_timing_of_the_robot_file_can_be_replaced(robot):
    sim = make_batch(robot, reference="home", seed=0, physics_dt=5e-4, control_period=0.02)
    assert (sim.physics_dt, sim.control_period, sim.steps_per_control) == (5e-4, 0.02, 40)
    assert "physics_dt = 0.0005" in sim.robot_toml  # the controller's model is the timed robot
    sim.step(np.zeros((1, sim.dof)))
    assert sim.time[0] == pytest.approx(0.02, abs=1e-15)
    plain = make_batch(robot, reference="home", seed=0)
    assert (plain.physics_dt, plain.steps_per_control) == (1e-3, 10)


@pytest.mark.parametrize("robot", available_robots())
def test_a_bad_timing_is_refused_naming_its_argument(robot):
    for kwargs, arg in [
        ({"physics_dt": -1e-3}, "physics_dt"),
        ({"physics_dt": float("nan")}, "physics_dt"),
        ({"physics_dt": "1ms"}, "physics_dt"),
        ({"physics_dt": 1e-3, "control_period": 0.0105}, "control_period"),
        ({"control_period": 0.0}, "control_period"),
        ({"physics_dt": 1e-9}, "control_period"),  # 10 million physics steps a period
        ({"control_period": 1e3}, "control_period"),
        ({"substeps": 0}, "substeps"),
        ({"substeps": 1.5}, "substeps"),
        ({"projection": "yes"}, "projection"),
    ]:
        with pytest.raises(InvalidValueError, match=f"^{arg}: "):
            make_batch(robot, reference="home", seed=0, **kwargs)


@pytest.mark.parametrize("robot", available_robots())
def test_the_solver_settings_can_be_replaced_and_change_the_physics(robot):
    default = make_batch(robot, reference="home", seed=0)
    if robot == "delta":
        # its loops close by rapier's joints: there is nothing to project, and it says so
        with pytest.raises(InvalidValueError, match="^projection: "):
            make_batch(robot, reference="home", seed=0, projection=True)
        sim = make_batch(robot, reference="home", seed=0, substeps=3, projection=False)
    else:
        sim = make_batch(robot, reference="home", seed=0, substeps=3, projection=not default.projection)
        assert sim.projection != default.projection
    assert sim.substeps == 3 != default.substeps
    command = np.full((1, default.dof), 0.05 * min(default.limits["torque_limit"]))
    for s in (sim, default):
        for _ in range(10):
            s.step(command)
    assert not (sim.failed[0] or default.failed[0])
    # another integration of the same motion: close, not equal
    assert not np.array_equal(sim.theta, default.theta)
    travel = np.abs(default.theta).max()
    assert travel > 1e-3
    np.testing.assert_allclose(sim.theta, default.theta, atol=0.02 * travel)


@pytest.mark.parametrize("robot", available_robots())
def test_a_rollout_is_the_same_steps_in_one_call(robot):
    rng = np.random.default_rng(0)
    a = make_batch(robot, num_envs=2, seed=3)
    b = make_batch(robot, num_envs=2, seed=3)
    scale = 0.2 * np.asarray(a.limits["torque_limit"])
    commands = rng.uniform(-1, 1, (15, 2, a.dof)) * scale
    theta, thetadot = a.rollout(commands)
    assert theta.shape == thetadot.shape == (15, 2, a.dof)
    for k in range(15):
        b.step(commands[k])
        np.testing.assert_array_equal(theta[k], b.theta)
        np.testing.assert_array_equal(thetadot[k], b.thetadot)
    np.testing.assert_array_equal(a.pose, b.pose)
    with pytest.raises(ShapeError, match=r"^commands: expected shape \(T, 2, 3\)"):
        a.rollout(np.zeros((4, 3, a.dof)))


def test_the_bed_signal_is_the_bed_the_episode_runs():
    sim = make_batch("agile_eye", num_envs=2, reference="home", seed=4, bed=True)
    for _ in range(37):
        sim.step(np.zeros((2, 3)))
    signal = sim.bed_signal(1, [0.0, float(sim.time[1])])
    assert signal.shape == (2, 9)
    np.testing.assert_array_equal(signal[1, :3], sim.bed_angles[1])
    np.testing.assert_array_equal(signal[1, 3:6], sim.bed_rates[1])
    assert np.abs(signal[1]).max() > 0
    # the Agile Eye's class reads the same signal
    eye = AgileEyeSim(num_envs=2, reference=False, seed=4)
    np.testing.assert_array_equal(eye.bed_signal(1, [0.0, 0.37]), sim.bed_signal(1, [0.0, 0.37]))
    # a robot whose bed does not move, or that has none, gives zeros
    for still in (make_batch("agile_eye", reference="home", seed=4), make_batch("delta", seed=4)):
        assert not still.bed_signal(0, [0.0, 0.5]).any()
    for env in (2, -1):
        with pytest.raises(InvalidValueError, match="^env: "):
            sim.bed_signal(env, [0.0])
    with pytest.raises(InvalidValueError, match="^env: "):
        sim.bed_signal("0", [0.0])
    with pytest.raises(NonFiniteError, match="^times: "):
        sim.bed_signal(0, [0.0, np.nan])
    with pytest.raises(NonFiniteError, match="^times: "):  # the native class checks them too
        _native.RobotSimBatch("agile_eye", 1, bed=True).bed_signal(0, [np.inf])


@pytest.mark.parametrize("robot", available_robots())
def test_the_kinetic_energy_is_zero_at_rest_and_grows_under_torque(robot):
    sim = make_batch(robot, num_envs=2, reference="home", seed=0)
    assert sim.kinetic_energy.shape == (2,)
    assert np.all(sim.kinetic_energy == 0.0)
    command = np.zeros((2, sim.dof))
    command[1, 0] = 0.3 * np.asarray(sim.limits["torque_limit"])[0]
    for _ in range(5):
        sim.step(command)
    energy = sim.kinetic_energy
    assert energy[1] > 10 * max(energy[0], 1e-12)


@pytest.mark.parametrize("robot", available_robots())
def test_the_simulated_robot_file_carries_the_model_error(robot):
    nominal = make_batch(robot, reference="home", seed=0)
    assert nominal.simulated_robot_toml == nominal.robot_toml
    heavy = make_batch(robot, reference="home", seed=0, perturb="payload")
    assert heavy.robot_toml == nominal.robot_toml  # the controller's model stays the nominal one
    assert heavy.simulated_robot_toml != nominal.simulated_robot_toml
    # the simulated file is a robot file of the same robot
    again = make_batch(heavy.simulated_robot_toml, reference="home", seed=0)
    assert again.robot_toml == heavy.simulated_robot_toml


@pytest.mark.parametrize("robot", available_robots())
def test_a_robot_given_as_text_is_the_robot_of_that_file(robot):
    by_text = make_batch(robot_file_text(robot), reference="home", seed=0)
    assert by_text.robot_toml == make_batch(robot, reference="home", seed=0).robot_toml


def test_a_reference_that_is_not_a_rotation_names_its_item():
    eye = make_batch("agile_eye", reference="home", seed=0)
    bad = np.stack([np.eye(3), np.eye(3), 2 * np.eye(3)])
    with pytest.raises(NotARotationError, match=r"^reference: item 2 is not a rotation matrix"):
        eye.reset(reference=bad)
    # a rotation error is an invalid value too
    assert issubclass(NotARotationError, InvalidValueError)


def test_the_model_on_a_moving_bed_is_the_agile_eyes_own_bed_model():
    from masac.robots.agile_eye import dynamics

    sim = make_batch("agile_eye", num_envs=1, reference="home", seed=0, bed=True)
    rng = np.random.default_rng(1)
    theta = rng.uniform(-0.4, 0.4, (5, 3))
    thetadot = rng.normal(0, 1.0, (5, 3))
    thetaddot = rng.normal(0, 5.0, (5, 3))
    bed = sim.bed_signal(0, [0.1, 0.7, 1.3, 2.9, 4.2])  # (5, 9): angles, rates, accelerations
    assert np.abs(bed[:, 6:]).max() > 0
    for generic, own in [
        (sim.gravity_torque(theta, bed), dynamics.gravity(theta, bed)),
        (sim.bias(theta, thetadot, bed), dynamics.bias(theta, thetadot, bed)),
        (
            sim.inverse_dynamics(theta, thetadot, thetaddot, bed),
            dynamics.inverse_dynamics(theta, thetadot, thetaddot, bed),
        ),
        (sim.gravity_torque(theta, bed[:, :6]), dynamics.gravity(theta, bed[:, :6])),
    ]:
        np.testing.assert_allclose(generic, own, rtol=1e-12, atol=1e-15)
    # the bed tilts gravity and swings the base: its loads differ from the base at rest, and a
    # bed at zero is the base at rest
    assert np.abs(sim.gravity_torque(theta, bed) - sim.gravity_torque(theta)).max() > 1e-3
    np.testing.assert_array_equal(sim.gravity_torque(theta, np.zeros((5, 9))), sim.gravity_torque(theta))
    with pytest.raises(ShapeError, match="^bed: "):
        sim.gravity_torque(theta, bed[:3])
    with pytest.raises(ShapeError, match="^bed: "):
        sim.gravity_torque(theta, bed[:, :4])
    with pytest.raises(NonFiniteError, match="^bed: "):
        sim.gravity_torque(theta, np.full((5, 9), np.nan))
    delta = make_batch("delta", reference="home", seed=0)
    with pytest.raises(InvalidValueError, match="^bed: the delta has no disturbance bed"):
        delta.gravity_torque(np.zeros((1, 3)), np.zeros((1, 9)))


def test_a_batched_model_or_kinematics_error_names_the_row_it_is_about():
    # theta = (pi/2, pi/2, 0) is on a singular curve of the Agile Eye: the third row here
    eye = make_batch("agile_eye", reference="home", seed=0)
    h = np.pi / 2
    theta = np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [h, h, 0.0]])
    for call in (eye.mass_matrix, eye.gravity_torque, eye.jacobian):
        with pytest.raises(SingularityError, match=r"^theta: item 2 is singular"):
            call(theta)
    with pytest.raises(NotARotationError, match=r"^pose: item 1 is not a rotation matrix"):
        eye.ik(np.stack([np.eye(3), 2 * np.eye(3)]))
    delta = make_batch("delta", reference="home", seed=0)
    with pytest.raises(InvalidValueError, match=r"^pose: item 1 is outside the reachable workspace"):
        delta.ik(np.array([[0.0, 0.0, -0.9], [0.0, 0.0, 5.0]]))
