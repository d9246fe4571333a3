"""The Agile Eye in MuJoCo, built from the project's robot file and docs/robot_and_task.md, for
benchmarks and cross-checks of the rapier simulator.

Model (docs/robot_and_task.md §1-§5):

* Every body is built at home with its frame equal to the world frame W; the base frame B sits at
  ``R_WB = CAM^T`` (camera up, gravity ``(0, 0, -g)`` in W), the centre of rotation O at the world
  origin. Hinge axes ``u_i, w_i0, v_i0``, centres of mass and inertia tensors are the B-frame
  values of docs/robot_and_task.md §2 and §4 rotated into W (``x_W = CAM^T x_B``,
  ``I_W = CAM^T I_B CAM``), written as ``fullinertia``.
* Tree ``base -> prox_i -> dist_i`` and ``dist_1 -> platform``; legs 2 and 3 are closed with one
  ``<connect>`` each at the off-centre point ``r_distal * v_i0`` on the v_i axis (all bodies only
  rotate about O, so pinning one point of the axis is a revolute closure; the connect's radial
  row is identically zero). ``closure_points=2`` pins ``+-r v_i0`` instead (measured: no better).
* Motor joints carry ``armature = rotor_inertia`` and ``damping = motor_damping``; passive joints
  ``damping = passive_damping``. No collisions. Torque-mode ``<motor>`` actuators with
  ``ctrlrange = +-torque_limit`` (MuJoCo clamps the control).
* ``bed=True`` inserts the disturbance bed (docs/robot_and_task.md §6) between the world and the
  base: three hinges about the pivot ``P = O - pivot_depth z_W`` (yaw about z_W, then pitch, then
  roll, giving ``R_bed = Rz(yaw) Ry(pitch) Rx(roll)``). The bed is driven kinematically: every
  physics step its joint positions and rates are overwritten with the prescribed signal and its
  acceleration is imposed through a motor on a joint with a huge armature (``BED_ARMATURE``), so the
  robot's reaction moment (< 1 N m) changes it by < 1e-6 rad/s^2. A mocap base is *not* used: MuJoCo
  gives mocap bodies no velocity, so the robot would be teleported with the base and feel neither
  the bed's rotation rate nor its acceleration (no inertial loads), against
  docs/robot_and_task.md §6.

Usage::

    from mujoco_agile_eye import AgileEyeMujoco
    sim = AgileEyeMujoco()                 # physics_dt from robot.toml (1 ms)
    sim.reset(theta=[0.1, -0.2, 0.05])
    sim.step([0.05, 0.05, 0.05], n=10)      # one 10 ms control period
    sim.theta, sim.thetadot, sim.platform_R, sim.closure_error

Self-check: ``python benchmarks/mujoco_agile_eye.py``. Kinematics come from :mod:`masac.kinematics`.
"""

from __future__ import annotations

import time
import tomllib
from collections.abc import Sequence
from pathlib import Path

import mujoco
import numpy as np
from masac import kinematics as kin
from mujoco import rollout as mj_rollout

__all__ = [
    "BED_ARMATURE",
    "DEFAULT_SOLIMP",
    "AgileEyeMujoco",
    "bed_transform",
    "body_inertias",
    "build_mjcf",
    "load_robot",
]

#: solimp of the closures: (dmin, dmax, width, midpoint, power). Close to 1 = nearly hard
#: constraints; MuJoCo's default (0.9, 0.95, ...) makes the closure forces ~5 % too weak.
DEFAULT_SOLIMP = (0.9999, 0.9999, 0.001, 0.5, 2)
#: Armature on the bed's hinges (kg m^2): the bed's acceleration is imposed as BED_ARMATURE * qdd,
#: so the robot's reaction moment (< 1 N m) perturbs it by < 1e-6 rad/s^2 within one step.
BED_ARMATURE = 1.0e6
#: Isotropic inertia added to every body (relative to its trace) so the planar rods pass MuJoCo's
#: triangle-inequality check A + B >= C.
INERTIA_EPS = 1.0e-9

CAM = np.asarray(kin.CAM, dtype=float)
_E = np.eye(3)
#: The axes in B (docs/robot_and_task.md §2), leg i = column i: u_i, w_i0, v_i0.
U_B = _E.copy()
W0_B = -np.stack([_E[1], _E[2], _E[0]], axis=1)
V0_B = -np.stack([_E[2], _E[0], _E[1]], axis=1)


def load_robot(robot_toml_path: str | Path | None = None) -> dict:
    """The robot file as a dict; default: the package's own ``masac/robot.toml``."""
    if robot_toml_path is None:
        import masac

        robot_toml_path = Path(masac.__file__).with_name("robot.toml")
    with open(robot_toml_path, "rb") as f:
        return tomllib.load(f)


