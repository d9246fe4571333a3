"""Rendering shared by the single-robot environments: ``render``/``close`` and the window of
``render_mode="human"``."""

from __future__ import annotations

import numpy as np

from masac.envs.render import frame_of


class HumanWindow:
    """Shows frames in a matplotlib window (no-op without a display backend)."""

    def __init__(self):
        self._fig = None
        self._img = None

    def show(self, frame: np.ndarray) -> None:
        import matplotlib
        import matplotlib.pyplot as plt

        if matplotlib.get_backend().lower() in ("agg", "pdf", "svg", "ps", "cairo", "template"):
            return
        if self._fig is None:
            self._fig, ax = plt.subplots()
            ax.axis("off")
            self._img = ax.imshow(frame)
        else:
            self._img.set_data(frame)
        self._fig.canvas.draw_idle()
        plt.pause(0.001)

    def close(self) -> None:
        if self._fig is not None:
            import matplotlib.pyplot as plt

            plt.close(self._fig)
            self._fig = None


class RenderingMixin:
    """``render``/``close`` of the single-robot environments (``render_mode``, ``_batch`` and
    ``_window`` are set by the env)."""

    def render(self):
        if self.render_mode is None:
            return None
        frame = frame_of(self._batch)
        if self.render_mode == "rgb_array":
            return frame
        self._window.show(frame)
        return None

    def close(self):
        if self._window is not None:
            self._window.close()
