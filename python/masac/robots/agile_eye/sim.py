"""The Agile Eye simulator: rapier multibody with loop closures, batched, in Rust.

:class:`AgileEyeSim` steps ``num_envs`` independent robots per call with the GIL released
(docs/robot_and_task.md §5-§7: torque or velocity actuators, the disturbance bed, the reference).
It is the native ``RobotSimBatch`` every robot runs (``parallel_robot::batch``, as
:class:`masac.robots.RobotSim` is), set up as the paper's task, with the Agile Eye's own arrays
and arguments: rotation matrices, the bed's angles, camera-frame Euler-angle references.

Time alignment (docs/robot_and_task.md §7.4): control step ``k`` runs from ``t_k`` to
``t_{k+1}``. After a reset or a step the simulator is at instant ``k = time / control_period``;
``theta_ref`` and ``theta_ref_clean`` are the references *of that instant* (so the reward of the
step that just ended is ``-|theta - theta_ref|``, and the metric compares ``theta`` with
``theta_ref_clean``), ``theta_ref_next`` the reference of ``t_{k+1}``, the one to show the agent
before it acts. The IK noise of an instant is drawn once: the same value whichever property
reads it.

>>> import numpy as np
>>> from masac.robots.agile_eye.sim import AgileEyeSim
>>> sim = AgileEyeSim(num_envs=2, seed=0)
>>> obs = sim.step(np.zeros((2, 3)))
>>> sim.theta.shape, sim.platform_R.shape
((2, 3), (2, 3, 3))

Run ``python -m masac.sim --plot out.png`` for a picture of a simulated trajectory (``masac.sim``,
the module's older name, is its command line's short name).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from masac import _native
from masac._arrays import as_finite_f64
from masac.errors import InvalidValueError, ShapeError
from masac.robots import RobotSim
from masac.robots.arguments import _options_text, _seed_u64, reset_targets, robot_toml_text

__all__ = ["AgileEyeSim", "robot_toml_text", "default_robot_toml", "PERTURBATION_PRESETS"]

#: The package's Agile Eye robot file. It stays at the top of the package (``masac/robot.toml``)
#: because the Rust core embeds that very file as its default robot (``crates/agile_eye_sim``) and
#: the wheel and sdist include it from there (``pyproject.toml``).
ROBOT_FILE = Path(__file__).resolve().parents[2] / "robot.toml"


def default_robot_toml() -> str:
    """The text of the package's robot file."""
    return ROBOT_FILE.read_text()


def _agile_eye_file(robot: Any) -> str:
    """``robot`` (see :class:`AgileEyeSim`) as the native batch's ``robot=``: the built-in Agile
    Eye's name, or a robot file's text, which must describe an Agile Eye."""
    text = robot_toml_text(robot)
    if text is None:
        return "agile_eye"
    kind = _native.robot_file_kind(text)
    if kind != "agile_eye":
        raise InvalidValueError(
            f"robot: the file describes a {kind}, and AgileEyeSim runs the Agile Eye; "
            "masac.robots.make_batch runs any robot"
        )
    return text if "\n" in text else text + "\n"


def load_robot(robot: Any = None) -> dict:
    """The robot description as a dict (parsed with ``tomllib`` after the Rust core validated it)."""
    import tomllib

    sim = _native.RobotSimBatch(_agile_eye_file(robot), 1, "torque", "home", 0)
    return tomllib.loads(sim.robot_toml)


#: The named model-error presets, in the order evaluations report them.
PERTURBATION_PRESETS = ("nominal", "payload", "mismatch", "delay", "noise", "all")


