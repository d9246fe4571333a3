"""masac: cooperative multi-agent RL for torque control of parallel robots.

The Rust core (``masac._native``) simulates the Agile Eye and stores experience; this package
wraps it with NumPy-friendly functions, environments, learners and tools.
"""

from __future__ import annotations

from masac import errors, kinematics
from masac._native import __version__
from masac.errors import MasacError

__all__ = ["__version__", "errors", "kinematics", "MasacError"]
