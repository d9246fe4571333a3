"""Building, training and comparing the controllers of the paper by name.

``ALGORITHMS`` names the learners of the paper's comparison (Table I, Fig. 3) and the baselines:

==============  =====================================================  ============
name            what                                                   mode
==============  =====================================================  ============
``masac-ea``    MASAC with Experience Assembling (the paper's method)  torque
``masac``       MASAC without EA                                       torque
``sac-ea``      single-agent SAC with EA                               torque
``sac``         vanilla single-agent SAC                               torque
``pid-velocity`` the paper's PID (Kp 30, Ki 5)                         velocity
``pid-torque``  a torque-mode PID (ours)                               torque
``pd-gravity``  PD + gravity compensation (model-based)                torque
``computed-torque`` computed torque (model-based, filtered feed-forward) torque
``pid-torque-robust`` the torque PID, gains tuned for model error          torque
``pd-gravity-robust`` PD + gravity, gains tuned for model error          torque
``computed-torque-robust`` computed torque, gains tuned for model error  torque
``computed-torque-predictive`` computed torque on a one-period prediction (delay) torque
``computed-torque-preview`` computed torque, its filter on a preview of 10     torque
``pid-torque-preview`` the torque PID on a fit of the preview of 10 (no model)   torque
``pd-torque-preview`` the same without its integral (no model)                  torque
==============  =====================================================  ============

The ``-robust`` gains were tuned for the randomized robots the learned ``robust`` recipe trains
on (:mod:`masac.controllers.robust_gains`); ``computed-torque-predictive`` is
:class:`~masac.controllers.PredictiveComputedTorque` for one period of actuation delay. These
four (``MODEL_ERROR_BASELINES``) are named controllers like the others (``make_controller``,
``masac render``) and the model-error tables (``masac evaluate --perturb``,
:mod:`masac.robustness`) list them; the nominal comparison (``BASELINES``: ``masac evaluate``,
``demo``, ``reproduce``) keeps the first four. ``computed-torque-preview``
(``PREVIEW_BASELINES``) is computed torque whose reference filter reads the 10 samples ahead
that the learned recipes are shown (its env has ``preview=10``): the model-based controller
given the same view of the reference as they are, and ``pid-torque-preview`` the torque PID
on the same filter (:data:`~masac.agents.pid.PREVIEW_PID_GAINS`: no model, the reference's
velocity fed forward), ``pd-torque-preview`` the same without its integral
(:data:`~masac.agents.pid.PREVIEW_PD_GAINS`, the base of the model-free residual recipe); the
model-error tables list them too.
"""

from __future__ import annotations

from typing import Any

from masac.errors import InvalidValueError

LEARNERS = ("masac-ea", "masac", "sac-ea", "sac")
#: the baselines of the nominal comparison (``masac evaluate``, ``demo``, ``reproduce``)
BASELINES = ("pid-velocity", "pid-torque", "pd-gravity", "computed-torque")
#: the baselines given the knowledge of the model error (the model-error tables add them)
MODEL_ERROR_BASELINES = (
    "pid-torque-robust",
    "pd-gravity-robust",
    "computed-torque-robust",
    "computed-torque-predictive",
)
#: the baselines shown the learned recipes' longer preview (their env has ``preview=10``)
PREVIEW_BASELINES = ("computed-torque-preview", "pid-torque-preview", "pd-torque-preview")
#: every named controller (``make_controller``, ``masac render``)
CONTROLLERS = BASELINES + MODEL_ERROR_BASELINES + PREVIEW_BASELINES
#: how tables and plots name the baselines
BASELINE_LABELS = {
    "pid-velocity": "PID (velocity)",
    "pid-torque": "PID (torque, ours)",
    "pd-gravity": "PD + gravity (model-based)",
    "computed-torque": "computed torque (model-based)",
    "pid-torque-robust": "PID (torque, tuned for model error)",
    "pd-gravity-robust": "PD + gravity (tuned for model error)",
    "computed-torque-robust": "computed torque (tuned for model error)",
    "computed-torque-predictive": "computed torque (predicting 1 period of delay)",
    "computed-torque-preview": "computed torque (filter on a preview of 10)",
    "pid-torque-preview": "PID (torque, on a fit of the preview of 10)",
    "pd-torque-preview": "PD (torque, on a fit of the preview of 10)",
}
ALGORITHMS = LEARNERS + CONTROLLERS