def _rod(m: float, r: float, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centre of mass and inertia about it of a thin quarter-circle rod from axis a to b
    (docs/robot_and_task.md §4.1)."""
    com = r * (2.0 / np.pi) * (a + b)
    I_O = (
        m * r * r * (_E - np.outer(a, a) / 2 - np.outer(b, b) / 2 - (np.outer(a, b) + np.outer(b, a)) / np.pi)
    )
    return com, I_O - m * (com @ com * _E - np.outer(com, com))


def body_inertias(robot: dict) -> dict[str, tuple[float, np.ndarray, np.ndarray]]:
    """``{body: (mass, com_B, I_com_B)}`` at home, in the base frame B (docs/robot_and_task.md §4)."""
    g, ine = robot["geometry"], robot["inertia"]
    out = {}
    for i in range(3):
        out[f"prox{i + 1}"] = (ine["proximal_mass"],) + _rod(
            ine["proximal_mass"], g["proximal_radius"], U_B[:, i], W0_B[:, i]
        )
        out[f"dist{i + 1}"] = (ine["distal_mass"],) + _rod(
            ine["distal_mass"], g["distal_radius"], W0_B[:, i], V0_B[:, i]
        )
    m, rho, L = ine["platform_mass"], ine["platform_disc_radius"], ine["platform_disc_thickness"]
    d0 = CAM[:, 2]
    I_a, I_t = m * rho**2 / 2, m * (3 * rho**2 + L**2) / 12
    out["platform"] = (
        m,
        ine["platform_com_offset"] * d0,
        I_t * _E + (I_a - I_t) * np.outer(d0, d0),
    )
    return out


def _v(x) -> str:
    return " ".join(f"{float(c):.17g}" for c in np.ravel(x))


def _arc_geoms(r: float, a: np.ndarray, b: np.ndarray, rgba: str, nseg: int = 4) -> str:
    """Visual capsules along the quarter circle from r a to r b (W coordinates); no mass."""
    s = np.linspace(0, np.pi / 2, nseg + 1)
    p = r * (np.cos(s)[:, None] * a + np.sin(s)[:, None] * b)
    return "".join(
        f'<geom type="capsule" fromto="{_v(np.r_[p[k], p[k + 1]])}" size="0.004" rgba="{rgba}"/>'
        for k in range(nseg)
    )


def build_mjcf(
    robot_toml_path: str | Path | None = None,
    physics_dt: float | None = None,
    bed: bool = False,
    solimp: Sequence[float] = DEFAULT_SOLIMP,
    solref: Sequence[float] = (0.02, 1.0),
    closure_points: int = 1,
    integrator: str = "Euler",
) -> str:
    """MJCF text of the Agile Eye (see the module docstring for the layout).

    Joints: ``motor{i}``, ``elbow{i}``, ``plat1`` (and ``bed_yaw``, ``bed_pitch``, ``bed_roll``
    with ``bed=True``); actuators ``tau1..3`` (then ``bed_roll``, ``bed_pitch``, ``bed_yaw``);
    equalities ``close2``, ``close3`` (``close2b``, ``close3b`` with ``closure_points=2``).
    """
    if closure_points not in (1, 2):
        raise ValueError(f"closure_points: 1 or 2, got {closure_points}")
    robot = load_robot(robot_toml_path)
    geo, act, sim, bedc = robot["geometry"], robot["actuators"], robot["simulation"], robot["bed"]
    dt = float(sim["physics_dt"] if physics_dt is None else physics_dt)
    T = CAM.T  # R_WB at home: x_W = T x_B
    U, W0, V0 = T @ U_B, T @ W0_B, T @ V0_B
    rp, rd = geo["proximal_radius"], geo["distal_radius"]

    def inertial(name: str) -> str:
        m, com, I = body_inertias(robot)[name]
        # A thin planar rod has I1 + I2 = I3 exactly, which MuJoCo's compiler rejects after
        # rounding (A + B >= C): add an isotropic 1e-9 relative thickening.
        c, J = T @ com, T @ I @ T.T + INERTIA_EPS * np.trace(I) * _E
        fi = (J[0, 0], J[1, 1], J[2, 2], J[0, 1], J[0, 2], J[1, 2])
        return f'<inertial pos="{_v(c)}" mass="{m!r}" fullinertia="{_v(fi)}"/>'

    motor = f'armature="{act["rotor_inertia"]!r}" damping="{act["motor_damping"]!r}"'
    passive = f'damping="{act["passive_damping"]!r}"'

    def leg(i: int, inner: str = "") -> str:
        return (
            f'<body name="prox{i + 1}">'
            f'<joint name="motor{i + 1}" type="hinge" axis="{_v(U[:, i])}" {motor}/>'
            f"{inertial(f'prox{i + 1}')}{_arc_geoms(rp, U[:, i], W0[:, i], '0.8 0.3 0.3 1')}"
            f'<body name="dist{i + 1}">'
            f'<joint name="elbow{i + 1}" type="hinge" axis="{_v(W0[:, i])}" {passive}/>'
            f"{inertial(f'dist{i + 1}')}{_arc_geoms(rd, W0[:, i], V0[:, i], '0.3 0.3 0.8 1')}"
            f"{inner}</body></body>"
        )

    d0 = T @ CAM[:, 2]  # = z_W
    L, rho = robot["inertia"]["platform_disc_thickness"], robot["inertia"]["platform_disc_radius"]
    c_p = robot["inertia"]["platform_com_offset"] * d0
    platform = (
        f'<body name="platform">'
        f'<joint name="plat1" type="hinge" axis="{_v(V0[:, 0])}" {passive}/>'
        f"{inertial('platform')}"
        f'<geom type="cylinder" fromto="{_v(np.r_[c_p - L / 2 * d0, c_p + L / 2 * d0])}" size="{rho!r}" '
        f'rgba="0.2 0.7 0.2 1"/></body>'
    )
    legs = leg(0, platform) + leg(1) + leg(2)

    if bed:
        h = float(bedc["pivot_depth"])
        tiny = '<inertial pos="0 0 0" mass="1e-3" diaginertia="1e-6 1e-6 1e-6"/>'
        bedj = f'armature="{BED_ARMATURE!r}" damping="0"'
        tree = (
            f'<body name="bed_yaw" pos="0 0 {-h!r}">{tiny}'
            f'<joint name="bed_yaw" type="hinge" axis="0 0 1" {bedj}/>'
            f'<body name="bed_pitch">{tiny}<joint name="bed_pitch" type="hinge" axis="0 1 0" {bedj}/>'
            f'<body name="base" pos="0 0 {h!r}">{tiny}'
            f'<joint name="bed_roll" type="hinge" axis="1 0 0" pos="0 0 {-h!r}" {bedj}/>'
            f'<geom type="sphere" size="0.01" rgba="0.5 0.5 0.5 1"/>{legs}</body></body></body>'
        )
    else:
        tree = f'<body name="base"><geom type="sphere" size="0.01" rgba="0.5 0.5 0.5 1"/>{legs}</body>'

    si, sr = _v(solimp), _v(solref)
    eqs = []
    for i in (1, 2):
        p = rd * V0[:, i]
        eqs.append(
            f'<connect name="close{i + 1}" body1="dist{i + 1}" body2="platform" anchor="{_v(p)}" '
            f'solimp="{si}" solref="{sr}"/>'
        )
        if closure_points == 2:
            eqs.append(
                f'<connect name="close{i + 1}b" body1="dist{i + 1}" body2="platform" anchor="{_v(-p)}" '
                f'solimp="{si}" solref="{sr}"/>'
            )
    tl = float(act["torque_limit"])
    acts = "".join(
        f'<motor name="tau{i}" joint="motor{i}" gear="1" ctrlrange="{-tl!r} {tl!r}"/>' for i in (1, 2, 3)
    )
    if bed:
        acts += "".join(f'<motor name="bed_{a}" joint="bed_{a}" gear="1"/>' for a in ("roll", "pitch", "yaw"))
    g = float(sim["gravity"])
    return (
        f'<mujoco model="agile_eye">'
        f'<compiler angle="radian" inertiafromgeom="false" autolimits="true"/>'
        f'<option timestep="{dt!r}" gravity="0 0 {-g!r}" integrator="{integrator}"><flag contact="disable"/></option>'
        f'<default><geom contype="0" conaffinity="0" density="0" group="1"/></default>'
        f"<worldbody>{tree}</worldbody>"
        f"<equality>{''.join(eqs)}</equality>"
        f"<actuator>{acts}</actuator>"
        f"</mujoco>"
    )


def bed_transform(rpy: Sequence[float], pivot_depth: float) -> tuple[np.ndarray, np.ndarray]:
    """``(R_WB, O_W)`` of the base for bed angles ``(roll, pitch, yaw)``, O at home = 0
    (docs/robot_and_task.md §6)."""
    roll, pitch, yaw = rpy
    R_bed = kin.euler_zyx_to_R([yaw, pitch, roll])
    P = np.array([0.0, 0.0, -pivot_depth])
    return R_bed @ CAM.T, P + R_bed @ (-P)


def _rot_angle(a: np.ndarray, b: np.ndarray) -> float:
    """Angle (rad) of the rotation a^T b, robust near zero."""
    q = a.T @ b
    s = 0.5 * np.linalg.norm([q[2, 1] - q[1, 2], q[0, 2] - q[2, 0], q[1, 0] - q[0, 1]])
    return float(np.arctan2(s, 0.5 * (np.trace(q) - 1)))


def _hinge_angle(axis: np.ndarray, x: np.ndarray, y: np.ndarray) -> float:
    """Angle of the rotation about ``axis`` taking x to y (both orthogonal to axis)."""
    return float(np.arctan2(np.cross(x, y) @ axis, x @ y))


def _axis_rot(axis: np.ndarray, a: float) -> np.ndarray:
    """Rodrigues: the rotation by angle a about the unit vector axis."""
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return _E * np.cos(a) + np.sin(a) * k + (1 - np.cos(a)) * np.outer(axis, axis)


class AgileEyeMujoco:
    """A thin wrapper around the MuJoCo model: reset to a consistent pose, step in torque mode,
    read motor angles, the platform orientation in B and the closure error.

    Args:
        physics_dt: MuJoCo timestep (default ``[simulation] physics_dt``).
        bed: include the disturbance bed (see :meth:`set_bed`, :meth:`step`).
        robot_toml_path, solimp, solref, closure_points, integrator: passed to :func:`build_mjcf`.
    """

    def __init__(
        self,
        physics_dt: float | None = None,
        bed: bool = False,
        robot_toml_path: str | Path | None = None,
        solimp: Sequence[float] = DEFAULT_SOLIMP,
        solref: Sequence[float] = (0.02, 1.0),
        closure_points: int = 1,
        integrator: str = "Euler",
    ):
        self.robot = load_robot(robot_toml_path)
        self.xml = build_mjcf(robot_toml_path, physics_dt, bed, solimp, solref, closure_points, integrator)
        self.model = mujoco.MjModel.from_xml_string(self.xml)
        self.data = mujoco.MjData(self.model)
        self.bed = bed
        m = self.model

        def jid(n):
            return mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n)

        def bid(n):
            return mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, n)

        names = [f"motor{i}" for i in (1, 2, 3)] + [f"elbow{i}" for i in (1, 2, 3)] + ["plat1"]
        self._q = np.array([m.jnt_qposadr[jid(n)] for n in names])
        self._dq = np.array([m.jnt_dofadr[jid(n)] for n in names])
        self._mq, self._mdq = self._q[:3], self._dq[:3]
        self._elbow_jid = np.array([jid(f"elbow{i}") for i in (1, 2, 3)])
        self._motor_jid = np.array([jid(f"motor{i}") for i in (1, 2, 3)])
        self._base, self._platform = bid("base"), bid("platform")
        self._dist = np.array([bid(f"dist{i}") for i in (1, 2, 3)])
        self._prox = np.array([bid(f"prox{i}") for i in (1, 2, 3)])
        if bed:
            bn = ["bed_roll", "bed_pitch", "bed_yaw"]
            self._bq = np.array([m.jnt_qposadr[jid(n)] for n in bn])
            self._bdq = np.array([m.jnt_dofadr[jid(n)] for n in bn])
        self.torque_limit = float(self.robot["actuators"]["torque_limit"])
        self.position_limit = float(self.robot["actuators"]["position_limit"])
        self.control_period = float(self.robot["simulation"]["control_period"])
        self.physics_dt = float(m.opt.timestep)
        self.gravity = float(self.robot["simulation"]["gravity"])
        self.reset()

    # ----------------------------------------------------------------------------- state
    def _sync(self) -> None:
        """Positions (xmat, xipos, xaxis) for the current qpos: mj_step leaves them one step stale."""
        if self._stale:
            mujoco.mj_kinematics(self.model, self.data)
            self._stale = False

    def data_changed(self) -> None:
        """Says that ``data`` was written directly (``mj_setState``, ``mj_step`` called by hand):
        the positions the properties read are recomputed on the next read."""
        self._stale = True

    @staticmethod
    def passive_coordinates(theta, thetadot=None, R_ref=None) -> tuple[np.ndarray, np.ndarray]:
        """Joint positions and rates ``(7,)`` (motors, elbows, platform hinge) consistent with
        ``theta`` (platform by :func:`masac.kinematics.fk`, the assembly mode nearest ``R_ref``,
        home by default) and ``thetadot`` (platform rate by the Jacobian, elbow and platform-hinge
        rates from ``omega = a u_i + b w_i + c v_i``)."""
        theta = np.asarray(theta, dtype=float)
        thetadot = np.zeros(3) if thetadot is None else np.asarray(thetadot, dtype=float)
        R = kin.fk(theta, R_ref)
        omega = kin.jacobian(theta, R) @ thetadot
        q, dq = np.zeros(7), np.zeros(7)
        q[:3], dq[:3] = theta, thetadot
        for i in range(3):
            Ru = _axis_rot(U_B[:, i], theta[i])
            w, v = Ru @ W0_B[:, i], R @ V0_B[:, i]
            q[3 + i] = _hinge_angle(W0_B[:, i], V0_B[:, i], Ru.T @ v)
            # omega = a u_i + b w_i + c v_i: b is the elbow rate, c (leg 1) the platform hinge rate
            _a, b, c = np.linalg.solve(np.stack([U_B[:, i], w, v], axis=1), omega)
            dq[3 + i] = b
            if i == 0:
                D1 = Ru @ _axis_rot(W0_B[:, 0], q[3])
                x = _E[0]  # orthogonal to v10 = -z
                q[6] = _hinge_angle(V0_B[:, 0], x, D1.T @ R @ x)
                dq[6] = c
        return q, dq

    def reset(self, theta=None, thetadot=None, bed_rpy=(0.0, 0.0, 0.0), bed_rates=(0.0, 0.0, 0.0)) -> None:
        """Consistent state at motor angles ``theta`` (home by default), motor speeds ``thetadot``
        (zero by default; passive rates by velocity kinematics), and, with the bed, its pose/rates."""
        mujoco.mj_resetData(self.model, self.data)
        q, dq = self.passive_coordinates(np.zeros(3) if theta is None else theta, thetadot)
        self.data.qpos[self._q], self.data.qvel[self._dq] = q, dq
        if self.bed:
            self.data.qpos[self._bq], self.data.qvel[self._bdq] = bed_rpy, bed_rates
        mujoco.mj_forward(self.model, self.data)
        self._stale = False

    def set_bed(self, rpy, rates=(0.0, 0.0, 0.0), accelerations=(0.0, 0.0, 0.0)) -> None:
        """Bed angles ``(roll, pitch, yaw)`` (docs/robot_and_task.md §6), their rates, and the
        acceleration imposed during the next physics step. The robot's joint coordinates are
        relative and unchanged."""
        if not self.bed:
            raise ValueError("set_bed: the model was built with bed=False")
        self.data.qpos[self._bq], self.data.qvel[self._bdq] = rpy, rates
        self.data.ctrl[3:6] = BED_ARMATURE * np.asarray(accelerations, dtype=float)
        self._stale = True

    def step(self, torques, n: int = 1, bed_traj=None) -> None:
        """``n`` physics steps with motor torques ``torques`` (3,), clipped to +-torque_limit.

        ``bed_traj`` (bed only): array ``(n, 9)`` of ``(roll, pitch, yaw)``, their rates and their
        accelerations at the start of each physics step; without it the bed keeps its current
        rates and accelerates at the last imposed acceleration.
        """
        self.data.ctrl[:3] = np.clip(torques, -self.torque_limit, self.torque_limit)
        if bed_traj is None:
            mujoco.mj_step(self.model, self.data, n)
        else:
            bt = np.asarray(bed_traj, dtype=float).reshape(n, 9)
            for k in range(n):
                self.set_bed(bt[k, :3], bt[k, 3:6], bt[k, 6:9])
                mujoco.mj_step(self.model, self.data)
        self._stale = True

    @property
    def time(self) -> float:
        return float(self.data.time)

    @property
    def theta(self) -> np.ndarray:
        """Motor angles (3,)."""
        return self.data.qpos[self._mq].copy()

    @property
    def thetadot(self) -> np.ndarray:
        """Motor speeds (3,), relative to the base."""
        return self.data.qvel[self._mdq].copy()

    @property
    def bed_state(self) -> np.ndarray:
        """``(roll, pitch, yaw, rates)`` of the bed, the dynamic state ``s_d`` (6,)."""
        return np.r_[self.data.qpos[self._bq], self.data.qvel[self._bdq]]

    @property
    def R_WB(self) -> np.ndarray:
        """The base frame's orientation in W (``CAM^T`` at rest)."""
        self._sync()
        return self.data.xmat[self._base].reshape(3, 3) @ CAM.T

    @property
    def platform_R(self) -> np.ndarray:
        """The platform's orientation in the base frame B (``I`` at home)."""
        self._sync()
        Xb = self.data.xmat[self._base].reshape(3, 3)
        Xp = self.data.xmat[self._platform].reshape(3, 3)
        return CAM @ Xb.T @ Xp @ CAM.T

    @property
    def closure_errors(self) -> dict[str, float]:
        """Loop-closure violations: ``wv`` = max_i |w_i . v_i| (masac.kinematics.closure_residual),
        ``fk`` = angle between platform_R and fk(theta) (rad), ``connect`` = max over legs 2, 3 of
        the angle between the distal link's v axis and the platform's v_i (rad)."""
        self._sync()
        th, R = self.theta, self.platform_R
        wv = float(np.max(np.abs(kin.closure_residual(th, R))))
        fk = _rot_angle(R, kin.fk(th, R))
        Xb = self.data.xmat[self._base].reshape(3, 3)
        con = 0.0
        for i in (1, 2):
            Xd = self.data.xmat[self._dist[i]].reshape(3, 3)
            vd = CAM @ Xb.T @ Xd @ CAM.T @ V0_B[:, i]
            vp = R @ V0_B[:, i]
            con = max(con, float(np.arctan2(np.linalg.norm(np.cross(vd, vp)), vd @ vp)))
        return {"wv": wv, "fk": fk, "connect": con}

    @property
    def closure_error(self) -> float:
        """Max of :attr:`closure_errors` (|w.v| and radians mixed: both are small-angle measures)."""
        return max(self.closure_errors.values())

    # ----------------------------------------------------------------------------- statics
    def holding_torque(self, theta) -> np.ndarray:
        """Motor torques that hold ``theta`` at rest (zero accelerations), from MuJoCo's constrained
        forward dynamics: qacc is affine in ctrl (equality constraints only), solved exactly.
        With the bed, its current pose is kept (at rest)."""
        self.reset(theta, bed_rpy=self.bed_state[:3] if self.bed else (0.0, 0.0, 0.0))
        m, d = self.model, self.data
        d.ctrl[:] = 0
        mujoco.mj_forward(m, d)
        a0 = d.qacc[self._mdq].copy()
        G = np.zeros((3, 3))
        for j in range(3):
            d.ctrl[:] = 0
            d.ctrl[j] = 0.5 * self.torque_limit
            mujoco.mj_forward(m, d)
            G[:, j] = (d.qacc[self._mdq] - a0) / (0.5 * self.torque_limit)
        tau = np.linalg.solve(G, -a0)
        d.ctrl[:3] = tau
        mujoco.mj_forward(m, d)
        return tau

    def gravity_torque_model(self) -> tuple[np.ndarray, np.ndarray]:
        """Static torques at the current pose from the gravity moments about O (body coms in B):
        ``(tau_exact, tau_naive)``. Exact: ``-sum_k J_k^T M_k`` with J_k the body's angular-velocity
        Jacobian wrt thetadot (proximal ``u_i e_i^T``; distal from the leg's velocity kinematics;
        platform ``J``). Naive: ``-J^T sum_k M_k`` (correct for the platform's moment only)."""
        self._sync()
        d = self.data
        RWB = self.R_WB
        O = d.xpos[self._base]
        g_B = RWB.T @ np.array([0.0, 0.0, -self.gravity])
        th, R = self.theta, self.platform_R
        J = kin.jacobian(th, R)

        def mom(b):
            return np.cross(RWB.T @ (d.xipos[b] - O), self.model.body_mass[b] * g_B)

        tau = J.T @ mom(self._platform)
        M_tot = mom(self._platform).copy()
        for i in range(3):
            u = RWB.T @ d.xaxis[self._motor_jid[i]]
            w = RWB.T @ d.xaxis[self._elbow_jid[i]]
            v = R @ V0_B[:, i]
            Mp, Md = mom(self._prox[i]), mom(self._dist[i])
            tau[i] += u @ Mp
            # omega_dist = a u + b w where omega_platform = a u + b w + c v
            Jd = np.stack([u, w], axis=1) @ np.linalg.inv(np.stack([u, w, v], axis=1))[:2] @ J
            tau += Jd.T @ Md
            M_tot += Mp + Md
        return -tau, -J.T @ M_tot

    # ----------------------------------------------------------------------------- rollouts
    def rollout(self, torques, nstep_per_control: int | None = None, return_thetadot: bool = False):
        """Open-loop run from the current state (which is left unchanged) with torques ``(T, 3)``
        held ``nstep_per_control`` physics steps each (default control_period / physics_dt), via
        ``mujoco.rollout`` on one thread. Returns theta ``(T, 3)`` at the end of each control
        period (and thetadot ``(T, 3)`` if asked). Fixed base only."""
        if self.bed:
            raise NotImplementedError("rollout: the bed needs per-step prescription; use step(bed_traj=...)")
        n = nstep_per_control or round(self.control_period / self.physics_dt)
        tq = np.clip(np.asarray(torques, dtype=float).reshape(-1, 3), -self.torque_limit, self.torque_limit)
        T = tq.shape[0]
        m, d = self.model, self.data
        spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
        s0 = np.empty(mujoco.mj_stateSize(m, spec))
        mujoco.mj_getState(m, d, s0, spec)
        ctrl = np.repeat(tq, n, axis=0)[None]
        if not hasattr(self, "_scratch"):
            self._scratch = mujoco.MjData(m)
        state, _ = mj_rollout.rollout(m, self._scratch, s0[None], ctrl, nstep=T * n)
        st = state[0, n - 1 :: n]
        off_q = 1  # FULLPHYSICS starts with time, then qpos, then qvel
        th = st[:, off_q + self._mq]
        if return_thetadot:
            return th, st[:, off_q + m.nq + self._mdq]
        return th


# =================================================================================== self-check
def _smooth_signal(rng: np.random.Generator, t: np.ndarray, amp: float, band: Sequence[float]) -> np.ndarray:
    """The random smooth signal of docs/robot_and_task.md §6: sum of three sines, |x| <= amp."""
    f = rng.uniform(band[0], band[1], 3)
    ph = rng.uniform(0, 2 * np.pi, 3)
    w = rng.uniform(0.5, 1.0, 3)
    a = amp * w / w.sum()
    return (a[:, None] * np.sin(2 * np.pi * f[:, None] * t[None] + ph[:, None])).sum(0)


def _random_poses(rng: np.random.Generator, n: int) -> np.ndarray:
    """Platform orientations from camera-frame Euler angles inside +-(0.35, 0.6, 0.6) rad."""
    e = rng.uniform(-1, 1, (n, 3)) * np.array([0.35, 0.6, 0.6])
    return kin.camera_euler_to_R(e)


def _pd_episode(sim: AgileEyeMujoco, seconds: float, seed: int, kp=5.0, kd=0.2, noise=0.1):
    """PD on the motor angles towards IK of a random smooth reference (the bounds of
    docs/robot_and_task.md §7.1), plus uniform noise; control held ``control_period``. Returns
    (theta (K,3), max closure errors)."""
    rng = np.random.default_rng(seed)
    ref = sim.robot["reference"]
    K = round(seconds / sim.control_period)
    t = np.arange(K + 1) * sim.control_period
    e = np.stack(
        [
            _smooth_signal(rng, t, ref[f"amplitude_{a}"], ref["frequency_band"])
            for a in ("yaw", "pitch", "roll")
        ],
        -1,
    )
    th_ref = kin.ik(kin.camera_euler_to_R(e))
    sim.reset(th_ref[0])
    n = round(sim.control_period / sim.physics_dt)
    worst = {"wv": 0.0, "fk": 0.0, "connect": 0.0}
    traj = np.zeros((K, 3))
    for k in range(K):
        tau = kp * (th_ref[k + 1] - sim.theta) - kd * sim.thetadot + rng.uniform(-noise, noise, 3)
        sim.step(np.clip(tau, -1, 1), n)
        traj[k] = sim.theta
        if k % 10 == 9:
            for key, val in sim.closure_errors.items():
                worst[key] = max(worst[key], val)
    return traj, worst, np.abs(traj - th_ref[1:]).max()


def _exact_qacc(sim: AgileEyeMujoco) -> np.ndarray:
    """qacc of the same state with *hard* closures: KKT with MuJoCo's mass matrix, bias and the
    equality Jacobian (pseudo-inverse: the connect's radial rows are zero), Jdot qdot by finite
    differences. A reference for the soft constraints' accuracy."""
    m, d = sim.model, sim.data
    mujoco.mj_forward(m, d)
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M)
    f = d.qfrc_actuator + d.qfrc_passive - d.qfrc_bias

    def eqJ(qpos):
        d2 = mujoco.MjData(m)
        d2.qpos[:] = qpos
        d2.qvel[:] = d.qvel
        mujoco.mj_forward(m, d2)
        rows = d2.efc_type == mujoco.mjtConstraint.mjCNSTR_EQUALITY
        return d2.efc_J.reshape(d2.nefc, m.nv)[rows] if d2.nefc else np.zeros((0, m.nv))

    Jc = eqJ(d.qpos)
    eps = 1e-7
    qp = d.qpos.copy()
    mujoco.mj_integratePos(m, qp, d.qvel, eps)
    Jdqd = (eqJ(qp) - Jc) @ d.qvel / eps
    # minimise |qacc - M^-1 f|_M s.t. Jc qacc = -Jdot qdot
    Minv = np.linalg.inv(M)
    a_free = Minv @ f
    S = Jc @ Minv @ Jc.T
    lam = np.linalg.pinv(S, rcond=1e-10) @ (-Jdqd - Jc @ a_free)
    return a_free + Minv @ Jc.T @ lam


