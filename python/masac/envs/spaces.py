"""Observation and action spaces of the robot environments (shared by every env class)."""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

#: bounds of the observation components (rad, rad/s); the simulator marks an env failed long
#: before a speed could reach them.
ANGLE_BOUND = np.pi
SPEED_BOUND = 1.0e3


def observation_box(
    legs: int, references: int, previous_action: bool = False, dtype=np.float64, dyn_dim: int = 6
) -> spaces.Box:
    """``(theta x legs, thetadot x legs, references x (reference samples x legs)[, last actions x
    legs], s_d)``; ``references``: how many reference samples an agent observes (the preview
    and the history); ``s_d`` the shared dynamic state of ``dyn_dim`` values, angles then their
    rates (the Agile Eye's bed: 3 + 3; none for a robot on a fixed base)."""
    high = np.concatenate(
        [
            np.full(legs, ANGLE_BOUND),
            np.full(legs, SPEED_BOUND),
            np.full(legs * references, ANGLE_BOUND),
            np.full(legs if previous_action else 0, 1.0),
            np.full(dyn_dim // 2, ANGLE_BOUND),
            np.full(dyn_dim - dyn_dim // 2, SPEED_BOUND),
        ]
    )
    return spaces.Box(-high, high, dtype=dtype)


def action_box(dim: int) -> spaces.Box:
    """Normalised commands in ``[-1, 1]``: ``tau = a * torque_limit`` or ``omega = a * velocity_limit``."""
    return spaces.Box(-1.0, 1.0, shape=(dim,), dtype=np.float32)
