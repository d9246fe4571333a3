"""What the Agile Eye's rigid bodies look like, from its robot file: the shapes a 3D view draws.

The simulator names its rigid bodies (:attr:`masac.robots.agile_eye.sim.AgileEyeSim.body_names`)
and gives their poses as rapier holds them
(:meth:`masac.robots.agile_eye.sim.AgileEyeSim.body_poses`); this module gives each body its
drawing, in the body's own frame, as :class:`masac.bodies.Shape` s (the shapes every robot's
bodies are drawn with). Every body of the Agile Eye is built at home with its origin at the
centre of rotation O (docs/simulator.md), so a body's shapes are the robot at home in the base
frame B, and the pose of the body carries them to where the simulator has it.

The geometry comes from the robot description alone (``[geometry]``, ``[inertia]``, ``[bed]``,
``[payload]``) and the joint axes at home
(:func:`masac.robots.agile_eye.kinematics.joint_axes`):

- ``base``: a motor housing on each motor axis ``u_i`` beyond the proximal radius, the plate
  through the motors, and the disturbance bed under it: its top, and the column down to the
  bed's pivot ``pivot_depth`` below O (the point the bed rotates about);
- ``proximal_i``: the quarter arc ``u_i -> w_i`` on the sphere of ``proximal_radius``, and the
  elbow joint on ``w_i`` between the two spheres;
- ``distal_i``: the quarter arc ``w_i -> v_i`` on the sphere of ``distal_radius``, and the
  platform joint on ``v_i``;
- ``platform``: the triangle of its three joint points, the disc the inertia models
  (``platform_disc_radius``, ``platform_disc_thickness``, its centre ``platform_com_offset``
  along the pointing axis), the pointing axis, and the payload when it has a mass.
"""

from __future__ import annotations

import tomllib

import numpy as np

from masac.bodies import Shape
from masac.robots.agile_eye import kinematics as kin

__all__ = ["body_shapes"]


def _arc(a: np.ndarray, b: np.ndarray, radius: float, n: int = 24) -> np.ndarray:
    """Points on the great-circle arc of the sphere of ``radius`` from direction ``a`` to ``b``."""
    ang = float(np.arccos(np.clip(a @ b, -1.0, 1.0)))
    s = np.linspace(0.0, 1.0, n)[:, None]
    if ang < 1e-9:
        return np.stack([a * radius] * 2)
    return (np.sin((1 - s) * ang) * a + np.sin(s * ang) * b) / np.sin(ang) * radius


def _square(centre: np.ndarray, normal: np.ndarray, half: float, thickness: float) -> Shape:
    """A flat box (a slab) of side ``2 half`` and ``thickness``, centred on ``centre``, normal
    to ``normal``, as a mesh."""
    n = normal / np.linalg.norm(normal)
    e1 = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    corners = [(-1, -1), (1, -1), (1, 1), (-1, 1)]
    top = [centre + half * (a * e1 + b * e2) + 0.5 * thickness * n for a, b in corners]
    bottom = [p - thickness * n for p in top]
    faces = [[0, 1, 2], [0, 2, 3], [4, 6, 5], [4, 7, 6]]
    for i in range(4):
        j = (i + 1) % 4
        faces += [[i, 4 + i, 4 + j], [i, 4 + j, j]]
    return Shape("mesh", np.array(top + bottom), "bed", faces=np.array(faces, dtype=np.int64))


def body_shapes(robot_toml: str) -> dict[str, list[Shape]]:
    """The drawing of every body of the Agile Eye described by ``robot_toml`` (the simulator's
    :attr:`~masac.robots.agile_eye.sim.AgileEyeSim.robot_toml`), keyed by the simulator's body names."""
    robot = tomllib.loads(robot_toml)
    geo, inertia, bed = robot["geometry"], robot["inertia"], robot["bed"]
    rp, rd = float(geo["proximal_radius"]), float(geo["distal_radius"])
    axes = kin.joint_axes(np.zeros(3), np.eye(3))  # (legs, u/w/v, 3) at home
    up = np.asarray(kin.CAM[:, 2])  # the pointing axis at home: up, with the bed at rest
    joint = 0.08 * rp  # joint radius, in proportion to the robot
    shapes: dict[str, list[Shape]] = {"base": []}
    motors = []
    for i in range(3):
        u, w, v = axes[i]
        shapes["base"].append(
            Shape(
                "cylinder",
                np.stack([u * (rp + 0.5 * joint), u * (rp + 3.0 * joint)]),
                "motor",
                1.3 * joint,
                limb=i,
            )
        )
        motors.append(u * (rp + 3.0 * joint))
        shapes[f"proximal_{i + 1}"] = [
            Shape("tube", _arc(u, w, rp), "link", 0.4 * joint, limb=i),
            Shape("cylinder", np.stack([w * (rd - joint), w * (rp + joint)]), "joint", 0.8 * joint, limb=i),
        ]
        shapes[f"distal_{i + 1}"] = [
            Shape("tube", _arc(w, v, rd), "link", 0.35 * joint, limb=i),
            Shape("cylinder", np.stack([v * (rd - joint), v * (rd + joint)]), "joint", 0.7 * joint, limb=i),
        ]
    shapes["base"].append(
        Shape("mesh", np.stack(motors), "base", faces=np.array([[0, 1, 2], [0, 2, 1]], dtype=np.int64))
    )
    # the bed: its top under the motors, and the column down to its pivot
    low = min(float(m @ up) for m in motors) - 1.5 * joint
    shapes["base"].append(_square(low * up, up, 1.6 * rp, joint))
    depth = float(bed["pivot_depth"])
    if depth > -low + joint:
        shapes["base"].append(Shape("cylinder", np.stack([low * up, -depth * up]), "bed", 1.5 * joint))
    shapes["base"].append(Shape("sphere", (-depth * up)[None], "bed", 2.2 * joint))
    v_points = np.stack([axes[i, 2] * rd for i in range(3)])
    platform = [
        Shape("mesh", v_points, "platform", faces=np.array([[0, 1, 2], [0, 2, 1]], dtype=np.int64)),
        Shape("cylinder", np.stack([np.zeros(3), 1.6 * rp * up]), "axis", 0.25 * joint),
    ]
    radius, thickness = float(inertia["platform_disc_radius"]), float(inertia["platform_disc_thickness"])
    centre = float(inertia["platform_com_offset"]) * up
    platform.append(
        Shape(
            "cylinder",
            np.stack([centre - 0.5 * thickness * up, centre + 0.5 * thickness * up]),
            "platform",
            radius,
        )
    )
    payload = robot.get("payload", {})
    if float(payload.get("mass", 0.0)) > 0.0:
        offset = np.asarray(payload.get("offset", [0.0, 0.0, 0.0]), dtype=float)
        platform.append(Shape("sphere", offset[None], "payload", 1.8 * joint))
    shapes["platform"] = platform
    return shapes
