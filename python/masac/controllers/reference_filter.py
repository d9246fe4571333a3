"""A causal estimate of the reference's position, velocity and acceleration from noisy samples.

A tracking controller is shown, at control step ``k``, the motor references of ``t_{k+1}`` and
``t_{k+2}`` (the tracking observation's preview), each with its IK noise. Differencing them
gives a velocity with noise ``sqrt(2) * 0.002 / 0.01 = 0.28 rad/s`` and an acceleration that is
mostly noise. :class:`ReferenceFilter` instead keeps the samples it has been shown (the
reference of ``t_1 .. t_{k+2}``; every instant's noise is drawn once, so a sample shown twice
is the same value) and fits a polynomial of degree 2 by least squares to the last ``window`` of
them, evaluated at a chosen instant near the newest samples (``at``, relative to ``t_{k+1}``):
a causal Savitzky-Golay estimate that uses nothing beyond the preview and never reads the
noise-free reference. Its weights depend only on how many samples it holds, so they are
precomputed.
"""

from __future__ import annotations

import numpy as np

from masac.errors import InvalidValueError
from masac.reference_fit import fit_weights


def _weights(m: int, dt: float, degree: int, at: float) -> np.ndarray:
    """``(3, m)``: position, velocity, acceleration at ``t_{k+1} + at`` from the last ``m``
    samples (the last being ``t_{k+2}``)."""
    return fit_weights((np.arange(m) - (m - 2)) * dt - at, degree)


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
    """

    def __init__(self, num_envs: int, dt: float, window: int = 30, degree: int = 2, at: float = 0.0):
        if not isinstance(window, (int, np.integer)) or window < 3:
            raise InvalidValueError(f"window: expected an int >= 3, got {window!r}")
        if degree not in (1, 2):
            raise InvalidValueError(f"degree: expected 1 or 2, got {degree!r}")
        self.window, self.degree, self.dt = int(window), int(degree), float(dt)
        self._w = {m: _weights(m, self.dt, self.degree, at) for m in range(2, self.window + 1)}
        self.history = np.zeros((num_envs, self.window, 3))
        self.count = np.zeros(num_envs, dtype=np.int64)

    def restart(self, mask: np.ndarray) -> None:
        """Forgets the history of the robots in ``mask`` (a new episode)."""
        self.count[mask] = 0

    def update(self, ref_next: np.ndarray, ref_after: np.ndarray) -> tuple[np.ndarray, ...]:
        """Takes this step's preview (the references of ``t_{k+1}`` and ``t_{k+2}``, each
        ``(n, 3)``) and returns the estimated position, velocity and acceleration of the
        reference at ``t_{k+1} + at``, each ``(n, 3)``."""
        n = ref_next.shape[0]
        first = self.count == 0
        # A new episode's first step shows two new samples, later steps one.
        self.history[first, -1] = ref_next[first]
        self.count[first] = 1
        self.history = np.roll(self.history, -1, axis=1)
        self.history[:, -1] = ref_after
        self.count = np.minimum(self.count + 1, self.window)
        out = np.zeros((3, n, 3))
        for m in np.unique(self.count):
            rows = self.count == m
            samples = self.history[rows, self.window - m :]  # (r, m, 3)
            out[:, rows] = np.einsum("qm,rmj->qrj", self._w[int(m)], samples)
        return out[0], out[1], out[2]
