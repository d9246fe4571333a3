"""masac: cooperative multi-agent RL for torque control of parallel robots.

The Rust core (``masac._native``) simulates the Agile Eye and stores experience; this package
wraps it: ``masac.kinematics``, ``masac.sim``, ``masac.buffer``, ``masac.envs``,
``masac.agents``, ``masac.evaluation``, ``masac.plots`` and the ``masac`` command line. The
heavier subpackages are imported on first use (``import masac; masac.envs.AgileEyeEnv``).
"""

from __future__ import annotations

import importlib

from masac import errors, kinematics, task
from masac._native import __version__
from masac.errors import MasacError

__all__ = [
    "__version__",
    "errors",
    "kinematics",
    "task",
    "MasacError",
    "sim",
    "buffer",
    "envs",
    "agents",
    "evaluation",
    "plots",
    "training",
]

_LAZY = {"sim", "buffer", "envs", "agents", "evaluation", "plots", "training"}


def __getattr__(name: str):
    if name in _LAZY:
        return importlib.import_module(f"masac.{name}")
    raise AttributeError(f"module 'masac' has no attribute {name!r}")
