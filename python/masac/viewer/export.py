"""Recordings written as files that open later without masac: a self-contained HTML page (the
viewer's scene with viser's playback bar: play, pause, scrub, speed; any browser, offline) or
a ``.viser`` file (viser's recording format, played by viser's client).

The file holds the scene of :mod:`masac.viewer.scene` at every shown instant (the episode
thinned to ``fps`` pictures per simulated second). viser records the scene only, not its GUI, so
the live viewer's plots (uPlot, in the control panel) cannot be in it; the file draws the same
per-motor error and torque curves in the scene instead, right of the robots, with a marker that
follows the playback (:meth:`masac.viewer.scene.RobotScene.add_plots`).
"""

from __future__ import annotations

import os
from pathlib import Path

from masac.errors import InvalidValueError
from masac.files import atomic_write
from masac.viewer import quiet_viser, require_viser, stop_quietly
from masac.viewer.recording import Recording
from masac.viewer.scene import RobotScene

FORMATS = {".html": "html", ".viser": "viser"}


def scene_bytes(
    recordings: list[Recording], fps: int = 25, html: bool = True, layout: str = "side", plots: bool = True
) -> bytes:
    """The recording of ``recordings``' scene (side by side or overlaid: ``layout``; with the
    plots in the scene unless ``plots=False``): an HTML page or ``.viser`` bytes."""
    viser = require_viser()
    if fps < 1:
        raise InvalidValueError(f"fps: expected an int >= 1, got {fps}")
    with quiet_viser():
        server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        scene = RobotScene(server, recordings, layout=layout)
        if plots:
            scene.add_plots()
        serializer = server.get_scene_serializer()
        dt = min(r.control_period for r in recordings)
        every = max(1, int(round(1.0 / (fps * dt))))
        shown = list(range(0, scene.frames, every))
        if shown[-1] != scene.frames - 1:
            shown.append(scene.frames - 1)
        for a, b in zip(shown, shown[1:] + [None], strict=True):
            scene.show(a)
            if b is not None:  # the picture of instant a lasts until instant b
                serializer.insert_sleep((b - a) * dt)
        return serializer.as_html().encode() if html else serializer.serialize()
    finally:
        stop_quietly(server)


def write_recording(
    recordings: list[Recording],
    path: str | os.PathLike,
    fps: int = 25,
    layout: str = "side",
    plots: bool = True,
) -> Path:
    """Writes ``recordings`` to ``path`` (``.html`` or ``.viser``), atomically (``layout``,
    ``plots``: :func:`scene_bytes`)."""
    path = Path(path)
    kind = FORMATS.get(path.suffix.lower())
    if kind is None:
        raise InvalidValueError(f"path: expected a .html or .viser file, got {path.name!r}")
    data = scene_bytes(recordings, fps=fps, html=kind == "html", layout=layout, plots=plots)
    return atomic_write(path, data)  # a page to share: the umask's permissions, not private


__all__ = ["write_recording", "scene_bytes", "FORMATS"]