def env_for(algo: str, num_envs: int, seed: int | None = None, autoreset: bool = True, **env_kwargs: Any):
    """The batch env an algorithm runs on (agent grouping and control mode follow the name)."""
    from masac.envs import AgileEyeBatchEnv

    if algo not in ALGORITHMS:
        raise InvalidValueError(f"algo: expected one of {ALGORITHMS}, got {algo!r}")
    agents = "single" if algo.startswith("sac") else "per_limb"
    mode = "velocity" if algo == "pid-velocity" else "torque"
    if algo in PREVIEW_BASELINES:
        from masac.controllers import PREVIEW_CT_SAMPLES

        env_kwargs.setdefault("preview", PREVIEW_CT_SAMPLES)
    return AgileEyeBatchEnv(
        num_envs, agents=agents, control_mode=mode, seed=seed, autoreset=autoreset, **env_kwargs
    )


def make_controller(
    algo: str, env, seed: int | None = None, ea_kwargs: dict | None = None, **learner_kwargs: Any
):
    """A learner (not yet trained; :class:`~masac.agents.MASAC` or :class:`~masac.agents.SAC`
    with the :class:`~masac.agents.MASACConfig` defaults unless ``learner_kwargs`` say
    otherwise) or a PID baseline for ``env``."""
    from masac.agents import MASAC, SAC, TorquePID, VelocityPID
    from masac.agents.pid import PREVIEW_PD_GAINS, PREVIEW_PID_GAINS
    from masac.buffer import EAConfig
    from masac.controllers import PREVIEW_CT_GAINS, ComputedTorque, PDGravity, PredictiveComputedTorque
    from masac.controllers.robust_gains import ROBUST_CONTROLLERS

    if getattr(env, "robot_name", "agile_eye") != "agile_eye" and algo in CONTROLLERS:
        from masac.robots.controllers import NAMED_CONTROLLERS, EnvPolicy

        if algo not in NAMED_CONTROLLERS:
            raise InvalidValueError(
                f"algo: {algo!r} is tuned for the Agile Eye only; the {env.robot_name} "
                f"has {', '.join(NAMED_CONTROLLERS)}"
            )
        policy = EnvPolicy(NAMED_CONTROLLERS[algo](), name=BASELINE_LABELS[algo])
        policy.bind(env)  # bound to env, as the Agile Eye's controllers are by their constructors
        return policy
    if algo in ROBUST_CONTROLLERS:
        cls, gains = ROBUST_CONTROLLERS[algo]
        return cls(env, **gains)
    if algo == "computed-torque-predictive":
        return PredictiveComputedTorque(env, delay=1)
    if algo == "computed-torque-preview":
        return ComputedTorque(env, **PREVIEW_CT_GAINS)
    if algo == "pid-torque-preview":
        return TorquePID(env, **PREVIEW_PID_GAINS)
    if algo == "pd-torque-preview":
        return TorquePID(env, **PREVIEW_PD_GAINS)
    if algo == "pid-velocity":
        return VelocityPID(env)
    if algo == "pid-torque":
        return TorquePID(env)
    if algo == "pd-gravity":
        return PDGravity(env)
    if algo == "computed-torque":
        return ComputedTorque(env)
    if algo not in LEARNERS:
        raise InvalidValueError(f"algo: expected one of {ALGORITHMS}, got {algo!r}")
    ea = EAConfig(**(ea_kwargs or {})) if algo.endswith("-ea") else None
    learner = SAC if algo.startswith("sac") else MASAC
    return learner(env, ea=ea, seed=seed, **learner_kwargs)
