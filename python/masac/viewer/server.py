"""The viewer's web server: the scene of :mod:`masac.viewer.scene` in a viser server (the robots
side by side or overlaid), with a timeline (play, pause, a slider to scrub, the speed), the reference ghost on or off, and, for
every controller, its per-motor tracking error and torque plotted against time with a marker at
the instant on screen.

The server listens on loopback (``127.0.0.1``) unless told otherwise; a port that is taken is
an error (viser itself would quietly move to the next one). :class:`ViewerServer` runs in the
background: :meth:`ViewerServer.serve_forever` blocks until Ctrl-C, :meth:`ViewerServer.stop`
ends it.
"""

from __future__ import annotations

import errno
import socket
import threading
import time

import numpy as np

from masac.errors import InvalidValueError, MasacIOError
from masac.viewer import quiet_viser, require_viser, stop_quietly
from masac.viewer.recording import Recording
from masac.viewer.scene import LIMB_COLOURS, RobotScene

#: playback speeds offered (simulated seconds per wall-clock second)
SPEEDS = ("0.1x", "0.25x", "0.5x", "1x", "2x", "4x")
#: the most points a plot draws per curve (longer episodes are thinned for the browser)
PLOT_POINTS = 600


def check_port_free(host: str, port: int) -> None:
    """Raises :class:`~masac.errors.MasacIOError` when ``host:port`` cannot be listened on (in
    use, or an address of no interface here)."""
    if port == 0:
        return
    with socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_STREAM) as s:
        try:
            s.bind((host, port))
        except OSError as exc:
            if exc.errno == errno.EADDRINUSE:
                raise MasacIOError(
                    f"port: {host}:{port} is in use (another viewer?); choose another --port, or 0 for any free one"
                ) from None
            raise MasacIOError(f"host: cannot listen on {host}:{port} ({exc.strerror or exc})") from None


def _hex(c) -> str:
    r, g, b = (int(x) for x in c)
    return f"#{r:02x}{g:02x}{b:02x}"


