"""A causal estimate of the reference's position, velocity and acceleration from noisy samples.

A tracking controller is shown, at control step ``k``, the motor references of ``t_{k+1}`` and
``t_{k+2}`` (the tracking observation's shortest preview; an env with ``preview=P`` shows up to
``t_{k+P}``), each with its IK noise. Differencing them
gives a velocity with noise ``sqrt(2) * 0.002 / 0.01 = 0.28 rad/s`` and an acceleration that is
mostly noise. :class:`ReferenceFilter` instead keeps the samples it has been shown (the
reference of ``t_1 .. t_{k+ahead}``; every instant's noise is drawn once, so a sample shown
twice is the same value) and fits a polynomial of degree 2 by least squares to the last ``window`` of
them, evaluated at a chosen instant near the newest samples (``at``, relative to ``t_{k+1}``):
a causal Savitzky-Golay estimate that uses nothing beyond the preview and never reads the
noise-free reference. Its weights depend only on how many samples it holds, so they are
precomputed.
"""

from __future__ import annotations

import numpy as np

from masac.errors import InvalidValueError
from masac.reference_fit import fit_weights


def _weights(m: int, dt: float, degree: int, at: float, ahead: int) -> np.ndarray:
    """``(3, m)``: position, velocity, acceleration at ``t_{k+1} + at`` from the last ``m``
    samples (the last being ``t_{k+ahead}``)."""
    return fit_weights((np.arange(m) - (m - ahead)) * dt - at, degree)


class ReferenceFilter:
    """Per-robot history of shown reference samples and their polynomial fit.

    Args:
        num_envs: robots (each keeps its own history).
        dt: the control period (s).
        window: samples fitted (>= 3); a longer window averages more noise away and lags a
            fast reference more.
        degree: polynomial degree (1 or 2).
        at: where the estimate is evaluated, in seconds after ``t_{k+1}`` (``-dt``: at
            ``t_k``).
        ahead: how many samples of each step's preview the filter reads, ``t_{k+1}`` ..
            ``t_{k+ahead}`` (>= 2, default 2: the shortest preview an env shows). A longer
            preview puts samples on both sides of ``t_k``, so the fit no longer lags the
            reference there: the same window then averages the noise away without the lag.
    """

    def __init__(
        self, num_envs: int, dt: float, window: int = 30, degree: int = 2, at: float = 0.0, ahead: int = 2
    ):
        if not isinstance(window, (int, np.integer)) or window < 3:
            raise InvalidValueError(f"window: expected an int >= 3, got {window!r}")
        if degree not in (1, 2):
            raise InvalidValueError(f"degree: expected 1 or 2, got {degree!r}")
        if isinstance(ahead, bool) or not isinstance(ahead, (int, np.integer)) or not 2 <= ahead <= window:
            raise InvalidValueError(f"ahead: expected an int in [2, window = {window}], got {ahead!r}")
        self.window, self.degree, self.dt, self.ahead = int(window), int(degree), float(dt), int(ahead)
        self._w = {m: _weights(m, self.dt, self.degree, at, self.ahead) for m in range(2, self.window + 1)}
        self.num_envs = int(num_envs)
        self.history: np.ndarray | None = None  # (n, window, dof), sized by the first update
        self.count = np.zeros(num_envs, dtype=np.int64)

    def restart(self, mask: np.ndarray) -> None:
        """Forgets the history of the robots in ``mask`` (a new episode)."""
        self.count[mask] = 0

    def update(self, preview: np.ndarray) -> tuple[np.ndarray, ...]:
        """Takes this step's preview (the references of ``t_{k+1}``, ``t_{k+2}``, ...,
        ``(n, P, dof)`` with ``P >= ahead``; the first ``ahead`` are read) and returns the
        estimated position, velocity and acceleration of the reference at ``t_{k+1} + at``,
        each ``(n, dof)``."""
        preview = np.asarray(preview, dtype=np.float64)
        if preview.ndim != 3 or preview.shape[0] != self.num_envs or preview.shape[1] < self.ahead:
            raise InvalidValueError(
                f"preview: expected ({self.num_envs}, >= {self.ahead}, dof) reference samples, "
                f"got shape {preview.shape}"
            )
        n, A = self.num_envs, self.ahead
        if self.history is None:
            self.history = np.zeros((n, self.window, preview.shape[2]))
        first = self.count == 0
        # A new episode's first step shows `ahead` new samples, later steps one (the newest):
        # every instant's noise is drawn once, so the older ones are the samples kept.
        self.history[first, -(A - 1) :] = preview[first, : A - 1]
        self.count[first] = A - 1
        self.history = np.roll(self.history, -1, axis=1)
        self.history[:, -1] = preview[:, A - 1]
        self.count = np.minimum(self.count + 1, self.window)
        out = np.zeros((3, n, preview.shape[2]))
        for m in np.unique(self.count):
            rows = self.count == m
            samples = self.history[rows, self.window - m :]  # (r, m, dof)
            out[:, rows] = np.einsum("qm,rmj->qrj", self._w[int(m)], samples)
        return out[0], out[1], out[2]