class AgileEyeSim:
    """``num_envs`` Agile Eyes, each in its own rapier world, stepped together.

    Args:
        num_envs: number of independent robots.
        control_mode: ``"torque"`` (commands in N*m, clipped to ``torque_limit``) or
            ``"velocity"`` (commands in rad/s, clipped to ``velocity_limit``, tracked by the
            motor's explicit servo every physics step).
        bed: whether the disturbance bed moves (off: the base is fixed, camera up).
        reference: ``True``/``"random"`` (a seeded random smooth trajectory per episode),
            ``False``/``"off"`` (home), or a trajectory sampled at the control instants:
            camera-frame Euler angles ``(T, 3)`` or rotation matrices ``(T, 3, 3)`` (the last
            sample is held), the same for every env; ``(T, num_envs, 3)`` /
            ``(T, num_envs, 3, 3)`` for one per env.
        seed: the batch seed (env ``i`` draws from stream ``i`` of it); ``None`` picks one.
        robot: ``None`` (the package's ``robot.toml``), a path, TOML text or a dict.
        physics_dt, control_period: override the robot file's values (s).
        substeps: rapier substeps per physics step (default 1).
        projection: project onto the closure manifold after every physics step (default True).
        num_threads: threads spreading the envs (1: the calling thread; 0: all cores).
        closure_threshold: closure error (rad, before projection) that fails an env.
        perturb: model error of the simulated robot (``docs/model_error.md``): a preset name
            (one of :data:`PERTURBATION_PRESETS`: ``"nominal"``, ``"payload"``,
            ``"mismatch"``, ``"delay"``, ``"noise"``, ``"all"``) or a dict of perturbation
            fields (``{"payload_mass": 0.05, "torque_constant_scale": 0.9}``). A model-based
            controller keeps the nominal model; ``robot_toml`` is the perturbed robot.
        randomize: domain randomization, a new perturbed robot every episode: ``"default"``
            (or ``True``: ranges spanning every preset), or a dict of ``[low, high]`` ranges per
            field. Drawn from the env's seed on a stream of its own (the bed and references of
            a seed stay the same); this episode's draws are in :attr:`perturbations`.
    """

    def __init__(
        self,
        num_envs: int = 1,
        control_mode: str = "torque",
        bed: bool = True,
        reference: Any = True,
        seed: int | None = None,
        robot: Any = None,
        physics_dt: float | None = None,
        control_period: float | None = None,
        *,
        substeps: int | None = None,
        projection: bool | None = None,
        num_threads: int = 1,
        closure_threshold: float | None = None,
        perturb: Any = None,
        randomize: Any = None,
    ):
        if control_mode not in ("torque", "velocity"):
            raise InvalidValueError(f"control_mode: expected 'torque' or 'velocity', got {control_mode!r}")
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise InvalidValueError(f"num_envs: expected an int >= 1, got {num_envs!r}")
        if seed is None:
            seed = int(np.random.SeedSequence().generate_state(1, np.uint64)[0])
        self._seed = _seed_u64(seed)
        self._num_envs = int(num_envs)
        random_ref, self._reference = self._parse_reference(reference)
        self._native = _native.RobotSimBatch(
            _agile_eye_file(robot),
            self._num_envs,
            control_mode,
            "random" if random_ref else "home",
            self._seed,
            int(num_threads),
            _options_text("perturb", perturb),
            closure_threshold,
            _options_text("randomize", "default" if randomize is True else randomize),
            bool(bed),
            physics_dt,
            control_period,
            substeps,
            None,
            projection,
        )
        # the arguments of resets, steps and windows are checked as for every robot
        self._robot = RobotSim(self._native)
        # the simulated robot's limits and geometry, read once (a perturbation changes them)
        self._limits = _limits_of(self._native.simulated_robot_toml)
        self.reset(seed=self._seed)

    # ------------------------------------------------------------------------------------------
    def _parse_reference(self, reference: Any):
        if reference is True or (isinstance(reference, str) and reference == "random"):
            return True, None
        if reference is False or reference is None or (isinstance(reference, str) and reference == "off"):
            return False, None
        if isinstance(reference, str):
            raise InvalidValueError(
                f"reference: expected True, False, 'random', 'off' or an array, got {reference!r}"
            )
        return False, self._reference_arrays(reference, self._num_envs)

    @staticmethod
    def _reference_arrays(reference: Any, m: int) -> list[np.ndarray]:
        """A reference given as the class doc says, as rotation matrices: one ``(T, 3, 3)`` for
        every env, or ``m`` of them, one per env."""
        from masac.robots.agile_eye.kinematics import camera_euler_to_R

        arr = as_finite_f64("reference", reference)
        if arr.ndim == 2 and arr.shape[1] == 3:
            return [camera_euler_to_R(arr)]
        if arr.ndim == 3 and arr.shape[1:] == (3, 3):
            return [arr]
        if arr.ndim == 3 and arr.shape[1:] == (m, 3):
            return [camera_euler_to_R(np.ascontiguousarray(arr[:, j])) for j in range(m)]
        if arr.ndim == 4 and arr.shape[1:] == (m, 3, 3):
            return [np.ascontiguousarray(arr[:, j]) for j in range(m)]
        raise ShapeError(
            f"reference: expected (T, 3), (T, 3, 3), (T, {m}, 3) or (T, {m}, 3, 3), got {arr.shape}"
        )

    # ------------------------------------------------------------------------------------------
    def reset(self, seed: Any = None, theta=None, thetadot=None, env_ids=None, reference=None) -> dict:
        """Starts new episodes (all envs, or ``env_ids``); returns the observations.

        ``seed``: an int (env ``i`` uses stream ``i`` of it), one int per reset env, or ``None``
        (continue each env's generator). ``theta``/``thetadot`` ``(len(env_ids), 3)`` set a
        consistent state (passive joints by FK and the velocity kinematics; ``thetadot``
        defaults to zero); otherwise the robot starts at the clean reference of t = 0 at rest.
        ``reference``: a trajectory for these envs (see the class doc), else the sim's own.
        """
        ids, _ = reset_targets(self._num_envs, env_ids, seed)
        m = self._num_envs if ids is None else len(ids)
        if ids is not None and m == 0:
            return self.observation()
        arrays = self._reference if reference is None else self._reference_arrays(reference, m)
        rotations = None
        if arrays is not None:
            if len(arrays) not in (1, m):
                arrays = [arrays[i] for i in ids]  # per-env trajectories given at construction
            rotations = arrays[0] if len(arrays) == 1 else np.stack(arrays)
        self._robot.reset(seed=seed, env_ids=ids, theta=theta, thetadot=thetadot, reference=rotations)
        return self.observation()

    def step(self, command) -> dict:
        """Advances every env one control period under ``command`` ``(num_envs, 3)`` (N*m in
        torque mode, rad/s in velocity mode); returns the observations. Non-finite commands
        raise ``NonFiniteError`` before anything moves. Failed envs stay frozen."""
        self._robot.step(command)
        return self.observation()

    def advance(self, command) -> None:
        """:meth:`step` without building the observations (for a caller that reads back only
        the state it needs, as the environments do)."""
        self._robot.step(command)

    def rollout(self, commands) -> tuple[np.ndarray, np.ndarray]:
        """All ``T`` control steps of ``commands`` ``(T, num_envs, 3)`` in one call; returns
        ``(theta, thetadot)``, each ``(T, num_envs, 3)``, the states after each step."""
        return self._robot.rollout(commands)

    def observation(self) -> dict:
        """``theta``, ``thetadot`` ``(n, 3)``, ``s_d`` ``(n, 6)`` (bed angles then rates) and
        ``theta_ref_next`` ``(n, 3)`` (the reference of t_{k+1}, IK noise included)."""
        return {
            "theta": self.theta,
            "thetadot": self.thetadot,
            "s_d": self.s_d,
            "theta_ref_next": self.theta_ref_next,
        }

    def reference_window(self, offsets: Sequence[int], clean: bool = False) -> np.ndarray:
        """Motor references ``(num_envs, len(offsets), 3)`` at control instants ``k + offset``
        (``k`` now), IK noise included unless ``clean``. A negative offset reads the past of
        the episode: the reference shown then (its noise is drawn once), or, before the
        episode's start, its first reference. Every offset lies within one episode
        (``|offset| <= episode_steps``; the error names ``offsets``)."""
        return self._robot.reference_window(offsets, clean)

    def bed_signal(self, env: int, times) -> np.ndarray:
        """The bed of env ``env`` at ``times`` (s since its reset): ``(len(times), 9)`` =
        (roll, pitch, yaw), their rates, their accelerations (zeros with the bed off)."""
        return self._robot.bed_signal(env, times)

    # ------------------------------------------------------------------------------------------
    @property
    def num_envs(self) -> int:
        return self._num_envs

    @property
    def theta(self) -> np.ndarray:
        """Motor angles ``(n, 3)`` (rad, unwrapped)."""
        return self._native.theta

    @property
    def thetadot(self) -> np.ndarray:
        """Motor speeds ``(n, 3)`` (rad/s)."""
        return self._native.thetadot

    @property
    def measured_theta(self) -> np.ndarray:
        """Motor angles ``(n, 3)`` as the encoders read them: :attr:`theta` plus the sensor
        noise of the robot (``perturb``/``randomize``), drawn once per control instant."""
        return self._native.measured_theta

    @property
    def measured_thetadot(self) -> np.ndarray:
        """Motor speeds ``(n, 3)`` as measured."""
        return self._native.measured_thetadot

    @property
    def perturbations(self) -> dict[str, np.ndarray]:
        """This episode's randomized robot of every env: field name -> ``(n,)`` values (the
        identity, e.g. scales of 1, without ``randomize``)."""
        return self._robot.perturbations

    @property
    def platform_R(self) -> np.ndarray:
        """Platform orientation ``(n, 3, 3)`` in the base frame B."""
        return self._native.pose

    @property
    def bed_euler(self) -> np.ndarray:
        """The bed's ``(roll, pitch, yaw)`` ``(n, 3)`` (zeros with the bed off)."""
        return self._native.bed_angles

    @property
    def bed_rates(self) -> np.ndarray:
        """Their rates ``(n, 3)`` (rad/s)."""
        return self._native.bed_rates

    @property
    def s_d(self) -> np.ndarray:
        """The shared dynamic state ``(n, 6)``: bed angles then rates."""
        return np.concatenate([self.bed_euler, self.bed_rates], axis=-1)

    @property
    def theta_ref(self) -> np.ndarray:
        """Motor reference of the current instant ``(n, 3)``, IK noise included."""
        return self._native.reference_window([0], False)[:, 0]

    @property
    def theta_ref_clean(self) -> np.ndarray:
        """Motor reference of the current instant ``(n, 3)`` without IK noise."""
        return self._native.reference_window([0], True)[:, 0]

    @property
    def theta_ref_next(self) -> np.ndarray:
        """Motor reference of the next control instant ``(n, 3)``, IK noise included."""
        return self._native.reference_window([1], False)[:, 0]

    @property
    def time(self) -> np.ndarray:
        """Time since each env's reset ``(n,)`` (s)."""
        return self._native.time

    @property
    def motor_torque(self) -> np.ndarray:
        """The torques the motors delivered over the last control period ``(n, 3)`` (N*m, the
        mean over its physics steps: clipped to ``torque_limit``, the torque constant applied;
        the servo's in velocity mode; zeros after a reset)."""
        return self._native.motor_torque

    @property
    def body_names(self) -> list[str]:
        """The robot's rigid bodies, in the order of :meth:`body_poses`."""
        return list(self._native.body_names)

    def body_poses(self) -> np.ndarray:
        """Every rigid body's pose in the world frame W as rapier holds it, the bed's motion
        included: ``(n, bodies, 7)``, the position ``(x, y, z)`` (m) then the orientation as a
        unit quaternion ``(w, x, y, z)``. Reading them leaves the simulation as it is."""
        return self._robot.body_poses()

    def body_shapes(self) -> dict:
        """What each body of :attr:`body_names` looks like, in its own frame, from the robot file
        in use (:func:`masac.robots.agile_eye.bodies.body_shapes`)."""
        from masac.robots.agile_eye.bodies import body_shapes

        return body_shapes(self.robot_toml)

    @property
    def closure_error(self) -> np.ndarray:
        """Closure error of the current state ``(n,)`` (rad): max of ``|w_i . v_i|`` and the
        angle between the platform and FK of the motor angles."""
        return self._native.closure_error

    @property
    def max_drift(self) -> np.ndarray:
        """Largest closure error rapier reached in a physics step since reset ``(n,)``, before
        the projection."""
        return self._native.max_drift

    @property
    def failed(self) -> np.ndarray:
        """``(n,)`` bool: envs stopped by a numerical failure (frozen until reset)."""
        return np.array(self._native.failed, dtype=bool)

    @property
    def failure_reason(self) -> list[str]:
        """Why each env failed (``""`` if it did not)."""
        return list(self._native.failure_reasons)

    @property
    def beyond_position_limit(self) -> np.ndarray:
        """``(n,)`` bool: some motor angle is beyond ``position_limit`` (the episode truncates)."""
        return np.array(self._native.beyond_position_limit, dtype=bool)

    @property
    def numerical_failure(self) -> np.ndarray:
        """``(n,)`` bool: :attr:`failed` (a numerical failure; the position limit is
        :attr:`beyond_position_limit`), under the name every simulator of the envs shares."""
        return self.failed

    #: what :meth:`task_pose` is, as the envs' infos name it
    task_pose_name = "camera_euler"
    #: the unit of :meth:`task_pose` and :meth:`pose_error`
    pose_unit = "rad"

    def task_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """The platform's camera-frame (yaw, pitch, roll) ``(n, 3)`` and that of the noise-free
        reference of the current instant (forward kinematics of :attr:`theta_ref_clean`)."""
        from masac.robots.agile_eye import kinematics as kin

        return kin.R_to_camera_euler(self.platform_R), kin.R_to_camera_euler(kin.fk(self.theta_ref_clean))

    @property
    def pose_error(self) -> np.ndarray:
        """The angle of the rotation from the platform to its noise-free reference orientation
        ``(n,)`` (rad), the task-space error the tables report beside the motors'."""
        from masac.robots.agile_eye import kinematics as kin

        # |R - Rr|_F^2 = 8 sin^2(angle / 2): accurate for small angles, where arccos is not
        d = np.linalg.norm(self.platform_R - kin.fk(self.theta_ref_clean), axis=(-2, -1))
        return 2.0 * np.arcsin(np.clip(d / (2.0 * np.sqrt(2.0)), 0.0, 1.0))

    @property
    def truncated(self) -> np.ndarray:
        """``(n,)`` bool: failed or beyond the position limit."""
        return self.failed | self.beyond_position_limit

    @property
    def kinetic_energy(self) -> np.ndarray:
        """Kinetic energy relative to the base ``(n,)`` (J), rotor armature included."""
        return self._native.kinetic_energy

    @property
    def limits(self) -> dict:
        """Actuator limits and geometry: ``torque_limit``, ``velocity_limit``, ``position_limit``,
        ``velocity_servo_gain``, ``proximal_radius``, ``distal_radius``, ``episode_steps``,
        ``pivot_depth``, of the simulated robot (``perturb`` applied)."""
        return dict(self._limits)

    @property
    def episode_steps(self) -> int:
        return int(self._limits["episode_steps"])

    @property
    def physics_dt(self) -> float:
        return self._native.physics_dt

    @property
    def control_period(self) -> float:
        return self._native.control_period

    @property
    def control_mode(self) -> str:
        return self._native.control_mode

    @property
    def bed(self) -> bool:
        return self._native.bed

    @property
    def seed(self) -> int:
        return self._seed

    @property
    def robot_toml(self) -> str:
        """The robot description the physics runs (TOML), model error included."""
        return self._native.simulated_robot_toml

    def __repr__(self) -> str:
        return (
            f"AgileEyeSim(num_envs={self._num_envs}, control_mode={self.control_mode!r}, "
            f"bed={self.bed}, physics_dt={self.physics_dt}, control_period={self.control_period})"
        )


