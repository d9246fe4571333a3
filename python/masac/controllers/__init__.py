"""Classic and model-based controllers: the baselines a learned controller is compared with.

- :class:`VelocityPID` (the paper's baseline, velocity mode) and :class:`TorquePID` (torque
  mode): model-free, one loop per motor;
- :class:`PDGravity` and :class:`ComputedTorque`: model-based, on the robot's closed-form
  dynamics (:mod:`masac.dynamics`).

All follow the learners' ``predict(observation, state=None, episode_start=None,
deterministic=True) -> (actions, state)`` and read the tracking observation only.
"""

from masac.agents.pid import TorquePID, VelocityPID
from masac.controllers.model_based import ComputedTorque, PDGravity, observed_signals
from masac.controllers.reference_filter import ReferenceFilter

__all__ = ["VelocityPID", "TorquePID", "PDGravity", "ComputedTorque", "ReferenceFilter", "observed_signals"]
