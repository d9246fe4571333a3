"""Learners and baselines: MASAC / MASAC-EA, SAC / SAC-EA (one algorithm, two agent groupings)
and the PID controllers."""

from masac.agents.masac import MASAC, SAC, MASACConfig
from masac.agents.pid import TorquePID, VelocityPID

__all__ = ["MASAC", "SAC", "MASACConfig", "TorquePID", "VelocityPID"]
