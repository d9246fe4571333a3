"""The kinematics through the Python API: the same properties the Rust tests pin down, plus the
boundary's behaviour on bad input."""

from __future__ import annotations

import numpy as np
import pytest
from masac import errors
from masac import kinematics as kin


def workspace_poses(n: int, seed: int = 0) -> np.ndarray:
    """Random orientations of the nominal workspace (tilt <= 70 deg, |torsion| <= 30 deg)."""
    rng = np.random.default_rng(seed)
    phi = rng.uniform(0, 2 * np.pi, n)
    tilt = rng.uniform(0, np.radians(70), n)
    torsion = rng.uniform(-np.radians(30), np.radians(30), n)
    # R_c = Rz(phi) Ry(tilt) Rz(torsion - phi), as ZYZ; built from ZYX Euler pieces.
    rz1 = kin.euler_zyx_to_R(np.stack([phi, 0 * phi, 0 * phi], -1))
    ry = kin.euler_zyx_to_R(np.stack([0 * phi, tilt, 0 * phi], -1))
    rz2 = kin.euler_zyx_to_R(np.stack([torsion - phi, 0 * phi, 0 * phi], -1))
    rc = rz1 @ ry @ rz2
    return kin.CAM @ rc @ kin.CAM.T


def rotation_angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    q = np.swapaxes(a, -1, -2) @ b
    s = 0.5 * np.linalg.norm(
        np.stack([q[..., 2, 1] - q[..., 1, 2], q[..., 0, 2] - q[..., 2, 0], q[..., 1, 0] - q[..., 0, 1]], -1),
        axis=-1,
    )
    c = 0.5 * (np.trace(q, axis1=-2, axis2=-1) - 1)
    return np.arctan2(s, c)


def test_fk_of_ik_is_identity_over_10000_poses():
    R = workspace_poses(10_000)
    theta = kin.ik(R)
    assert theta.shape == (10_000, 3)
    assert rotation_angle(kin.fk(theta), R).max() < 1e-12
    assert np.abs(kin.closure_residual(theta, R)).max() < 1e-12


def test_jacobian_is_identity_at_home_and_matches_finite_differences():
    np.testing.assert_allclose(kin.jacobian(np.zeros(3), np.eye(3)), np.eye(3), atol=1e-15)
    R = workspace_poses(50, seed=1)
    theta = kin.ik(R)
    J = kin.jacobian(theta, R)
    h = 1e-6
    for j in range(3):
        d = np.zeros(3)
        d[j] = h
        dR = (kin.fk(theta + d, R) - kin.fk(theta - d, R)) / (2 * h)
        W = dR @ np.swapaxes(R, -1, -2)
        omega = 0.5 * np.stack(
            [W[:, 2, 1] - W[:, 1, 2], W[:, 0, 2] - W[:, 2, 0], W[:, 1, 0] - W[:, 0, 1]], -1
        )
        err = np.linalg.norm(omega - J[:, :, j], axis=-1) / np.maximum(np.linalg.norm(J[:, :, j], axis=-1), 1)
        assert err.max() < 1e-6


def test_singularity_index_vanishes_on_singular_curves():
    # v_1 = -R e3 = +u1 along the family R = Rx(psi) Ry(-90 deg): a curve of leg 1.
    psi = np.linspace(0, 2 * np.pi, 37)
    ry = kin.euler_zyx_to_R([0, -np.pi / 2, 0])
    R = kin.euler_zyx_to_R(np.stack([0 * psi, 0 * psi, psi], -1)) @ ry
    assert np.abs(kin.singularity_index(R)).max() < 1e-12
    with pytest.raises(errors.SingularityError):
        kin.jacobian(kin.ik(R[3]), R[3])
    assert kin.singularity_index(workspace_poses(2000)).min() >= 0.07


def test_batched_calls_equal_per_item_calls_and_keep_leading_shape():
    R = workspace_poses(12).reshape(3, 4, 3, 3)
    theta = kin.ik(R)
    assert theta.shape == (3, 4, 3)
    for idx in np.ndindex(3, 4):
        np.testing.assert_array_equal(theta[idx], kin.ik(R[idx]))
        np.testing.assert_array_equal(kin.fk(theta)[idx], kin.fk(theta[idx]))
    assert kin.singularity_index(R).shape == (3, 4)


