"""The tracking task's reward and metric, as the Rust core defines them (``tracking_task``).

The environments, the replay buffer and the evaluation all use these definitions, so a reward
is the same number wherever it is computed.
"""

from __future__ import annotations

import numpy as np

from masac import _native
from masac._arrays import as_finite_f64

__all__ = ["reward", "rmse_per_joint"]


def reward(achieved, reference, kind: str = "l1", scale: float = 1.0) -> np.ndarray:
    """Per-agent reward ``(...)`` of ``achieved`` vs ``reference`` ``(..., dim)``.

    ``kind="l1"`` is the paper's Eq. 13 as a reward: ``-scale * sum |achieved - reference|``;
    ``"l2"`` uses the Euclidean norm.
    """
    return _native.reward(
        as_finite_f64("achieved", achieved), as_finite_f64("reference", reference), kind, float(scale)
    )


def rmse_per_joint(achieved, reference) -> np.ndarray:
    """Per-joint RMSE ``(joints,)`` of trajectories ``(steps, joints)`` (the paper's Eq. 14)."""
    return _native.rmse_per_joint(as_finite_f64("achieved", achieved), as_finite_f64("reference", reference))
