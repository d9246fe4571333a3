"""Classic and model-based controllers: the baselines a learned controller is compared with.

- :class:`VelocityPID` (the paper's baseline, velocity mode) and :class:`TorquePID` (torque
  mode): model-free, one loop per motor; ``TorquePID(window=30, preview=10)`` with
  :data:`~masac.agents.pid.PREVIEW_PID_GAINS` (the named ``pid-torque-preview``) on a fit of the
  whole preview of 10, its velocity fed forward;
- :class:`PDGravity` and :class:`ComputedTorque`: model-based, on the robot's closed-form
  dynamics (:mod:`masac.robots.agile_eye.dynamics`);
- :data:`PREVIEW_CT_GAINS`: computed torque whose reference filter reads the whole preview of
  an env with ``preview=10`` (the named ``computed-torque-preview``), so that its fit no longer
  lags the reference;
- :class:`PredictiveComputedTorque`: computed torque for a known actuation delay, on the state
  the nominal model predicts for when the command acts (:func:`predict_motion`);
- :data:`ROBUST_GAINS`: the gains of the ``-robust`` baselines, tuned for randomized robots
  (:mod:`masac.controllers.robust_gains`).

All follow the learners' ``predict(observation, state=None, episode_start=None,
deterministic=True) -> (actions, state)`` and read the tracking observation only.
"""

from masac.agents.pid import TorquePID, VelocityPID
from masac.controllers.model_based import (
    PREVIEW_CT_GAINS,
    PREVIEW_CT_SAMPLES,
    ComputedTorque,
    PDGravity,
    PredictiveComputedTorque,
    observed_signals,
    predict_motion,
)
from masac.controllers.reference_filter import ReferenceFilter
from masac.controllers.robust_gains import ROBUST_GAINS

__all__ = [
    "VelocityPID",
    "TorquePID",
    "PDGravity",
    "ComputedTorque",
    "PredictiveComputedTorque",
    "PREVIEW_CT_GAINS",
    "PREVIEW_CT_SAMPLES",
    "ReferenceFilter",
    "ROBUST_GAINS",
    "observed_signals",
    "predict_motion",
]