class ViewerServer:
    """The viewer of ``recordings`` (several: on one timeline, side by side or overlaid as
    ``layout`` says, :data:`masac.viewer.scene.LAYOUTS`), served at ``http://host:port``
    (``port=0``: any free port; :attr:`url` says which)."""

    def __init__(
        self,
        recordings: list[Recording],
        host: str = "127.0.0.1",
        port: int = 8080,
        title: str = "masac",
        layout: str = "side",
    ):
        viser = require_viser()
        self.layout = layout
        check_port_free(host, port)
        with quiet_viser():
            self.server = viser.ViserServer(host=host, port=port, label=title, verbose=False)
        if port != 0 and self.server.get_port() != port:  # taken between the check and viser's bind
            stop_quietly(self.server)
            raise MasacIOError(f"port: {host}:{port} is in use; choose another --port, or 0 for any free one")
        self.host = host
        self._lock = threading.RLock()
        self._playing = False
        self._speed = 1.0
        self._stop = threading.Event()
        self._curve = None
        self._build_controls()
        self._episode_gui: list = []
        self.scene = None
        self.dt = 0.01
        if recordings:
            self.show_recordings(recordings)
        else:
            self._summary_md.content = "*Waiting for the first episode.*"
        self._thread = threading.Thread(target=self._play_loop, name="masac-viewer-playback", daemon=True)
        self._thread.start()

    # ------------------------------------------------------------------------------------------
    @property
    def port(self) -> int:
        return int(self.server.get_port())

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{host}:{self.port}"

    @property
    def index(self) -> int:
        """The control instant on screen."""
        return 0 if self.scene is None else self.scene.index

    @property
    def playing(self) -> bool:
        return self._playing

    # ------------------------------------------------------------------------------------------
    def _build_controls(self) -> None:
        gui = self.server.gui
        self._summary_md = gui.add_markdown("", order=0)
        with gui.add_folder("Timeline", order=1):
            self._play = gui.add_button("Play", icon=None)
            # the control instant, an integer (a float slider's rounding would echo back)
            self._time = gui.add_slider("instant", min=0, max=1, step=1, initial_value=0)
            self._clock = gui.add_text("t (s)", initial_value="0.00", disabled=True)
            self._speed_gui = gui.add_dropdown("speed", SPEEDS, initial_value="1x")
            self._ghost = gui.add_checkbox("reference ghost", True)
        self._play.on_click(lambda _: self.toggle())
        self._time.on_update(lambda _: self._seek_from_slider())
        self._speed_gui.on_update(lambda _: self._set_speed(self._speed_gui.value))
        self._ghost.on_update(lambda _: self.scene.set_ghost_visible(self._ghost.value))

    def show_recordings(self, recordings: list[Recording], note: str = "") -> None:
        """Shows ``recordings`` instead of what the viewer showed (the scene, the table and the
        plots anew; the timeline at their start, paused). ``note`` heads the table."""
        if not recordings:
            raise InvalidValueError("recordings: nothing to show")
        with self._lock:
            self._playing = False
            self._play.label = "Play"
            if self.scene is not None:
                self.server.scene.reset()
            for handle in self._episode_gui:
                handle.remove()
            self.recordings = list(recordings)
            self.dt = min(r.control_period for r in self.recordings)
            self.scene = RobotScene(self.server, self.recordings, layout=self.layout)
            self.scene.set_ghost_visible(self._ghost.value)
            self._summary_md.content = (note + "\n\n" if note else "") + self._summary()
            self._syncing = True
            try:
                self._time.max = self.scene.frames - 1
                self._time.value = 0
            finally:
                self._syncing = False
            self._clock.value = "0.00"
            gui = self.server.gui
            self._plots, self._episode_gui = [], []
            for j, rec in enumerate(self.recordings):
                with gui.add_folder(rec.label, order=10 + j) as folder:
                    self._plots.append(
                        (
                            self._plot(rec, rec.error, f"{rec.label}: error (rad)"),
                            self._plot(rec, rec.torque, f"{rec.label}: torque (N*m)"),
                        )
                    )
                self._episode_gui.append(folder)
            self._update_markers()

    def show_curve(self, steps, values, title: str = "evaluation RMSE sum (rad)") -> None:
        """A curve over training steps (the periodic evaluations so far), above the episode."""
        import viser.uplot as uplot

        data = (np.asarray(steps, dtype=float), np.asarray(values, dtype=float))
        with self._lock:
            if self._curve is None:
                self._curve = self.server.gui.add_uplot(
                    data,
                    (uplot.Series(label="steps"), uplot.Series(label="RMSE sum", stroke="#d64541", width=2)),
                    title=title,
                    aspect=2.0,
                    scales={"x": {"time": False}},
                    order=0.5,
                )
            else:
                self._curve.data = data

    def _summary(self) -> str:
        dof = max(r.dof for r in self.recordings)
        rows = [
            "| controller | " + " | ".join(f"motor {i + 1}" for i in range(dof)) + " | sum |",
            "|---" * (dof + 2) + "|",
        ]
        for rec in self.recordings:
            m = rec.rmse
            rows.append(f"| {rec.label} | " + " | ".join(f"{x:.4f}" for x in m) + f" | {m.sum():.4f} |")
        return "**RMSE (rad) on this episode**\n\n" + "\n".join(rows)

    def _thin(self, rec: Recording) -> np.ndarray:
        return np.unique(np.linspace(0, len(rec.t) - 1, min(len(rec.t), PLOT_POINTS)).round().astype(int))

    def _plot(self, rec: Recording, values: np.ndarray, title: str):
        import viser.uplot as uplot

        idx = self._thin(rec)
        series = [uplot.Series(label="t (s)")]
        for i in range(values.shape[1]):
            series.append(uplot.Series(label=f"motor {i + 1}", stroke=_hex(LIMB_COLOURS[i]), width=1.5))
        low, high = float(values.min()), float(values.max())
        pad = 0.05 * (high - low) + 1e-9
        scales = {
            "x": {"time": False, "auto": False, "range": [float(rec.t[0]), float(rec.t[-1])]},
            "y": {"auto": False, "range": [low - pad, high + pad]},
        }
        handle = self.server.gui.add_uplot(
            self._so_far(rec, idx, values, 0), tuple(series), title=title, aspect=2.0, scales=scales
        )
        return handle, idx, values  # idx: the recording's instants the plot shows

    @staticmethod
    def _so_far(rec: Recording, idx: np.ndarray, values: np.ndarray, k: int) -> tuple:
        """The curves from the episode's start to instant ``k`` (the plot's end is the instant
        on screen)."""
        shown = idx[idx <= k]
        if shown.size == 0 or shown[-1] != k:
            shown = np.append(shown, k)
        return (rec.t[shown], *values[shown].T)

    def _update_markers(self) -> None:
        for rec, plots in zip(self.recordings, self._plots, strict=True):
            k = min(self.scene.index, len(rec.t) - 1)
            for handle, idx, values in plots:
                handle.data = self._so_far(rec, idx, values, k)

    # ------------------------------------------------------------------------------------------
    def seek(self, index: int) -> None:
        """Shows control instant ``index`` (the slider follows)."""
        with self._lock:
            if self.scene is None:
                return
            self.scene.show(index)
            self._syncing = True
            try:
                self._time.value = self.scene.index
            finally:
                self._syncing = False
            self._clock.value = f"{self.scene.index * self.dt:.2f}"
            self._update_markers()

    def _seek_from_slider(self) -> None:
        if (
            getattr(self, "_syncing", False)
            or self.scene is None
            or int(self._time.value) == self.scene.index
        ):
            return
        with self._lock:
            self.scene.show(int(self._time.value))
            self._clock.value = f"{self.scene.index * self.dt:.2f}"
            self._update_markers()

    def _set_speed(self, text: str) -> None:
        self._speed = float(text.rstrip("x"))

    def play(self) -> None:
        with self._lock:
            if self.scene is None:
                return
            if self.scene.index >= self.scene.frames - 1:
                self.seek(0)
            self._playing = True
            self._play.label = "Pause"

    def pause(self) -> None:
        with self._lock:
            self._playing = False
            self._play.label = "Play"

    def toggle(self) -> None:
        self.pause() if self._playing else self.play()

    def _play_loop(self) -> None:
        """Advances the timeline while playing: ``speed`` simulated seconds per second, at up
        to 30 pictures per second; stops at the episode's end."""
        position = None
        last = time.perf_counter()
        while not self._stop.wait(1 / 30):
            with self._lock:
                now = time.perf_counter()
                if not self._playing or self.scene is None:
                    position, last = None, now
                    continue
                if position is None:
                    position = self.scene.index * self.dt
                position += (now - last) * self._speed
                last = now
                k = int(position / self.dt)
                if k >= self.scene.frames - 1:
                    self.seek(self.scene.frames - 1)
                    self.pause()
                elif k != self.scene.index:
                    self.seek(k)

    # ------------------------------------------------------------------------------------------
    def serve_forever(self) -> None:
        """Blocks until Ctrl-C (or :meth:`stop`), then stops the server."""
        try:
            while not self._stop.wait(0.5):
                pass
        except KeyboardInterrupt:
            pass
        finally:
            self.stop()

    def stop(self) -> None:
        """Stops playback and the server (idempotent)."""
        if self._stop.is_set():
            return
        self._stop.set()
        self._thread.join(timeout=2.0)
        stop_quietly(self.server)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.stop()
