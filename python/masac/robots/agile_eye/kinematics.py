"""Kinematics of the Agile Eye (docs/robot_and_task.md §1, §3, §7.1), computed by the Rust core.

All functions accept a single item or a batch: ``R`` of shape ``(3, 3)`` or ``(..., 3, 3)``,
``theta`` of shape ``(3,)`` or ``(..., 3)``, Euler angles of shape ``(3,)`` or ``(..., 3)``
ordered ``(yaw, pitch, roll)`` for ``R = Rz(yaw) Ry(pitch) Rx(roll)``. Results keep the leading
shape. Bad input raises :mod:`masac.errors` exceptions that name the argument.

Frames: ``R`` is the platform's orientation in the base frame B (home ``R = I``, ``theta = 0``);
camera-frame angles describe ``R_c`` with ``R = CAM R_c CAM^T``, where the columns of ``CAM``
are the camera axes in B and ``CAM[:, 2]`` is the pointing axis at home.

>>> import numpy as np
>>> from masac.robots.agile_eye import kinematics as kin
>>> R = kin.camera_euler_to_R([0.1, 0.2, -0.3])
>>> bool(np.allclose(kin.fk(kin.ik(R)), R))
True
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from masac import _native
from masac._arrays import as_f64
from masac.errors import InvalidValueError

__all__ = [
    "CAM",
    "ik",
    "fk",
    "jacobian",
    "closure_residual",
    "joint_axes",
    "singularity_index",
    "euler_zyx_to_R",
    "R_to_euler_zyx",
    "camera_euler_to_R",
    "R_to_camera_euler",
]

#: The camera frame in B: columns x_C, y_C, z_C (z_C is the pointing axis at home).
CAM: np.ndarray = _native.cam_matrix()
CAM.setflags(write=False)

WorkingMode = int | Sequence[int]


def _working_mode(mode: WorkingMode) -> int:
    """An int 0..7 (bit i adds pi to theta_i) or three 0/1 flags ``(b1, b2, b3)``."""
    if isinstance(mode, (int, np.integer)) and not isinstance(mode, bool):
        if not 0 <= int(mode) <= 7:
            raise InvalidValueError(f"working_mode: must be in 0..7, got {mode}")
        return int(mode)
    flags = list(mode)
    if len(flags) != 3 or any(f not in (0, 1, True, False) for f in flags):
        raise InvalidValueError(f"working_mode: expected an int 0..7 or three 0/1 flags, got {mode!r}")
    return sum(int(f) << i for i, f in enumerate(flags))


def ik(R, working_mode: WorkingMode = 0) -> np.ndarray:
    """Motor angles ``(..., 3)`` that put the platform at ``R``.

    ``working_mode=0`` is the home working mode (the one connected to ``theta = 0``, the one the
    robot runs in); the other seven add ``pi`` to some ``theta_i`` (bit ``i``, or flags).
    """
    return _native.ik(as_f64("R", R), _working_mode(working_mode))


def fk(theta, R_ref=None) -> np.ndarray:
    """Platform orientation ``(..., 3, 3)`` from motor angles, closed form.

    Of the four assembly modes, returns the one nearest ``R_ref`` (``(3, 3)`` for all items or
    one per item; home ``I`` by default). Pass the previous pose to follow a trajectory.
    """
    ref = None if R_ref is None else as_f64("R_ref", R_ref)
    return _native.fk(as_f64("theta", theta), ref)


def jacobian(theta, R) -> np.ndarray:
    """``J = A^-1 B`` ``(..., 3, 3)``: the platform's angular velocity in B is ``J @ thetadot``.

    Raises :class:`~masac.errors.SingularityError` on the singular curves.
    """
    return _native.jacobian(as_f64("theta", theta), as_f64("R", R))


def closure_residual(theta, R) -> np.ndarray:
    """The loop-closure residuals ``w_i . v_i`` ``(..., 3)``: zero on a consistent pose."""
    return _native.closure_residual(as_f64("theta", theta), as_f64("R", R))


def joint_axes(theta, R) -> np.ndarray:
    """The joint axes in B ``(..., 3, 3, 3)``: ``[..., i, 0]`` is the motor axis ``u_i``,
    ``[..., i, 1]`` the elbow axis ``w_i`` and ``[..., i, 2]`` the platform axis ``v_i`` of leg ``i``."""
    return _native.joint_axes(as_f64("theta", theta), as_f64("R", R))


def singularity_index(R) -> np.ndarray:
    """``s2 = r11 r22 r33 + r12 r23 r31`` ``(...)``: zero only on the six singular curves."""
    return _native.singularity_index(as_f64("R", R))


def euler_zyx_to_R(euler) -> np.ndarray:
    """``Rz(yaw) Ry(pitch) Rx(roll)`` ``(..., 3, 3)`` from ``(yaw, pitch, roll)``."""
    return _native.euler_to_r(as_f64("euler", euler), False)


def R_to_euler_zyx(R) -> np.ndarray:
    """``(yaw, pitch, roll)`` ``(..., 3)`` of ``R``, pitch in ``[-pi/2, pi/2]``."""
    return _native.r_to_euler(as_f64("R", R), False)


def camera_euler_to_R(euler) -> np.ndarray:
    """Platform orientation in B from camera-frame ``(yaw, pitch, roll)``
    (docs/robot_and_task.md §7.1)."""
    return _native.euler_to_r(as_f64("euler", euler), True)


def R_to_camera_euler(R) -> np.ndarray:
    """Camera-frame ``(yaw, pitch, roll)`` of a platform orientation in B."""
    return _native.r_to_euler(as_f64("R", R), True)