def test_other_working_modes_add_pi_and_still_close_the_loop():
    R = workspace_poses(20, seed=2)
    base = kin.ik(R)
    for mode in range(8):
        th = kin.ik(R, working_mode=mode)
        assert np.abs(kin.closure_residual(th, R)).max() < 1e-12
        flips = [(mode >> i) & 1 for i in range(3)]
        np.testing.assert_array_equal(th, kin.ik(R, working_mode=flips))
        diff = np.mod(th - base + np.pi, 2 * np.pi) - np.pi
        np.testing.assert_allclose(np.abs(diff), np.pi * np.array(flips) * np.ones((20, 1)), atol=1e-12)


def test_euler_and_camera_conversions_round_trip():
    rng = np.random.default_rng(3)
    e = rng.uniform([-1, -1.2, -1], [1, 1.2, 1], size=(500, 3))
    np.testing.assert_allclose(kin.R_to_euler_zyx(kin.euler_zyx_to_R(e)), e, atol=1e-12)
    np.testing.assert_allclose(kin.R_to_camera_euler(kin.camera_euler_to_R(e)), e, atol=1e-12)
    # Camera yaw turns about the pointing axis, which is CAM[:, 2] at home.
    d0 = kin.CAM[:, 2]
    np.testing.assert_allclose(kin.camera_euler_to_R([0.7, 0, 0]) @ d0, d0, atol=1e-15)
    np.testing.assert_allclose(d0, -np.ones(3) / np.sqrt(3), atol=1e-15)


@pytest.mark.parametrize(
    "call, exc, name",
    [
        (lambda: kin.ik(np.eye(4)), errors.ShapeError, "R"),
        (lambda: kin.ik(np.eye(3) * 1.01), errors.NotARotationError, "R"),
        (lambda: kin.ik([[np.nan, 0, 0], [0, 1, 0], [0, 0, 1]]), errors.NonFiniteError, "R"),
        (lambda: kin.ik(np.array([["a"] * 3] * 3)), errors.DTypeError, "R"),
        (lambda: kin.ik(np.eye(3), working_mode=8), errors.InvalidValueError, "working_mode"),
        (lambda: kin.fk([0, 0]), errors.ShapeError, "theta"),
        (lambda: kin.fk([0, 0, np.inf]), errors.NonFiniteError, "theta"),
        (lambda: kin.fk(np.zeros((2, 3)), np.stack([np.eye(3)] * 3)), errors.ShapeError, "R_ref"),
        (lambda: kin.jacobian(np.zeros((2, 3)), np.eye(3)), errors.ShapeError, "R"),
        (lambda: kin.camera_euler_to_R([1, 2]), errors.ShapeError, "euler"),
    ],
)
def test_bad_input_raises_typed_errors_naming_the_argument(call, exc, name):
    with pytest.raises(exc) as info:
        call()
    assert str(info.value).startswith(name)
    assert isinstance(info.value, errors.MasacError)


def test_integer_and_float32_input_are_accepted():
    np.testing.assert_array_equal(kin.ik(np.eye(3, dtype=np.int64)), np.zeros(3))
    np.testing.assert_allclose(kin.fk(np.zeros(3, dtype=np.float32)), np.eye(3))


def test_reward_and_rmse_come_from_the_rust_task_definition():
    from masac import task

    a = np.array([[0.1], [0.5]])
    r = np.array([[0.0], [0.0]])
    np.testing.assert_allclose(task.reward(a, r), [-0.1, -0.5])
    np.testing.assert_allclose(task.reward(a, r, "l2", 2.0), [-0.2, -1.0])
    with pytest.raises(errors.InvalidValueError):
        task.reward(a, r, "huber")
    e = task.rmse_per_joint(np.array([[0.0, 1.0], [2.0, 1.0]]), np.zeros((2, 2)))
    np.testing.assert_allclose(e, [np.sqrt(2.0), 1.0])
