"""The robots masac drives, by name, and batched episodes of any of them.

Every robot behind the robot interface (``crates/parallel_robot``) runs the same episode layer
(``parallel_robot::batch``): a reference of the platform's pose (a random smooth one inside the
task's bounds, the home pose, or one of the robot's named paths, such as the Delta's Adept
cycle), the motors' reference its inverse kinematics plus the task's IK noise, torque or
velocity mode through the drives, the robot file's 100 Hz control period and 1 ms physics step,
failures with their reasons, and the robot's model-error presets. :func:`make_batch` builds one
by robot name or robot file; arrays have the robot's own sizes, ``(num_envs, dof)`` for the
motors and ``(num_envs, *pose_shape)`` for the platform's pose (a position ``(3,)`` for the
Delta, a rotation ``(3, 3)`` for the Agile Eye).

>>> from masac.robots import available_robots, make_batch
>>> "delta" in available_robots()
True
>>> sim = make_batch("delta", num_envs=2, reference="adept", seed=0)
>>> sim.theta.shape, sim.pose.shape, sim.pose_unit
((2, 3), (2, 3), 'm')

The Agile Eye runs the same layer, its disturbance bed included (the interface's
``DisturbanceBed``); its envs read it through :class:`masac.robots.agile_eye.sim.AgileEyeSim`,
with the arrays and arguments they have always read (the bed's angles, rotation matrices,
Euler-angle references). Each robot's own Python code is in its folder here
(:mod:`masac.robots.agile_eye`, :mod:`masac.robots.delta`).
"""

from __future__ import annotations

import operator
import os
from pathlib import Path
from typing import Any

import numpy as np

from masac import _native
from masac._arrays import as_f64, as_finite_f64
from masac.errors import InvalidValueError, ShapeError
from masac.robots.arguments import _options_text, _seed_u64, reset_targets

__all__ = ["available_robots", "robot_file_text", "robot_kind", "make_batch", "RobotSim"]


def available_robots() -> tuple[str, ...]:
    """The names of the robots built into the package (``robot=`` of :func:`make_batch`)."""
    return tuple(_native.robot_names())


def robot_file_text(robot: str) -> str:
    """The robot file of a built-in robot, as TOML text (a start for a robot file of your own)."""
    if not isinstance(robot, str):
        raise InvalidValueError(f"robot: expected a robot name, got {type(robot).__name__}")
    return _native.robot_file_text(robot)


def robot_kind(robot: Any) -> str:
    """Which registered robot ``robot`` is an instance of: a name of :func:`available_robots`
    (``"agile_eye"``, ``"delta"``).

    ``robot``: ``None`` (the Agile Eye of the package's own file), a name of
    :func:`available_robots`, or a robot file (a path, TOML text or a dict shaped like the file),
    read as the core reads it (``masac._native.robot_file_kind``): the robot its top-level
    ``robot`` key names (``robot = "delta"``), or, in a file written before that key, a Delta
    when its ``[geometry]`` has ``forearm_length``, otherwise an Agile Eye. The envs use it to
    pick the simulator's class: the Agile Eye's (:class:`~masac.robots.agile_eye.sim.AgileEyeSim`,
    its arrays and disturbance bed) or :func:`make_batch`'s, over the same native episodes."""
    from masac.robots.arguments import robot_toml_text

    if robot is None:
        return "agile_eye"
    if isinstance(robot, str) and robot in available_robots():
        return robot
    if (
        isinstance(robot, str)
        and "\n" not in robot
        and not (os.path.exists(robot) or robot.endswith(".toml") or os.sep in robot)
    ):
        raise InvalidValueError(
            f"robot: unknown robot {robot!r}; expected one of {list(available_robots())} or a path to a robot file"
        )
    # Errors name `robot`: text that is not TOML, or a `robot` key naming no registered robot.
    return _native.robot_file_kind(robot_toml_text(robot))


def _robot_arg(robot: Any) -> str:
    """A built-in name as it is, a robot file as its absolute path."""
    if isinstance(robot, str) and robot in available_robots():
        return robot
    if isinstance(robot, os.PathLike) or (isinstance(robot, str) and os.path.exists(robot)):
        return str(Path(robot).resolve())
    if isinstance(robot, str):
        return robot  # the core says which names it knows, or that the file cannot be read
    raise InvalidValueError(f"robot: expected a robot name or a path, got {type(robot).__name__}")


