"""Moved to :mod:`masac.robots.agile_eye.kinematics` (the Agile Eye's kinematics); this name is
kept for existing code.

Every name of the moved module is the very same object here (``masac.kinematics.ik is
masac.robots.agile_eye.kinematics.ik``). Patch the moved module, not this one, to change what
the package's own code sees.
"""

from masac.robots.agile_eye import kinematics as _moved
from masac.robots.agile_eye.kinematics import (  # noqa: F401  (re-exported for existing code)
    CAM,
    R_to_camera_euler,
    R_to_euler_zyx,
    WorkingMode,
    _working_mode,
    camera_euler_to_R,
    closure_residual,
    euler_zyx_to_R,
    fk,
    ik,
    jacobian,
    joint_axes,
    singularity_index,
)

__all__ = list(_moved.__all__)
del _moved
