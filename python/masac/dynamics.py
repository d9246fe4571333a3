"""Moved to :mod:`masac.robots.agile_eye.dynamics` (the Agile Eye's closed-form dynamics); this
name is kept for existing code.

Every name of the moved module is the very same object here (``masac.dynamics.RobotModel is
masac.robots.agile_eye.dynamics.RobotModel``), and the functions use the moved module's one
cached model of the package's robot. Patch the moved module, not this one, to change what the
package's own code sees.
"""

from masac.robots.agile_eye import dynamics as _moved
from masac.robots.agile_eye.dynamics import (  # noqa: F401  (re-exported for existing code)
    RobotModel,
    _nominal,
    bias,
    forward_dynamics,
    gravity,
    inverse_dynamics,
    mass_matrix,
)

__all__ = list(_moved.__all__)
del _moved