#: The failure reason of an episode stopped by a motor's position limit (``failure_reasons``).
POSITION_LIMIT_REASON = "motor beyond its position limit"

#: The read-only state and description :class:`RobotSim` forwards from the native batch.
_FORWARDED = frozenset(
    """robot_name robot_toml num_envs dof limbs task_space pose_unit closure_unit reference
    reference_names model_error_presets control_mode physics_dt control_period episode_steps
    closure_threshold limits theta thetadot measured_theta measured_thetadot motor_torque pose
    reference_pose pose_error time closure_error max_drift failed failure_reasons body_names
    randomized randomization_presets bed has_bed bed_angles bed_rates simulated_robot_toml
    steps_per_control substeps projection kinetic_energy""".split()
)


class RobotSim:
    """Episodes of one robot (built by :func:`make_batch`): the native ``RobotSimBatch`` with
    its arguments turned into the arrays the core reads, every mistake a class of
    :mod:`masac.errors` naming the argument.

    State and description (``theta``, ``thetadot``, ``measured_theta``, ``pose``,
    ``reference_pose``, ``pose_error``, ``time``, ``closure_error``, ``failed``,
    ``failure_reasons``, ``limits``, ``dof``, ``pose_unit``, ...) are the native batch's
    (``masac/_native.pyi``): motor arrays ``(num_envs, dof)``, poses ``(num_envs, *pose_shape)``.
    """

    def __init__(self, native: _native.RobotSimBatch):
        self._native = native
        # read on every step: kept as plain attributes (they never change)
        self.num_envs = native.num_envs
        self.dof = native.dof

    def __getattr__(self, name: str) -> Any:
        if name in _FORWARDED:
            return getattr(self._native, name)
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

    def __dir__(self):
        return sorted(set(super().__dir__()) | _FORWARDED)

    @property
    def perturbations(self) -> dict[str, np.ndarray]:
        """This episode's randomized model error of every env: field name -> ``(n,)`` values
        (no error, scales of 1, without ``randomize``)."""
        names, values = self._native.perturbations()
        return {k: values[:, j].copy() for j, k in enumerate(names)}

    def _motors(self, name: str, value: Any, rows: int | None = None) -> np.ndarray:
        arr = as_f64(name, value)
        if rows is not None and arr.shape != (rows, self.dof):
            raise ShapeError(f"{name}: expected shape ({rows}, {self.dof}), got {arr.shape}")
        return arr

    def reset(
        self,
        seed: Any = None,
        env_ids: Any = None,
        theta: Any = None,
        thetadot: Any = None,
        reference: Any = None,
    ) -> None:
        """Starts new episodes (all envs, or ``env_ids``). ``seed``: an int (env ``i`` uses
        stream ``i`` of it), one int per reset env, or ``None`` (each env's generator runs on).
        ``theta``/``thetadot`` ``(len(env_ids), dof)``: the start state (``thetadot`` defaults
        to zero), else the noise-free reference of t = 0 at rest. ``reference``: a trajectory of
        your own, the platform's poses at the control instants ``(T, *pose_shape)`` for every
        reset env, or ``(len(env_ids), T, *pose_shape)``, one each (positions in m for the
        Delta, rotation matrices for the Agile Eye); the last pose is held, every pose must be
        reachable, and the env follows it until its next reset (then the batch's ``reference``
        again). The metric scores the envs against it."""
        ids, kw = reset_targets(self.num_envs, env_ids, seed)
        m = self.num_envs if ids is None else len(ids)
        if theta is not None or thetadot is not None:
            if theta is None:
                raise InvalidValueError("thetadot: give theta too")
            th = self._motors("theta", theta, m)
            thd = np.zeros_like(th) if thetadot is None else self._motors("thetadot", thetadot, m)
            kw["theta"], kw["thetadot"] = th, thd
        if reference is not None:
            kw["reference"] = as_finite_f64("reference", reference)
        self._native.reset(env_ids=ids, **kw)

    def step(self, command: Any) -> None:
        """One control period under ``command`` ``(num_envs, dof)`` (N m in torque mode, rad/s
        in velocity mode). Non-finite commands raise ``NonFiniteError`` before anything moves;
        failed envs stay frozen until their reset."""
        self._native.step(self._motors("command", command, self.num_envs))

    def advance(self, command: Any) -> None:
        """:meth:`step` (the name the batch env calls on every simulator)."""
        self.step(command)

    def rollout(self, commands: Any) -> tuple[np.ndarray, np.ndarray]:
        """All ``T`` control periods of ``commands`` ``(T, num_envs, dof)`` in one call; returns
        ``(theta, thetadot)``, each ``(T, num_envs, dof)``, the states after each period."""
        c = as_f64("commands", commands)
        if c.ndim != 3 or c.shape[1:] != (self.num_envs, self.dof):
            raise ShapeError(f"commands: expected shape (T, {self.num_envs}, {self.dof}), got {c.shape}")
        return self._native.rollout(c)

    def bed_signal(self, env: Any, times: Any) -> np.ndarray:
        """The bed of env ``env`` at ``times`` (s since its reset): ``(len(times), 9)`` = the
        (roll, pitch, yaw), their rates, their accelerations (zeros where it does not move)."""
        try:
            e = operator.index(env)
        except TypeError:
            raise InvalidValueError(f"env: expected an int, got {env!r}") from None
        if not 0 <= e < self.num_envs:
            raise InvalidValueError(f"env: {e} out of range for {self.num_envs} envs")
        return self._native.bed_signal(e, as_finite_f64("times", times).reshape(-1).tolist())

    @property
    def theta_ref_clean(self) -> np.ndarray:
        """The noise-free motor reference of the current instant ``(num_envs, dof)``."""
        return self._native.reference_window([0], True)[:, 0]

    @property
    def s_d(self) -> np.ndarray:
        """The shared dynamic state the agents observe ``(num_envs, 0)``: the generic envs run
        their robots on a fixed base, so there is none (a batch made with ``bed=True`` has its
        bed's state in :attr:`bed_angles` and :attr:`bed_rates`; the Agile Eye's envs observe
        theirs through :attr:`masac.robots.agile_eye.sim.AgileEyeSim.s_d`)."""
        return np.zeros((self.num_envs, 0))

    @property
    def beyond_position_limit(self) -> np.ndarray:
        """``(num_envs,)`` bool: a motor is beyond its position limits. The Delta's episode stops
        there; the Agile Eye's runs on and the task truncates it at the end of the period."""
        return np.array(self._native.beyond_position_limit, dtype=bool)

    @property
    def numerical_failure(self) -> np.ndarray:
        """``(num_envs,)`` bool: the episode stopped for a numerical reason (a non-finite state,
        closure error above the threshold, a singular configuration), not a position limit."""
        reasons = self._native.failure_reasons
        return np.array([bool(r) and r != POSITION_LIMIT_REASON for r in reasons], dtype=bool)

    @property
    def task_pose_name(self) -> str:
        """What :meth:`task_pose` is, as info keys name it (``"platform_position"``,
        ``"platform_rotation"``)."""
        return "platform_position" if self.task_space == "R^3" else "platform_rotation"

    def task_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """The platform's pose and its noise-free reference, ``(num_envs, *pose_shape)`` each,
        in the robot's own coordinates (:attr:`pose_unit`)."""
        return self._native.pose, self._native.reference_pose

    def body_poses(self) -> np.ndarray:
        """Every rigid body's pose in the world frame as rapier holds it (carried by the bed where
        it moves, else the base frame), ``(num_envs, bodies, 7)``: the position ``(x, y, z)``
        (m) then the unit quaternion ``(w, x, y, z)``, the bodies in the order of
        :attr:`body_names`. Reading them leaves the simulation as it is."""
        return self._native.body_poses()

    def body_shapes(self) -> dict:
        """What each body of :attr:`body_names` looks like in its own frame, from the simulated
        robot's file (its payload included): :class:`masac.bodies.Shape` s by body name."""
        from masac.bodies import shapes_from_native

        return shapes_from_native(self._native.body_shapes)

    def reference_window(self, offsets: Any, clean: bool = False) -> np.ndarray:
        """Motor references ``(num_envs, len(offsets), dof)`` at control instants ``k + offset``
        (``k`` now, each offset within one episode), IK noise included unless ``clean``."""
        try:
            offs = [operator.index(o) for o in offsets]
        except TypeError:
            raise InvalidValueError(f"offsets: expected integers, got {offsets!r}") from None
        limit = self.episode_steps
        bad = [o for o in offs if abs(o) > limit]
        if bad:
            raise InvalidValueError(f"offsets: must lie within +-{limit} (one episode), got {bad}")
        return self._native.reference_window(offs, bool(clean))

    def tracking_rmse(self) -> tuple[np.ndarray, np.ndarray]:
        """Each episode so far: per-motor RMSE against the noise-free reference
        ``(num_envs, dof)`` and the platform's pose RMSE ``(num_envs,)`` in ``pose_unit``."""
        return self._native.tracking_rmse()

    def ik(self, pose: Any) -> np.ndarray:
        """The motor angles ``(..., dof)`` of platform poses ``(..., *pose_shape)``: the robot's
        closed-form inverse kinematics (the Delta: per limb, elbows out)."""
        return self._native.ik(as_finite_f64("pose", pose))

    def fk(self, theta: Any) -> np.ndarray:
        """The platform poses ``(..., *pose_shape)`` of motor angles ``(..., dof)``: closed-form
        forward kinematics in the robot's working assembly mode (the Delta: the platform below
        the base)."""
        return self._native.fk(as_finite_f64("theta", theta))

    def jacobian(self, theta: Any) -> np.ndarray:
        """The Jacobians ``(..., task_dim, dof)`` at motor angles ``(..., dof)`` and their FK
        pose: motor speeds to the platform's velocity (m/s for the Delta)."""
        return self._native.jacobian(as_finite_f64("theta", theta))

    def singularity_measure(self, theta: Any) -> np.ndarray:
        """The robot's singularity measure ``(...)`` at motor angles ``(..., dof)`` (zero at a
        singular configuration)."""
        return self._native.singularity_measure(as_finite_f64("theta", theta))

    def mass_matrix(self, theta: Any) -> np.ndarray:
        """The nominal model's ``M(theta)`` ``(..., dof, dof)`` at ``theta`` ``(..., dof)``."""
        return self._native.mass_matrix(as_finite_f64("theta", theta))

    def bias(self, theta: Any, thetadot: Any, bed: Any = None) -> np.ndarray:
        """Every term but inertia (Coriolis, friction, gravity) ``(..., dof)``: the base at rest,
        or moved by the disturbance bed at ``bed`` (see :meth:`gravity_torque`)."""
        return self._native.bias(
            as_finite_f64("theta", theta), as_finite_f64("thetadot", thetadot), _bed_rows(bed)
        )

    def gravity_torque(self, theta: Any, bed: Any = None) -> np.ndarray:
        """The torques that hold the robot still against gravity ``(..., dof)``. ``bed``: the
        robot's disturbance bed, the base at rest without it: its (roll, pitch, yaw), their rates
        and accelerations ``(..., 9)``, or the first six (an env's ``s_d``; accelerations zero),
        for each row of ``theta`` (:meth:`bed_signal` gives them; a robot without a bed refuses
        it, naming ``bed``)."""
        return self._native.gravity_torque(as_finite_f64("theta", theta), _bed_rows(bed))

    def inverse_dynamics(self, theta: Any, thetadot: Any, thetaddot: Any, bed: Any = None) -> np.ndarray:
        """The torques that produce ``thetaddot``: ``M thetaddot + bias`` ``(..., dof)``, on the
        base at rest or at ``bed`` (see :meth:`gravity_torque`)."""
        return self._native.inverse_dynamics(
            as_finite_f64("theta", theta),
            as_finite_f64("thetadot", thetadot),
            as_finite_f64("thetaddot", thetaddot),
            _bed_rows(bed),
        )

    def __repr__(self) -> str:
        return (
            f"RobotSim(robot={self.robot_name!r}, num_envs={self.num_envs}, "
            f"control_mode={self.control_mode!r}, reference={self.reference!r})"
        )


