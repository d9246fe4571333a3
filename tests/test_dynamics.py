"""masac.dynamics: the closed-form model through the Python API, against the simulator."""

import numpy as np
import pytest
from masac import dynamics
from masac.dynamics import RobotModel
from masac.errors import NonFiniteError, ShapeError, SingularityError
from masac.sim import AgileEyeSim


def test_terms_keep_the_leading_shape_and_match_single_calls():
    rng = np.random.default_rng(0)
    theta = rng.uniform(-0.5, 0.5, (4, 2, 3))
    thetadot = rng.uniform(-2, 2, (4, 2, 3))
    bed = np.concatenate([rng.uniform(-0.2, 0.2, (4, 2, 3)), rng.uniform(-1, 1, (4, 2, 6))], axis=-1)
    assert dynamics.mass_matrix(theta).shape == (4, 2, 3, 3)
    h = dynamics.bias(theta, thetadot, bed)
    assert h.shape == (4, 2, 3)
    np.testing.assert_array_equal(h[2, 1], dynamics.bias(theta[2, 1], thetadot[2, 1], bed[2, 1]))
    # six bed values: its accelerations are zero
    np.testing.assert_array_equal(
        dynamics.bias(theta, thetadot, bed[..., :6]),
        dynamics.bias(theta, thetadot, np.concatenate([bed[..., :6], np.zeros((4, 2, 3))], axis=-1)),
    )


def test_inverse_dynamics_undoes_forward_dynamics_and_gravity_is_the_static_part():
    rng = np.random.default_rng(1)
    theta, thetadot = rng.uniform(-0.5, 0.5, (16, 3)), rng.uniform(-2, 2, (16, 3))
    tau = rng.uniform(-1, 1, (16, 3))
    bed = rng.uniform(-0.2, 0.2, (16, 9))
    acc = dynamics.forward_dynamics(theta, thetadot, tau, bed)
    np.testing.assert_allclose(dynamics.inverse_dynamics(theta, thetadot, acc, bed), tau, atol=1e-12)
    tilt = np.concatenate([bed[:, :3], np.zeros((16, 6))], axis=1)
    np.testing.assert_allclose(
        dynamics.bias(theta, np.zeros((16, 3)), tilt), dynamics.gravity(theta, tilt), atol=1e-15
    )


def test_accelerations_match_one_simulator_step():
    # the same check as the Rust tests, through the Python API: a short run-in, then one
    # control period split into physics steps is too coarse, so use a 1 ms control period
    sim = AgileEyeSim(num_envs=8, bed=False, reference=False, seed=3, control_period=0.001)
    rng = np.random.default_rng(3)
    theta0 = rng.uniform(-0.4, 0.4, (8, 3))
    sim.reset(theta=theta0, thetadot=rng.uniform(-2, 2, (8, 3)))
    tau = rng.uniform(-0.5, 0.5, (8, 3))
    for _ in range(3):
        sim.step(tau)
    theta, thetadot = sim.theta.copy(), sim.thetadot.copy()
    sim.step(tau)
    a_sim = (sim.thetadot - thetadot) / 0.001
    a_model = dynamics.forward_dynamics(theta, thetadot, tau)
    err = np.linalg.norm(a_sim - a_model, axis=1) / np.linalg.norm(a_model, axis=1)
    assert err.max() < 0.01, err


def test_a_perturbed_model_is_the_perturbed_robot():
    heavy = AgileEyeSim(num_envs=1, perturb="payload", bed=False, reference=False)
    model = RobotModel(heavy.robot_toml)
    theta = np.array([[0.2, -0.1, 0.15]])
    assert np.abs(model.gravity(theta) - dynamics.gravity(theta)).max() > 1e-3
    for m, drifts in [(model, False), (RobotModel(), True)]:
        heavy.reset(theta=theta)
        for _ in range(30):
            heavy.step(m.gravity(heavy.theta))
        drift = np.abs(heavy.theta - theta).max()
        assert (drift > 1e-3) if drifts else (drift < 1e-5), drift


def test_bad_input_names_the_argument():
    with pytest.raises(ShapeError, match="thetadot"):
        dynamics.bias(np.zeros((2, 3)), np.zeros((3, 3)))
    with pytest.raises(NonFiniteError, match="tau"):
        dynamics.forward_dynamics(np.zeros(3), np.zeros(3), [0.0, np.nan, 0.0])
    with pytest.raises(ShapeError, match="bed"):
        dynamics.gravity(np.zeros((2, 3)), np.zeros((2, 7)))
    with pytest.raises(ShapeError, match="theta"):
        dynamics.mass_matrix(np.zeros((2, 4)))
    # a singular pose: platform axis v_1 on motor axis u_1 (theta_2 = pi/2 turns it there)
    singular = np.array([[0.0, 0.0, 0.0], [0.0, np.pi / 2, 0.0]])
    with pytest.raises(SingularityError, match=r"theta: item 1"):
        dynamics.mass_matrix(singular)
