"""Drawing a robot: an RGB frame of the linkage, and episodes written to GIF or MP4.

The Agile Eye's picture (:func:`render_frame`) is an orthographic view of the robot in the world
frame W (z up): the base (grey), each leg's proximal and distal links as arcs on their spheres
(one colour per leg), the platform (the triangle of its three joint points) and the pointing
axis (black). The joint axes come from :func:`masac.robots.agile_eye.kinematics.joint_axes`, so
the drawing is the kinematics, not a copy of it.

Every other robot (:mod:`masac.robots`: the Delta) is drawn by :func:`render_bodies` from what
its simulator gives: each rapier body's pose and the shapes its robot file describes
(:mod:`masac.bodies`), the same drawing the 3D viewer shows, here as an orthographic picture.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

from masac.errors import InvalidValueError
from masac.files import atomic_write
from masac.robots.agile_eye import kinematics as kin

LEG_COLOURS = [(214, 69, 65), (46, 134, 193), (39, 174, 96)]


def _arc(a: np.ndarray, b: np.ndarray, radius: float, n: int = 16) -> np.ndarray:
    """Points on the great-circle arc of the sphere of ``radius`` from direction a to b."""
    ang = np.arccos(np.clip(a @ b, -1.0, 1.0))
    if ang < 1e-9:
        return np.stack([a * radius] * 2)
    s = np.linspace(0.0, 1.0, n)[:, None]
    pts = (np.sin((1 - s) * ang) * a + np.sin(s * ang) * b) / np.sin(ang)
    return pts * radius


def _view(azimuth: float, elevation: float) -> np.ndarray:
    """Rows: screen-right and screen-up axes of an orthographic camera, in W."""
    az, el = np.radians(azimuth), np.radians(elevation)
    right = np.array([-np.sin(az), np.cos(az), 0.0])
    forward = -np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    up = np.cross(right, forward)
    return np.stack([right, up])


def render_frame(
    theta: Sequence[float],
    R: np.ndarray,
    R_WB: np.ndarray | None = None,
    *,
    proximal_radius: float = 0.100,
    distal_radius: float = 0.085,
    size: tuple[int, int] = (360, 360),
    azimuth: float = 35.0,
    elevation: float = 20.0,
    text: str | None = None,
) -> np.ndarray:
    """An ``(H, W, 3)`` uint8 picture of the robot at motor angles ``theta`` and platform
    orientation ``R`` (in B), its base at ``R_WB`` (default ``CAM^T``: the bed at rest)."""
    R_WB = kin.CAM.T if R_WB is None else np.asarray(R_WB, dtype=float)
    axes = kin.joint_axes(np.asarray(theta, float), np.asarray(R, float))  # (3 legs, u/w/v, 3)
    W, H = size
    img = Image.new("RGB", (W, H), (250, 250, 250))
    draw = ImageDraw.Draw(img)
    P = _view(azimuth, elevation)
    scale = 0.38 * min(W, H) / proximal_radius
    centre = np.array([W / 2, H * 0.58])

    def px(points_b: np.ndarray) -> list[tuple[float, float]]:
        pts = (points_b @ R_WB.T) @ P.T
        return [(centre[0] + scale * x, centre[1] - scale * y) for x, y in np.atleast_2d(pts)]

    # Base: a plate below O, through the three motor points.
    motors = np.stack([axes[i, 0] * proximal_radius for i in range(3)])
    draw.polygon(px(motors), fill=(215, 215, 215), outline=(150, 150, 150))
    for i in range(3):
        u, w, v = axes[i]
        colour = LEG_COLOURS[i]
        draw.line(px(_arc(u, w, proximal_radius)), fill=colour, width=5)
        draw.line(px(_arc(w, v, distal_radius)), fill=tuple(int(c * 0.7) for c in colour), width=4)
        for p, r in [(u * proximal_radius, 6), (w * proximal_radius, 4)]:
            ((x, y),) = px(p)
            draw.ellipse([x - r, y - r, x + r, y + r], fill=(60, 60, 60))
    plat = np.stack([axes[i, 2] * distal_radius for i in range(3)])
    draw.polygon(px(plat), fill=(245, 200, 80), outline=(120, 90, 20))
    d = np.asarray(R, float) @ kin.CAM[:, 2]
    draw.line(px(np.stack([np.zeros(3), d * 1.6 * proximal_radius])), fill=(20, 20, 20), width=3)
    if text:
        draw.text((8, 8), text, fill=(30, 30, 30))
    return np.asarray(img, dtype=np.uint8).copy()


def _rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Points ``v`` ``(k, 3)`` rotated by the unit quaternion ``q`` (w, x, y, z)."""
    w, r = q[0], q[1:]
    t = 2.0 * np.cross(r, v)
    return v + w * t + np.cross(r, t)