def _bed_episode(sim: AgileEyeMujoco, mocap: bool = False, seconds: float = 1.0):
    """PD to home (+ U(+-0.1) N m) while the bed runs 0.2 rad sinusoids at 0.7 / 1.3 / 1.9 Hz
    (roll, pitch, yaw). ``sim`` with the bed: joint-driven; ``mocap=True`` on a fixed-base
    ``sim``: the same motion through a mocap base (for comparison only); neither: fixed base.
    Returns (theta (K, 3), max bed-angle error, closure errors)."""
    if mocap:
        xml = sim.xml.replace('<body name="base">', '<body name="base" mocap="true">')
        sim.model = mujoco.MjModel.from_xml_string(xml)
        sim.data = mujoco.MjData(sim.model)
    sim.reset()
    w, A = 2 * np.pi * np.array([0.7, 1.3, 1.9]), 0.2
    n = round(sim.control_period / sim.physics_dt)
    rng = np.random.default_rng(2)
    out, err = [], 0.0
    for _k in range(round(seconds / sim.control_period)):
        tau = np.clip(5 * (0 - sim.theta) - 0.2 * sim.thetadot + rng.uniform(-0.1, 0.1, 3), -1, 1)
        tt = (sim.time + np.arange(n) * sim.physics_dt)[:, None]
        bt = np.concatenate([A * np.sin(w * tt), A * w * np.cos(w * tt), -A * w**2 * np.sin(w * tt)], axis=1)
        if sim.bed:
            sim.step(tau, n, bed_traj=bt)
            err = max(err, np.abs(sim.bed_state[:3] - A * np.sin(w * sim.time)).max())
        elif mocap:
            sim.data.ctrl[:3] = tau
            for j in range(n):
                R_WB, O = bed_transform(bt[j, :3], sim.robot["bed"]["pivot_depth"])
                mujoco.mju_mat2Quat(sim.data.mocap_quat[0], (R_WB @ CAM).ravel())
                sim.data.mocap_pos[0] = O
                mujoco.mj_step(sim.model, sim.data)
            sim.data_changed()
        else:
            sim.step(tau, n)
        out.append(sim.theta)
    return np.array(out), err, sim.closure_errors


