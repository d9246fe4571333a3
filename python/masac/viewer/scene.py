"""The 3D scene of one or more recordings, in a viser server: the robots side by side (or
overlaid on one base, the later ones translucent), each body drawn from its shapes
(:mod:`masac.bodies`) at the pose the simulator recorded, the reference as a translucent ghost,
the motors' torques as arrows along their axes and as the colour of their housings.

The scene knows no robot: it draws the bodies a recording names with the shapes the recording
carries, and moves each to its recorded pose. :meth:`RobotScene.show` puts every robot at one
control instant; what is on screen for a body is then exactly the recorded pose
(:meth:`RobotScene.body_pose` reads it back from the scene's handles).
"""

from __future__ import annotations

import numpy as np

from masac.viewer.recording import Recording

#: colours of the limbs (legs), in order; a limb beyond them reuses them
LIMB_COLOURS = [(214, 69, 65), (46, 134, 193), (39, 174, 96), (155, 89, 182), (230, 126, 34), (22, 160, 133)]
#: colours of the shapes of no limb, by role
ROLE_COLOURS = {
    "motor": (70, 70, 70),
    "base": (150, 150, 155),
    "bed": (200, 200, 205),
    "platform": (245, 200, 80),
    "axis": (20, 20, 20),
    "payload": (120, 60, 160),
}
GHOST_COLOUR = (120, 190, 255)
GHOST_OPACITY = 0.28
#: the opacity of every robot but the first when they are overlaid
OVERLAY_OPACITY = 0.45
#: how several recordings share the scene: in a row along x, or overlaid on one base
LAYOUTS = ("side", "overlay")


def shape_colour(shape) -> tuple[int, int, int]:
    """A shape's colour: its limb's for links and joints, its role's otherwise."""
    if shape.limb is not None and shape.role in ("link", "joint"):
        c = LIMB_COLOURS[shape.limb % len(LIMB_COLOURS)]
        return c if shape.role == "link" else tuple(int(0.6 * x) for x in c)
    return ROLE_COLOURS.get(shape.role, (150, 150, 150))


def torque_colour(fraction: float) -> tuple[int, int, int]:
    """A torque as a colour: grey at zero, red towards +limit, blue towards -limit."""
    f = float(np.clip(fraction, -1.0, 1.0))
    grey = np.array(ROLE_COLOURS["motor"], dtype=float)
    end = np.array((230, 40, 30) if f >= 0 else (30, 90, 230), dtype=float)
    return tuple(int(round(x)) for x in grey + abs(f) * (end - grey))


