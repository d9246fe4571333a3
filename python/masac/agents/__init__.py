"""Learners and baselines: MASAC / MASAC-EA, SAC / SAC-EA (one algorithm, two agent groupings)
and the PID controllers.

``MASAC`` and ``SAC`` are imported on first use (they need torch); ``MASACConfig`` and the PIDs
are not, so ``from masac.agents import MASACConfig`` is quick.
"""

from typing import Any

from masac.agents.config import MASACConfig
from masac.agents.pid import TorquePID, VelocityPID

__all__ = ["MASAC", "SAC", "MASACConfig", "TorquePID", "VelocityPID"]


def __getattr__(name: str) -> Any:
    if name in ("MASAC", "SAC"):
        from masac.agents import masac

        value = getattr(masac, name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'masac.agents' has no attribute {name!r}")