def render_bodies(
    poses: np.ndarray,
    names: Sequence[str],
    shapes: dict,
    *,
    size: tuple[int, int] = (360, 360),
    azimuth: float = 35.0,
    elevation: float = 20.0,
    text: str | None = None,
) -> np.ndarray:
    """An ``(H, W, 3)`` uint8 orthographic picture of rigid bodies: body ``names[i]`` at pose
    ``poses[i]`` (position, then the quaternion w, x, y, z: the simulators' ``body_poses``)
    drawn with its ``shapes[name]`` (:class:`masac.bodies.Shape` s in the body's frame), the
    farthest first, coloured by role and limb as the 3D viewer colours them. The view fits
    the robot's extent."""
    from masac.viewer.scene import shape_colour

    W, H = size
    img = Image.new("RGB", (W, H), (250, 250, 250))
    draw = ImageDraw.Draw(img)
    P = _view(azimuth, elevation)
    depth_axis = np.cross(P[0], P[1])  # towards the camera
    pieces = []  # (depth, kind, points in W, radius, colour, faces)
    for pose, name in zip(np.asarray(poses, dtype=float), names, strict=True):
        for shape in shapes.get(name, []):
            pts = _rotate(pose[3:7], np.asarray(shape.points, dtype=float)) + pose[:3]
            pieces.append((float((pts @ depth_axis).mean()), shape, pts))
    if not pieces:
        raise InvalidValueError("shapes: no body has a shape to draw")
    every = np.concatenate([p for _, _, p in pieces])
    lo, hi = (every @ P.T).min(axis=0), (every @ P.T).max(axis=0)
    scale = 0.85 * min(W, H) / max(float((hi - lo).max()), 1e-9)
    mid = (lo + hi) / 2.0

    def px(points: np.ndarray) -> list[tuple[float, float]]:
        xy = (np.atleast_2d(points) @ P.T - mid) * scale
        return [(W / 2 + x, H / 2 - y) for x, y in xy]

    for _, shape, pts in sorted(pieces, key=lambda piece: piece[0]):
        colour = shape_colour(shape)
        width = max(1, int(round(2 * shape.radius * scale)))
        if shape.kind == "mesh" and shape.faces is not None:
            for face in shape.faces:
                draw.polygon(px(pts[face]), fill=colour, outline=tuple(int(0.7 * c) for c in colour))
        elif shape.kind == "sphere":
            ((x, y),) = px(pts[:1])
            r = max(2.0, shape.radius * scale)
            draw.ellipse([x - r, y - r, x + r, y + r], fill=colour)
        else:  # a tube (polyline) or a cylinder (its axis), as thick as they are
            draw.line(px(pts), fill=colour, width=min(width, max(W, H) // 8), joint="curve")
    if text:
        draw.text((8, 8), text, fill=(30, 30, 30))
    return np.asarray(img, dtype=np.uint8).copy()


def frame_of(env, env_index: int = 0, **kwargs) -> np.ndarray:
    """A picture of robot ``env_index`` of a batch env (or of a simulator) in its current state,
    with the simulated time written in a corner: the Agile Eye by :func:`render_frame` (its
    motor angles, platform and bed), any other robot by :func:`render_bodies` from its
    simulator's body poses and shapes. ``kwargs`` go to the drawing function."""
    sim = getattr(env, "sim", env)
    if not hasattr(sim, "bed_euler"):
        kwargs.setdefault("text", f"t = {sim.time[env_index]:.2f} s")
        return render_bodies(sim.body_poses()[env_index], sim.body_names, sim.body_shapes(), **kwargs)
    roll, pitch, yaw = sim.bed_euler[env_index]
    R_WB = kin.euler_zyx_to_R([yaw, pitch, roll]) @ kin.CAM.T
    geom = sim.limits
    kwargs.setdefault("text", f"t = {sim.time[env_index]:.2f} s")
    return render_frame(
        sim.theta[env_index],
        sim.platform_R[env_index],
        R_WB,
        proximal_radius=geom["proximal_radius"],
        distal_radius=geom["distal_radius"],
        **kwargs,
    )


def save_episode(frames: Iterable[np.ndarray], path: str | Path, fps: int = 25) -> Path:
    """Writes frames to a GIF (always available) or an MP4 (needs ``imageio-ffmpeg``),
    atomically: the file appears complete or not at all."""
    import imageio.v2 as imageio

    path = Path(path)
    frames = [np.asarray(f, dtype=np.uint8) for f in frames]
    if not frames:
        raise InvalidValueError("frames: no frame to write")
    suffix = path.suffix.lower()
    if suffix not in (".gif", ".mp4"):
        raise InvalidValueError(f"path: expected a .gif or .mp4 file, got {path.name!r}")

    def write(tmp: Path) -> None:
        if suffix == ".gif":
            imageio.mimsave(tmp, frames, duration=1000 / fps, loop=0)
        else:
            try:
                imageio.mimsave(tmp, frames, fps=fps)
            except Exception as exc:  # no ffmpeg plugin
                raise InvalidValueError(
                    f"path: writing MP4 needs imageio-ffmpeg ({exc}); use a .gif path"
                ) from None

    # the temporary file is made before the encoder starts: a file that cannot be written fails then
    return atomic_write(path, write)