def _bed_rows(bed: Any) -> np.ndarray | None:
    """A bed state ``(..., 6)`` or ``(..., 9)`` as the native model reads it, ``(..., 9)``
    (accelerations zero where only angles and rates are given)."""
    if bed is None:
        return None
    b = as_finite_f64("bed", bed)
    if b.ndim == 0 or b.shape[-1] not in (6, 9):
        raise ShapeError(f"bed: expected shape (..., 6) or (..., 9), got {b.shape}")
    if b.shape[-1] == 6:
        b = np.concatenate([b, np.zeros(b.shape[:-1] + (3,))], axis=-1)
    return b


def make_batch(
    robot: Any = "delta",
    num_envs: int = 1,
    control_mode: str = "torque",
    reference: str = "random",
    seed: int | None = None,
    *,
    perturb: Any = None,
    randomize: Any = None,
    num_threads: int = 1,
    closure_threshold: float | None = None,
    bed: bool = False,
    physics_dt: float | None = None,
    control_period: float | None = None,
    substeps: int | None = None,
    projection: bool | None = None,
) -> RobotSim:
    """``num_envs`` episodes of ``robot``, each in its own rapier world (:class:`RobotSim`).

    Args:
        robot: a name of :func:`available_robots` or a path to a robot file (read as a Delta
            when its ``[geometry]`` has ``forearm_length``, otherwise as an Agile Eye).
        control_mode: ``"torque"`` (N m at the joints) or ``"velocity"`` (rad/s, the drives'
            speed servo).
        reference: ``"random"`` (a new random smooth reference every episode), ``"home"``, or
            a named path of the robot (the Delta: ``"adept"``, ``"circle"``,
            ``"figure_eight"``); ``sim.reference_names`` lists them.
        seed: the batch seed (env ``i`` draws from stream ``i`` of it); ``None`` picks one.
        perturb: model error of the simulated robot: a preset of the robot
            (``sim.model_error_presets``) or a dict of model-error fields
            (``{"payload_mass": 0.5}``). The closed-form model the batch exposes
            (``mass_matrix``, ``bias``, ``gravity_torque``, ``inverse_dynamics``) stays the
            nominal one.
        randomize: domain randomization, a new perturbed robot every episode: a randomization
            preset of the robot (``sim.randomization_presets``; ``"default"``, or ``True``,
            holds every model-error preset) or a dict of ``[low, high]`` ranges per model-error
            field (``{"payload_mass": [0.0, 0.5]}``), on top of ``perturb``. Drawn from the
            env's seed on a generator of its own (the references of a seed stay the same);
            this episode's draws are in ``sim.perturbations``.
        num_threads: threads spreading the envs (1: the calling thread; 0: all cores).
        closure_threshold: closure error (``sim.closure_unit``) that fails an episode; the
            robot's own by default.
        bed: the robot's disturbance bed rocks its base (the Agile Eye's; ``sim.has_bed``
            says whether a robot has one, and a robot without one refuses it, naming ``bed``).
            Its angles and rates are ``sim.bed_angles`` and ``sim.bed_rates``; the bodies are
            drawn in the world frame, carried by it.
        physics_dt, control_period: replace the robot file's (s), checked by its rules (finite
            and positive, the control period a whole multiple of the physics step; the error
            names the argument).
        substeps: rapier's substeps per physics step (the robot's solver setting by default).
        projection: project the passive joints onto the closure manifold after every physics
            step (the robot's setting by default).
    """
    if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
        raise InvalidValueError(f"num_envs: expected an int >= 1, got {num_envs!r}")
    if isinstance(num_threads, bool) or not isinstance(num_threads, (int, np.integer)) or num_threads < 0:
        raise InvalidValueError(f"num_threads: expected an int >= 0, got {num_threads!r}")
    if not isinstance(control_mode, str):
        raise InvalidValueError(f"control_mode: expected 'torque' or 'velocity', got {control_mode!r}")
    if not isinstance(reference, str):
        raise InvalidValueError(f"reference: expected a reference name, got {reference!r}")
    if not isinstance(bed, (bool, np.bool_)):
        raise InvalidValueError(f"bed: expected True or False, got {bed!r}")
    if projection is not None and not isinstance(projection, (bool, np.bool_)):
        raise InvalidValueError(f"projection: expected True, False or None, got {projection!r}")
    if substeps is not None and (
        isinstance(substeps, bool) or not isinstance(substeps, (int, np.integer)) or substeps < 1
    ):
        raise InvalidValueError(f"substeps: expected an int >= 1, got {substeps!r}")
    timing = {}
    for name, value in (("physics_dt", physics_dt), ("control_period", control_period)):
        if value is not None:
            if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
                raise InvalidValueError(f"{name}: expected a number of seconds, got {value!r}")
            value = float(value)
        timing[name] = value
    if seed is None:
        seed = int(np.random.SeedSequence().generate_state(1, np.uint64)[0])
    native = _native.RobotSimBatch(
        _robot_arg(robot),
        int(num_envs),
        control_mode,
        reference,
        _seed_u64(seed),
        int(num_threads),
        _options_text("perturb", perturb),
        closure_threshold,
        _options_text("randomize", "default" if randomize is True else randomize),
        bool(bed),
        timing["physics_dt"],
        timing["control_period"],
        None if substeps is None else int(substeps),
        None,
        None if projection is None else bool(projection),
    )
    return RobotSim(native)