def _quat_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The shortest rotation (w, x, y, z) taking direction ``a`` to direction ``b``."""
    a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
    c = float(a @ b)
    if c < -1.0 + 1e-12:
        axis = np.cross(a, [1.0, 0.0, 0.0])
        if np.linalg.norm(axis) < 1e-6:
            axis = np.cross(a, [0.0, 1.0, 0.0])
        axis /= np.linalg.norm(axis)
        return np.array([0.0, *axis])
    q = np.array([1.0 + c, *np.cross(a, b)])
    return q / np.linalg.norm(q)


def _rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    w, r = q[0], q[1:]
    t = 2.0 * np.cross(r, v)
    return v + w * t + np.cross(r, t)


def height_range(recording: Recording) -> tuple[float, float]:
    """The lowest and highest z of the robot's drawing at the recording's start (m)."""
    zs = []
    for pose, name in zip(recording.poses[0], recording.body_names, strict=True):
        for s in recording.shapes.get(name, []):
            z = pose[2] + np.array([_rotate(pose[3:], p)[2] for p in s.points])
            zs += [float(z.min()) - s.radius, float(z.max()) + s.radius]
    z0 = recording.poses[0, :, 2]
    return (min(zs), max(zs)) if zs else (float(z0.min()), float(z0.max()))


def robot_extent(recording: Recording) -> float:
    """The largest distance of a shape's point from its body's origin (m)."""
    pts = [np.linalg.norm(s.points, axis=-1).max() + s.radius for ss in recording.shapes.values() for s in ss]
    return float(max(pts)) if pts else 0.1


class RobotScene:
    """The robots of ``recordings`` in ``server``'s scene; :meth:`show` moves them to a control
    instant. ``layout="side"``: side by side along x (``spacing`` apart; default: from the
    robots' size), each with its ghost; ``"overlay"``: every robot on one base, the first
    opaque with its ghost (the episode's reference, the same for all), the others translucent
    (:data:`OVERLAY_OPACITY`), their labels stacked."""

    def __init__(
        self, server, recordings: list[Recording], spacing: float | None = None, layout: str = "side"
    ):
        from masac.errors import InvalidValueError

        if layout not in LAYOUTS:
            raise InvalidValueError(f"layout: expected one of {', '.join(LAYOUTS)}, got {layout!r}")
        self.server = server
        self.layout = layout
        self.recordings = list(recordings)
        size = max(robot_extent(r) for r in self.recordings)
        self.spacing = 2.6 * size if spacing is None else float(spacing)
        columns = 1 if layout == "overlay" else len(self.recordings)
        self.offsets = [0.0 if layout == "overlay" else j * self.spacing for j in range(len(self.recordings))]
        self.frames = max(len(r.t) for r in self.recordings)
        self.index = 0
        scene = server.scene
        scene.set_up_direction("+z")
        heights = [height_range(r) for r in self.recordings]
        low = min(h[0] for h in heights) - 0.15 * size
        scene.add_grid(
            "/ground",
            width=self.spacing * (columns + 1),
            height=4 * size,
            cell_size=size / 4,
            section_size=size,
            position=(self.spacing * (columns - 1) / 2, 0.0, low),
        )
        self._bodies: list[list] = []
        self._ghosts: list[list] = []
        self._motors: list[list] = []  # (body index, shape, handle) of each motor housing
        self._arrows: list = []
        self._labels: list = []
        for j, rec in enumerate(self.recordings):
            root = scene.add_frame(f"/robot_{j}", show_axes=False, position=(self.offsets[j], 0.0, 0.0))
            del root
            bodies, ghosts, motors = [], [], []
            overlaid = layout == "overlay" and j > 0
            opacity = OVERLAY_OPACITY if overlaid else None
            for b, name in enumerate(rec.body_names):
                frame = scene.add_frame(f"/robot_{j}/{name}", show_axes=False)
                bodies.append(frame)
                for s, shape in enumerate(rec.shapes.get(name, [])):
                    h = self._add_shape(f"/robot_{j}/{name}/s{s}", shape, shape_colour(shape), opacity)
                    if shape.role == "motor" and shape.kind == "cylinder":
                        motors.append((b, shape, h))
                if b == 0 or overlaid:
                    continue  # the ghost shares the robot's base; overlaid robots share the first's
                g = scene.add_frame(f"/robot_{j}/ghost/{name}", show_axes=False)
                ghosts.append(g)
                for s, shape in enumerate(rec.shapes.get(name, [])):
                    if shape.role in ("link", "platform", "joint"):
                        self._add_shape(f"/robot_{j}/ghost/{name}/s{s}", shape, GHOST_COLOUR, GHOST_OPACITY)
            self._bodies.append(bodies)
            self._ghosts.append(ghosts)
            self._motors.append(motors)
            self._arrows.append(
                scene.add_arrows(
                    f"/robot_{j}/torque",
                    points=np.zeros((max(1, len(motors)), 2, 3)),
                    colors=(230, 40, 30),
                    shaft_radius=0.12 * size / 10,
                    head_radius=0.3 * size / 10,
                    head_length=0.6 * size / 10,
                )
            )
            stacked = 0.25 * j if layout == "overlay" else 0.0
            self._labels.append(
                scene.add_label(
                    f"/robot_{j}/label",
                    rec.label + (" (translucent)" if overlaid else ""),
                    position=(0.0, 0.0, heights[j][1] + (0.25 + stacked) * size),
                    anchor="bottom-center",
                )
            )
        self.size = size
        self._columns = columns
        self._plot_markers: list = []  # (handle, x of t_0, metres per second) of each plot
        self._aim_camera(width=self.spacing * columns)
        self.ghost_visible = True
        self.show(0)

    def _aim_camera(self, width: float, shift: float = 0.0) -> None:
        """Points the initial camera at the row (``width`` wide; ``shift``: how far right of the
        row's centre the middle of what is shown lies)."""
        # the camera aims right of the row's centre, so the robots sit left of the control panel
        centre = float(np.mean([float(r.poses[0, :, 2].mean()) for r in self.recordings]))
        aim = np.array([self.spacing * (self._columns - 1) / 2 + 0.25 * self.spacing + shift, 0.0, centre])
        reach = max(2.0 * self.size, 0.45 * width + 0.9 * self.size)
        az, el = np.radians(-82.0), np.radians(24.0)  # from the front, a little from the left
        eye = aim + reach * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
        self.server.initial_camera.position = tuple(eye)
        self.server.initial_camera.look_at = tuple(aim)
        self.server.initial_camera.up = (0.0, 0.0, 1.0)

    def add_plots(self, points: int = 600) -> None:
        """Draws every recording's per-motor tracking error and torque as plots in the scene, right
        of the robots (an HTML recording keeps the scene only, not the live viewer's GUI plots):
        each panel the whole episode's curves (``points`` per curve at most), its zero line and
        its range in its title, and a marker line that :meth:`show` moves to the instant on
        screen."""
        scene = self.server.scene
        size = self.size
        width, height, gap = 2.4 * size, 0.55 * size, 0.3 * size
        x0 = self.spacing * (self._columns - 1) + 1.4 * size
        top = max(h[1] for h in map(height_range, self.recordings)) + 0.2 * size
        panel = 0
        for j, rec in enumerate(self.recordings):
            idx = np.unique(np.linspace(0, len(rec.t) - 1, min(len(rec.t), points)).round().astype(int))
            span = max(float(rec.t[-1] - rec.t[0]), 1e-9)
            for what, values, unit in (("error", rec.error, "rad"), ("torque", rec.torque, "N*m")):
                z1 = top - panel * (height + gap)
                z0 = z1 - height
                low, high = float(values.min()), float(values.max())
                if high - low < 1e-12:
                    low, high = low - 1.0, high + 1.0
                name = f"/plots/p{panel}"

                def at(t, v, low=low, high=high, z0=z0):
                    return np.stack(
                        [
                            x0 + (t - rec.t[0]) / span * width,
                            np.zeros_like(t),
                            z0 + (v - low) / (high - low) * height,
                        ],
                        axis=-1,
                    )

                box = np.array([[x0, 0, z0], [x0 + width, 0, z0], [x0 + width, 0, z1], [x0, 0, z1]])
                frame = np.stack([box, np.roll(box, -1, axis=0)], axis=1)
                if low < 0.0 < high:
                    zero = at(np.array([rec.t[0], rec.t[-1]]), np.zeros(2))
                    frame = np.concatenate([frame, zero[None]])
                scene.add_line_segments(
                    f"{name}/frame", frame, (120, 120, 120), thickness=2.0, thickness_units="screen"
                )
                for m in range(values.shape[1]):
                    curve = at(rec.t[idx], values[idx, m])
                    scene.add_line_segments(
                        f"{name}/motor{m + 1}",
                        np.stack([curve[:-1], curve[1:]], axis=1),
                        LIMB_COLOURS[m % len(LIMB_COLOURS)],
                        thickness=3.0,
                        thickness_units="screen",
                    )
                scene.add_label(
                    f"{name}/title",
                    f"{rec.label}: {what} ({unit}), {low:.3g} .. {high:.3g}",
                    position=(x0, 0.0, z1 + 0.04 * size),
                    anchor="bottom-left",
                )
                marker = scene.add_line_segments(
                    f"{name}/marker",
                    np.array([[[0.0, -0.01 * size, z0], [0.0, -0.01 * size, z1]]]),
                    (20, 20, 20),
                    thickness=3.0,
                    thickness_units="screen",
                    position=(x0, 0.0, 0.0),
                )
                self._plot_markers.append((j, marker, x0, width / span))
                panel += 1
        self._aim_camera(
            width=self.spacing * self._columns + width + 1.4 * size, shift=0.5 * (width + 1.4 * size)
        )
        self.show(self.index)

    def _add_shape(self, name: str, shape, colour, opacity):
        scene = self.server.scene
        # no shadows: a browser without a GPU (software WebGL) draws the scene several times faster
        kw = {"cast_shadow": False, "receive_shadow": False}
        if opacity is not None:
            kw["opacity"] = opacity
        if shape.kind == "tube":
            seg = np.stack([shape.points[:-1], shape.points[1:]], axis=1)
            return scene.add_line_segments(
                name, seg, colour, thickness=2.0 * shape.radius, thickness_units="world"
            )
        if shape.kind == "cylinder":
            a, b = shape.points[0], shape.points[1]
            axis = b - a
            return scene.add_cylinder(
                name,
                radius=shape.radius,
                height=float(np.linalg.norm(axis)),
                color=colour,
                wxyz=tuple(_quat_between(np.array([0.0, 0.0, 1.0]), axis)),
                position=tuple((a + b) / 2),
                **kw,
            )
        if shape.kind == "sphere":
            return scene.add_icosphere(
                name, radius=shape.radius, color=colour, position=tuple(shape.points[0]), **kw
            )
        if shape.kind == "mesh":
            return scene.add_mesh_simple(
                name,
                shape.points.astype(np.float32),
                shape.faces.astype(np.uint32),
                color=colour,
                side="double",
                **kw,
            )
        raise ValueError(f"shape: unknown kind {shape.kind!r}")

    def set_ghost_visible(self, visible: bool) -> None:
        self.ghost_visible = bool(visible)
        for ghosts in self._ghosts:
            for g in ghosts:
                g.visible = self.ghost_visible

    def show(self, index: int) -> None:
        """Every robot at control instant ``index`` (a recording that ended earlier stays at
        its last instant)."""
        self.index = int(np.clip(index, 0, self.frames - 1))
        with self.server.atomic():
            for j, rec in enumerate(self.recordings):
                k = min(self.index, len(rec.t) - 1)
                for frame, pose in zip(self._bodies[j], rec.poses[k], strict=True):
                    frame.position = tuple(pose[:3])
                    frame.wxyz = tuple(pose[3:])
                for frame, pose in zip(
                    self._ghosts[j], rec.ghost[k, 1:] if self._ghosts[j] else [], strict=True
                ):
                    frame.position = tuple(pose[:3])
                    frame.wxyz = tuple(pose[3:])
                base = rec.poses[k]
                points = []
                for m, (b, shape, handle) in enumerate(self._motors[j]):
                    fraction = rec.torque[k, m] / rec.motor_limits[m] if m < rec.dof else 0.0
                    handle.color = torque_colour(fraction)
                    q, o = base[b, 3:], base[b, :3]
                    start = o + _rotate(q, shape.points[1])
                    direction = _rotate(q, shape.points[1] - shape.points[0])
                    direction /= np.linalg.norm(direction)
                    points.append([start, start + direction * fraction * 0.8 * self.spacing / 2.6])
                if points:
                    self._arrows[j].points = np.asarray(points, dtype=np.float32)
            for j, marker, x0, per_second in self._plot_markers:
                rec = self.recordings[j]
                k = min(self.index, len(rec.t) - 1)
                marker.position = (x0 + float(rec.t[k] - rec.t[0]) * per_second, 0.0, 0.0)

    def plot_marker(self, panel: int) -> float:
        """Where plot ``panel``'s marker is (x, m): :meth:`add_plots` puts instant ``t`` at
        ``x0 + (t - t_0) * width / duration``."""
        return float(self._plot_markers[panel][1].position[0])

    def body_pose(self, robot: int, body: int) -> np.ndarray:
        """The pose ``(7,)`` (x, y, z, qw, qx, qy, qz) the scene has for body ``body`` of robot
        ``robot``, relative to that robot's place in the row."""
        frame = self._bodies[robot][body]
        return np.array([*frame.position, *frame.wxyz], dtype=float)

    def motor_drawing(self, robot: int) -> list[tuple[tuple[int, int, int], np.ndarray]]:
        """What robot ``robot``'s motors look like on screen: each housing's colour and its
        torque arrow ``(2, 3)`` (start, end), in the order of the motors."""
        arrows = np.asarray(self._arrows[robot].points, dtype=float)
        return [(tuple(h.color), arrows[m]) for m, (_, _, h) in enumerate(self._motors[robot])]