def _limits_of(robot_toml: str) -> dict:
    """:attr:`AgileEyeSim.limits` of a robot file's text."""
    import tomllib

    r = tomllib.loads(robot_toml)
    drives, geometry = r["actuators"], r["geometry"]
    return {
        "torque_limit": drives["torque_limit"],
        "velocity_limit": drives["velocity_limit"],
        "position_limit": drives["position_limit"],
        "velocity_servo_gain": drives["velocity_servo_gain"],
        "proximal_radius": geometry["proximal_radius"],
        "distal_radius": geometry["distal_radius"],
        "episode_steps": r["simulation"]["episode_steps"],
        "pivot_depth": r["bed"]["pivot_depth"],
    }


# ----------------------------------------------------------------------------------------------
def plot_trajectory(path: str | os.PathLike, seconds: float = 10.0, seed: int = 1) -> Path:
    """A picture of the simulator: the paper's PID (velocity mode, Kp = 30, Ki = 5) tracking a
    random reference on the moving bed; motor angles against their references, and the bed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sim = AgileEyeSim(num_envs=1, control_mode="velocity", bed=True, seed=seed)
    steps = int(round(seconds / sim.control_period))
    kp, ki = 30.0, 5.0
    integ = np.zeros(3)
    t = np.zeros(steps + 1)
    th = np.zeros((steps + 1, 3))
    ref = np.zeros((steps + 1, 3))
    bed = np.zeros((steps + 1, 3))
    th[0], ref[0], bed[0] = sim.theta[0], sim.theta_ref_clean[0], sim.bed_euler[0]
    closure = 0.0
    for k in range(steps):
        err = sim.theta_ref_next[0] - sim.theta[0]
        integ += err * sim.control_period
        sim.step((kp * err + ki * integ)[None])
        t[k + 1] = sim.time[0]
        th[k + 1], ref[k + 1], bed[k + 1] = sim.theta[0], sim.theta_ref_clean[0], sim.bed_euler[0]
        closure = max(closure, float(sim.max_drift[0]))
    fig, axes = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    for i, c in enumerate(("C0", "C1", "C2")):
        axes[0].plot(t, ref[:, i], c, lw=1, ls="--", label=f"theta_ref_{i + 1} (clean)")
        axes[0].plot(t, th[:, i], c, lw=1.5, label=f"theta_{i + 1}")
    axes[0].set_ylabel("motor angle (rad)")
    axes[0].legend(ncol=3, fontsize=8)
    axes[0].set_title("Agile Eye in rapier (masac.sim): PID in velocity mode on the moving bed")
    for i, name in enumerate(("roll", "pitch", "yaw")):
        axes[1].plot(t, bed[:, i], lw=1, label=f"bed {name}")
    axes[1].set_ylabel("bed angle (rad)")
    axes[1].set_xlabel("time (s)")
    axes[1].legend(ncol=3, fontsize=8)
    rmse = np.sqrt(np.mean((th[1:] - ref[1:]) ** 2, axis=0))
    fig.text(
        0.01,
        0.01,
        f"RMSE per motor {np.round(rmse, 4).tolist()}, sum {rmse.sum():.4f}; "
        f"max closure drift before projection {closure:.1e} rad",
        fontsize=8,
    )
    fig.tight_layout(rect=(0, 0.03, 1, 1))
    from masac.plots import save_figure

    out = save_figure(fig, path)  # atomically, with the machine that made it
    plt.close(fig)
    return out


def main(argv: Sequence[str] | None = None) -> int:
    import argparse

    p = argparse.ArgumentParser(prog="python -m masac.sim", description=__doc__.split("\n")[0])
    p.add_argument("--plot", metavar="PNG", help="write a plot of a simulated trajectory")
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--seed", type=int, default=1)
    args = p.parse_args(argv)
    if args.plot:
        print(plot_trajectory(args.plot, args.seconds, args.seed))
    else:
        p.print_help()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
