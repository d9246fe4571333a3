"""masac: cooperative multi-agent RL for torque control of parallel robots.

The Rust core (``masac._native``) simulates the robots and stores experience; this package
wraps it. The code every robot shares sits at the top: ``masac.buffer``, ``masac.envs``,
``masac.agents``, ``masac.evaluation``, ``masac.plots``, ``masac.bodies`` and the ``masac``
command line. Each robot's own code is in its folder under ``masac.robots``, beside the registry
and the batched episodes of every robot (``masac.robots.make_batch``):
``masac.robots.agile_eye`` (the Agile Eye's simulator with its disturbance bed, its kinematics
and dynamics) and ``masac.robots.delta`` (the Delta, whose code is its crate's). ``masac.sim``,
``masac.kinematics`` and ``masac.dynamics`` are the Agile Eye's modules under their older names,
kept for existing code. The subpackages are imported on first use (``import masac;
masac.envs.AgileEyeEnv``).
"""

from __future__ import annotations

import importlib

from masac import errors, task
from masac._native import __version__
from masac.errors import MasacError

__all__ = [
    "__version__",
    "errors",
    "task",
    "MasacError",
    "robots",
    "kinematics",
    "dynamics",
    "sim",
    "buffer",
    "envs",
    "agents",
    "evaluation",
    "plots",
    "machine",
    "training",
]

#: the subpackages, imported on first use
_LAZY = set(__all__) - {"__version__", "errors", "task", "MasacError"}


def __getattr__(name: str):
    if name in _LAZY:
        return importlib.import_module(f"masac.{name}")
    raise AttributeError(f"module 'masac' has no attribute {name!r}")