def self_check() -> None:
    """Prints the figures quoted in docs/mujoco_model.md."""
    t_start = time.perf_counter()
    rng = np.random.default_rng(0)
    sim = AgileEyeMujoco()
    m = sim.model
    print(
        f"MuJoCo {mujoco.__version__}: nbody={m.nbody - 1} (+world) nq={m.nq} nv={m.nv} neq={m.neq} nu={m.nu} "
        f"dt={m.opt.timestep}"
    )

    # --- inertia / com vs docs/robot_and_task.md §4.4 (compiled model, read back, rotated to B)
    table = {  # docs/robot_and_task.md §4.4: com, I diag, I off-diag (xy, xz, yz)
        "prox1": ((0.063662, -0.063662, 0), (7.6e-5, 7.6e-5, 1.52e-4), (-7.0e-5, 0, 0)),
        "dist1": ((0, -0.054113, -0.054113), (8.2e-5, 4.1e-5, 4.1e-5), (0, 0, 3.8e-5)),
        "platform": (
            (-0.011547, -0.011547, -0.011547),
            (1.39e-4, 1.39e-4, 1.39e-4),
            (3.1e-5, 3.1e-5, 3.1e-5),
        ),
    }
    P = np.stack([_E[1], _E[2], _E[0]], axis=1)  # x -> y -> z -> x
    print("[inertia] compiled model vs robot_and_task.md §4.4 (legs 2, 3 by cyclic permutation), in B:")
    worst_c, worst_I = 0.0, 0.0
    for name in ["prox1", "prox2", "prox3", "dist1", "dist2", "dist3", "platform"]:
        b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name)
        Rq = np.zeros(9)
        mujoco.mju_quat2Mat(Rq, m.body_iquat[b])
        Rq = Rq.reshape(3, 3)
        I_W = Rq @ np.diag(m.body_inertia[b]) @ Rq.T
        com_B, I_B = CAM @ m.body_ipos[b], CAM @ I_W @ CAM.T
        key = name if name == "platform" else name[:-1] + "1"
        k = 0 if name == "platform" else int(name[-1]) - 1
        Pk = np.linalg.matrix_power(P, k)
        c_t, dg, od = (np.array(x, dtype=float) for x in table[key])
        I_t = np.diag(dg)
        I_t[0, 1] = I_t[1, 0] = od[0]
        I_t[0, 2] = I_t[2, 0] = od[1]
        I_t[1, 2] = I_t[2, 1] = od[2]
        c_t, I_t = Pk @ c_t, Pk @ I_t @ Pk.T
        ec, eI = np.abs(com_B - c_t).max(), np.abs(I_B - I_t).max()
        worst_c, worst_I = max(worst_c, ec), max(worst_I, eI)
        if k == 0:
            print(
                f"  {name:8s} m={m.body_mass[b]:.3f} com={np.round(com_B, 6) + 0.0} "
                f"I diag=({', '.join(f'{x:.3g}' for x in np.diag(I_B))}) "
                f"off(xy,xz,yz)=({', '.join(f'{x:.3g}' for x in I_B[[0, 0, 1], [1, 2, 2]])})"
            )
    print(
        f"  max |com - table| = {worst_c:.1e} m (table rounded to 1e-6), "
        f"max |I - table| = {worst_I:.1e} kg m^2 (table rounded to ~1e-6)"
    )
    exact = body_inertias(sim.robot)
    e_f = max(
        np.abs(CAM @ m.body_ipos[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, n)] - exact[n][1]).max()
        for n in exact
    )
    print(f"  compiled com vs the §4 formulas: max diff {e_f:.1e} m")

    # --- FK consistency after reset
    Rs = _random_poses(rng, 10)
    e_pose, e_cl = 0.0, {"wv": 0.0, "fk": 0.0, "connect": 0.0}
    for R in Rs:
        sim.reset(kin.ik(R), thetadot=rng.normal(0, 1.0, 3))
        e_pose = max(e_pose, _rot_angle(sim.platform_R, R))
        for key, v in sim.closure_errors.items():
            e_cl[key] = max(e_cl[key], v)
    eqv = np.abs(sim.data.efc_pos[sim.data.efc_type == mujoco.mjtConstraint.mjCNSTR_EQUALITY]).max()
    print(
        f"[reset] 10 random poses (random thetadot): max angle(platform_R, R) = {e_pose:.1e} rad; "
        f"|w.v| = {e_cl['wv']:.1e}, angle(R, fk) = {e_cl['fk']:.1e}, connect = {e_cl['connect']:.1e} rad; "
        f"efc_pos {eqv:.1e} m"
    )

    # --- falls under zero torque (docs/robot_and_task.md §5: limit in ~0.2-0.3 s)
    sim.reset()
    t_fall = None
    for k in range(100):
        sim.step(np.zeros(3), 10)
        if np.abs(sim.theta).max() > sim.position_limit:
            t_fall = sim.time
            break
    print(
        f"[fall] zero torque from home: |theta| reaches position_limit {sim.position_limit} at t = {t_fall:.3f} s"
    )

    # --- closure over a 20 s PD episode
    t0 = time.perf_counter()
    traj, worst, track = _pd_episode(sim, 20.0, seed=1)
    print(
        f"[episode] 20 s, PD (kp=5, kd=0.2) to a random smooth reference + U(+-0.1) N m, 10 ms holds: "
        f"max |theta| = {np.abs(traj).max():.3f} rad, max tracking error {track:.3f} rad; "
        f"closure max |w.v| = {worst['wv']:.1e}, angle(R, fk) = {worst['fk']:.1e}, "
        f"connect = {worst['connect']:.1e} rad ({time.perf_counter() - t0:.1f} s wall)"
    )
    for label, kw in [
        ("dt=0.5 ms", {"physics_dt": 5e-4}),
        ("dt=0.1 ms", {"physics_dt": 1e-4}),
        ("2 connects", {"closure_points": 2}),
        ("implicitfast", {"integrator": "implicitfast"}),
        ("default solimp", {"solimp": (0.9, 0.95, 0.001, 0.5, 2)}),
    ]:
        s2 = AgileEyeMujoco(**kw)
        tr2, w2, _ = _pd_episode(s2, 2.0, seed=1)
        print(
            f"  first 2 s vs {label:14s}: max |theta diff| = {np.abs(tr2 - traj[: len(tr2)]).max():.1e} rad, "
            f"closure |w.v| = {w2['wv']:.1e}, connect = {w2['connect']:.1e}"
        )

    # --- instantaneous accelerations vs hard closures
    for label, kw in [
        ("solimp 0.9999", {}),
        ("solimp default", {"solimp": (0.9, 0.95, 0.001, 0.5, 2)}),
        ("solimp 0.99", {"solimp": (0.99, 0.99, 0.001, 0.5, 2)}),
        ("2 connects", {"closure_points": 2}),
    ]:
        s2 = AgileEyeMujoco(**kw)
        r2 = np.random.default_rng(5)
        err = 0.0
        for R in _random_poses(r2, 5):
            s2.reset(kin.ik(R), thetadot=r2.normal(0, 3.0, 3))
            s2.data.ctrl[:3] = r2.uniform(-0.2, 0.2, 3)
            ref = _exact_qacc(s2)
            mujoco.mj_forward(s2.model, s2.data)
            err = max(err, np.abs(s2.data.qacc - ref).max() / np.abs(ref).max())
        print(f"[qacc] {label:15s}: max |qacc - qacc_hard| / max|qacc_hard| over 5 states = {err:.1e}")

    # --- static holding torques
    print(
        "[static] holding torque (MuJoCo, zero qacc) vs -sum_k J_k^T M_k (gravity moments from body coms in B):"
    )
    e_rel, e_naive = 0.0, 0.0
    for j, R in enumerate(np.concatenate([np.eye(3)[None], _random_poses(rng, 4)])):
        tau_sim = sim.holding_torque(kin.ik(R))
        tau_mod, tau_naive = sim.gravity_torque_model()
        e_rel = max(e_rel, np.abs(tau_sim - tau_mod).max() / np.abs(tau_mod).max())
        e_naive = max(e_naive, np.abs(tau_naive - tau_mod).max() / np.abs(tau_mod).max())
        print(
            f"  pose {j}: tau_sim = {np.array2string(tau_sim, precision=5)}  "
            f"tau_model = {np.array2string(tau_mod, precision=5)}  "
            f"-J^T M_total = {np.array2string(tau_naive, precision=5)}"
        )
    print(
        f"  max rel. error sim vs model = {e_rel:.1e}; the naive -J^T M_total is off by up to {e_naive:.0%} "
        f"(link moments do not pass through J)"
    )

    # --- bed
    sb = AgileEyeMujoco(bed=True)
    rpy = np.array([0.15, -0.1, 0.2])
    sb.reset(bed_rpy=rpy)
    R_WB, O_W = bed_transform(rpy, sb.robot["bed"]["pivot_depth"])
    e_bed = max(_rot_angle(sb.R_WB, R_WB), np.abs(sb.data.xpos[sb._base] - O_W).max())
    e_tilt = 0.0
    for R in _random_poses(rng, 3):
        tau_sim = sb.holding_torque(kin.ik(R))
        tau_mod = sb.gravity_torque_model()[0]
        e_tilt = max(e_tilt, np.abs(tau_sim - tau_mod).max() / np.abs(tau_mod).max())
    print(
        f"[bed] set_bed vs robot_and_task.md §6 (R_WB, O): {e_bed:.1e}; holding torque on the tilted "
        f"bed vs model: max rel. error {e_tilt:.1e}"
    )
    th_joint, err_sig, ce = _bed_episode(sb)
    th_fixed = _bed_episode(AgileEyeMujoco())[0]
    th_mocap = _bed_episode(AgileEyeMujoco(), mocap=True)[0]
    print(
        f"  1 s of 0.2 rad bed sinusoids (0.7/1.3/1.9 Hz), PD to home: bed angles vs signal {err_sig:.1e} rad, "
        f"closure |w.v| {ce['wv']:.1e}, connect {ce['connect']:.1e}; max |theta| {np.abs(th_joint).max():.4f} rad; "
        f"theta differs from a fixed base by {np.abs(th_joint - th_fixed).max():.4f} rad and from a mocap-base "
        f"model (no inertial loads) by {np.abs(th_joint - th_mocap).max():.4f} rad"
    )

    # --- speed, single thread
    sim.reset()
    N = 20000
    hold = np.clip(sim.holding_torque(np.zeros(3)), -1, 1)
    sim.reset()
    d = sim.data
    t0 = time.perf_counter()
    for k in range(N):
        d.ctrl[:3] = hold
        mujoco.mj_step(m, d)
    sps_loop = N / (time.perf_counter() - t0)
    sim.reset()
    t0 = time.perf_counter()
    for k in range(N // 10):
        d.ctrl[:3] = hold
        mujoco.mj_step(m, d, 10)
    sps_n = N / (time.perf_counter() - t0)
    sim.reset()
    t0 = time.perf_counter()
    for k in range(N // 10):
        sim.step(hold, 10)
        _ = sim.theta
    sps_cls = N / (time.perf_counter() - t0)
    sim.reset()
    tq = np.tile(hold, (N // 10, 1))
    sim.rollout(tq[:10])  # warm-up (scratch data)
    t0 = time.perf_counter()
    th_roll = sim.rollout(tq)
    sps_roll = N / (time.perf_counter() - t0)
    sim.reset()
    th_step = np.zeros((50, 3))
    for k in range(50):
        sim.step(hold, 10)
        th_step[k] = sim.theta
    print(
        f"[speed] single thread, fixed base, dt={m.opt.timestep}: mj_step Python loop {sps_loop:,.0f} steps/s; "
        f"mj_step(nstep=10) {sps_n:,.0f}; AgileEyeMujoco.step(n=10) {sps_cls:,.0f}; "
        f"mujoco.rollout {sps_roll:,.0f} steps/s (rollout == step loop: "
        f"{np.abs(th_roll[:50] - th_step).max():.1e} rad)"
    )
    s2 = AgileEyeMujoco(closure_points=2)
    t0 = time.perf_counter()
    for k in range(N // 10):
        s2.step(hold, 10)
    sps_2 = N / (time.perf_counter() - t0)
    sb.reset()
    bt = np.zeros((10, 9))
    t0 = time.perf_counter()
    for k in range(N // 10):
        sb.step(hold, 10, bed_traj=bt)
    sps_bed = N / (time.perf_counter() - t0)
    print(
        f"  2 connects step(n=10) {sps_2:,.0f} steps/s; bed model step(n=10, bed_traj) {sps_bed:,.0f} steps/s"
    )
    print(f"self-check done in {time.perf_counter() - t_start:.1f} s")


if __name__ == "__main__":
    self_check()
