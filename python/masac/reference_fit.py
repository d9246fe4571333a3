"""Least-squares polynomial fits of reference samples: the one linear filter of the reference.

A reference shown with IK noise on every sample is smoothed by fitting a polynomial (degree 2)
to a set of its samples and reading the fit at the instant wanted. The fit is linear in the
samples, so it is a row of weights per estimate (position, velocity, acceleration), computed
once: :func:`fit_weights`. The agents' filtered PD prior (``actor_prior="pd-filtered"``), the
observation's fitted features (``reference_features="fit"``) and the model-based controllers'
:class:`~masac.controllers.reference_filter.ReferenceFilter` all use it.

>>> import numpy as np
>>> from masac.reference_fit import fit_weights
>>> w = fit_weights([-2, -1, 0, 1, 2])
>>> abs(round(float(w[0] @ np.array([4.0, 1.0, 0.0, 1.0, 4.0])), 12))  # t^2 at t = 0
0.0
>>> round(float(w[2] @ np.array([4.0, 1.0, 0.0, 1.0, 4.0])), 12)  # its second derivative
2.0
"""

from __future__ import annotations

import numpy as np

__all__ = ["fit_weights"]


def fit_weights(times, degree: int = 2) -> np.ndarray:
    """``(3, m)``: the weights that give the position, velocity and acceleration at time 0 of
    the least-squares polynomial of degree ``degree`` (at most ``m - 1``) through samples taken
    at ``times`` (seconds, or steps for the position alone). A weighted sum of the samples is
    then the estimate: a linear filter, whose noise gain is the norm of its row."""
    tau = np.asarray(times, dtype=np.float64)
    deg = min(degree, len(tau) - 1)
    V = np.vander(tau, deg + 1, increasing=True)  # columns 1, tau, tau^2
    P = np.linalg.pinv(V)  # (deg+1, m): coefficients from samples
    W = np.zeros((3, len(tau)))
    W[0] = P[0]
    if deg >= 1:
        W[1] = P[1]
    if deg >= 2:
        W[2] = 2.0 * P[2]
    return W
