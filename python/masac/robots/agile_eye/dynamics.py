"""The Agile Eye's equations of motion in the motor coordinates, in closed form (Rust).

``tau = M(theta) thetaddot + h(theta, thetadot, bed)``: the model a model-based controller
uses. It is derived from the same robot description and body inertias as the simulator and
models the moving bed's loads with the same code, and it is tested against the rapier
simulation itself (``crates/agile_eye_sim/tests/dynamics.rs``: accelerations under random
torques agree within 1 % away from singularities, with the bed at rest and moving; its holding
torques hold the simulated robot still; energy balances). The derivation is in
``docs/dynamics.md``.

Every function is batched over any leading shape and runs with the GIL released:

- ``theta``, ``thetadot``, ``thetaddot``, ``tau``: ``(..., 3)``;
- ``bed``: the bed's ``(roll, pitch, yaw)``, their rates and, optionally, their accelerations,
  ``(..., 9)`` or ``(..., 6)`` (accelerations taken as zero), or ``None`` (the bed at rest,
  camera up). An env's observation carries the first six (its ``s_d``).

>>> import numpy as np
>>> from masac.robots.agile_eye import dynamics
>>> theta = np.array([[0.1, -0.2, 0.3]])
>>> M = dynamics.mass_matrix(theta)                  # (1, 3, 3), symmetric positive definite
>>> bool(np.allclose(M, M.transpose(0, 2, 1)))
True
>>> tau = dynamics.inverse_dynamics(theta, np.zeros((1, 3)), np.zeros((1, 3)))
>>> bool(np.allclose(tau, dynamics.gravity(theta)))   # at rest, only gravity needs torque
True

A model of another robot description (a perturbed one, or a controller's belief):
``RobotModel(robot=...)`` takes what :class:`masac.robots.agile_eye.sim.AgileEyeSim` takes.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from masac import _native
from masac._arrays import as_finite_f64

__all__ = [
    "RobotModel",
    "mass_matrix",
    "bias",
    "gravity",
    "inverse_dynamics",
    "forward_dynamics",
]


class RobotModel:
    """The closed-form dynamics of one robot description.

    Args:
        robot: ``None`` (the package's ``robot.toml``), a path, TOML text or a dict shaped
            like the file (as :class:`masac.robots.agile_eye.sim.AgileEyeSim` takes).
    """

    def __init__(self, robot: Any = None):
        from masac.robots.agile_eye.sim import robot_toml_text

        self._native = _native.RobotDynamics(robot_toml_text(robot))

    @property
    def robot_toml(self) -> str:
        """The robot description of this model, as TOML text."""
        return self._native.robot_toml

    def _call(self, term: str, theta, thetadot=None, third=None, third_name="", bed=None) -> np.ndarray:
        args = [as_finite_f64("theta", theta)]
        args.append(None if thetadot is None else as_finite_f64("thetadot", thetadot))
        args.append(None if third is None else as_finite_f64(third_name, third))
        args.append(None if bed is None else as_finite_f64("bed", bed))
        return self._native.compute(term, *args)

    def mass_matrix(self, theta) -> np.ndarray:
        """``M(theta)`` ``(..., 3, 3)`` in kg m^2, rotor inertia included."""
        return self._call("mass_matrix", theta)

    def bias(self, theta, thetadot, bed=None) -> np.ndarray:
        """``h(theta, thetadot, bed)`` ``(..., 3)`` in N m: Coriolis and centrifugal torques,
        joint friction, gravity and the moving bed's inertial loads."""
        return self._call("bias", theta, thetadot, bed=bed)

    def gravity(self, theta, bed=None) -> np.ndarray:
        """The torques ``(..., 3)`` that hold the robot still against gravity, in the bed's
        orientation (its motion is ignored)."""
        return self._call("gravity", theta, bed=bed)

    def inverse_dynamics(self, theta, thetadot, thetaddot, bed=None) -> np.ndarray:
        """The torques ``M thetaddot + h`` ``(..., 3)`` that produce ``thetaddot``."""
        return self._call("inverse_dynamics", theta, thetadot, thetaddot, "thetaddot", bed)

    def forward_dynamics(self, theta, thetadot, tau, bed=None) -> np.ndarray:
        """The motor accelerations ``M^-1 (tau - h)`` ``(..., 3)`` under torques ``tau``."""
        return self._call("forward_dynamics", theta, thetadot, tau, "tau", bed)


_NOMINAL: RobotModel | None = None


def _nominal() -> RobotModel:
    global _NOMINAL
    if _NOMINAL is None:
        _NOMINAL = RobotModel()
    return _NOMINAL


def mass_matrix(theta) -> np.ndarray:
    """:meth:`RobotModel.mass_matrix` of the package's robot."""
    return _nominal().mass_matrix(theta)


def bias(theta, thetadot, bed=None) -> np.ndarray:
    """:meth:`RobotModel.bias` of the package's robot."""
    return _nominal().bias(theta, thetadot, bed)


def gravity(theta, bed=None) -> np.ndarray:
    """:meth:`RobotModel.gravity` of the package's robot."""
    return _nominal().gravity(theta, bed)


def inverse_dynamics(theta, thetadot, thetaddot, bed=None) -> np.ndarray:
    """:meth:`RobotModel.inverse_dynamics` of the package's robot."""
    return _nominal().inverse_dynamics(theta, thetadot, thetaddot, bed)


def forward_dynamics(theta, thetadot, tau, bed=None) -> np.ndarray:
    """:meth:`RobotModel.forward_dynamics` of the package's robot."""
    return _nominal().forward_dynamics(theta, thetadot, tau, bed)
