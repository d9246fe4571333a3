"""What a robot's rigid bodies look like: the shapes a 3D view draws, for every robot.

Each simulator names its rigid bodies (``body_names``) and gives their poses as rapier holds
them (``body_poses``); a body's drawing is a list of :class:`Shape` s in the body's own frame,
which the pose carries to where the simulator has it. A viewer draws these without knowing the
robot: each :class:`Shape` says its kind, its points, and its ``role`` and ``limb`` (for
colours).

Every robot of :mod:`masac.robots` (the Delta, ...) describes its bodies in its own crate, from
its robot file, behind the robot interface (``parallel_robot::Simulated::bodies``);
:func:`shapes_from_native` turns that description (``RobotSimBatch.body_shapes``) into
:class:`Shape` s, so that one viewer draws every robot. The Agile Eye's class of episodes draws its
bodies in Python, from its robot file: :func:`masac.robots.agile_eye.bodies.body_shapes`
(``body_shapes`` here is that function under its older name, kept for existing code).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["Shape", "shapes_from_native"]


@dataclass(frozen=True)
class Shape:
    """One piece of a body's drawing, in the body's frame (m).

    ``kind``:
      - ``"tube"``: the polyline through ``points`` ``(k, 3)``, ``radius`` thick;
      - ``"cylinder"``: from ``points[0]`` to ``points[1]``, of ``radius``;
      - ``"mesh"``: triangles ``faces`` ``(f, 3)`` over the vertices ``points``;
      - ``"sphere"``: centred at ``points[0]``, of ``radius``.

    ``role`` says what it is (``motor``, ``base``, ``link``, ``joint``, ``platform``, ``axis``,
    ``bed``, ``payload``); ``limb`` the leg it belongs to (None: none).
    """

    kind: str
    points: np.ndarray
    role: str
    radius: float = 0.0
    faces: np.ndarray | None = field(default=None, compare=False)
    limb: int | None = None


def shapes_from_native(bodies: list) -> dict[str, list[Shape]]:
    """The drawings a robot of :mod:`masac.robots` gives its bodies (``RobotSimBatch.body_shapes``:
    ``(name, [shape dict, ...])`` per body, from the robot file), keyed by body name."""
    out: dict[str, list[Shape]] = {}
    for name, shapes in bodies:
        out[name] = [
            Shape(
                s["kind"],
                np.asarray(s["points"], dtype=float).reshape(-1, 3),
                s["role"],
                float(s["radius"]),
                faces=np.asarray(s["faces"], dtype=np.int64).reshape(-1, 3) if s["kind"] == "mesh" else None,
                limb=s["limb"],
            )
            for s in shapes
        ]
    return out


def __getattr__(name: str):
    if name == "body_shapes":  # the Agile Eye's drawing, in its folder; imported on first use
        from masac.robots.agile_eye.bodies import body_shapes

        return body_shapes
    raise AttributeError(f"module 'masac.bodies' has no attribute {name!r}")
