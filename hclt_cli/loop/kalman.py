"""The linear Kalman filter the state observer runs: predict with a control input, update
in Joseph form, nothing else.

These are filterpy's ``KalmanFilter.predict``/``update`` equations, computed with the same
``numpy.dot`` products in the same order, so a track is the same to the last bit as with
filterpy. filterpy itself is not used: importing ``filterpy.kalman`` imports
``scipy.stats``, which took over a second of every hclt process's start-up (each command,
each evaluation worker), and its general-purpose bookkeeping (likelihoods, copies of
every intermediate) cost more per step than the six-state arithmetic.
"""

from __future__ import annotations

import numpy as np


class LinearKalman:
    """State ``x`` (1-D) and covariance ``P``, with the transition ``F``, control matrix
    ``B``, process noise ``Q`` and measurement matrix ``H`` set by the caller."""

    def __init__(self, dim_x: int, dim_z: int, dim_u: int) -> None:
        self.x = np.zeros(dim_x)
        self.P = np.eye(dim_x)
        self.F = np.eye(dim_x)
        self.B = np.zeros((dim_x, dim_u))
        self.Q = np.eye(dim_x)
        self.H = np.zeros((dim_z, dim_x))
        self.x_prior = self.x.copy()
        """The state after the last :meth:`predict` (the prediction the search starts from)."""
        self._identity = np.eye(dim_x)

    def predict(self, u: np.ndarray) -> None:
        """``x⁻ = F x + B u``, ``P⁻ = F P Fᵀ + Q``."""
        self.x = np.dot(self.F, self.x) + np.dot(self.B, u)
        self.P = np.dot(np.dot(self.F, self.P), self.F.T) + self.Q
        self.x_prior = self.x.copy()

    def update(self, z: np.ndarray, r: np.ndarray) -> None:
        """Absorb measurement ``z`` with noise covariance ``r``:
        ``K = P Hᵀ (H P Hᵀ + R)⁻¹``, ``x += K (z − H x)``,
        ``P = (I − K H) P (I − K H)ᵀ + K R Kᵀ`` (Joseph form, which stays symmetric and
        positive for any gain)."""
        h = self.H
        y = z - np.dot(h, self.x)
        pht = np.dot(self.P, h.T)
        s = np.dot(h, pht) + r
        k = np.dot(pht, np.linalg.inv(s))
        self.x = self.x + np.dot(k, y)
        i_kh = self._identity - np.dot(k, h)
        self.P = np.dot(np.dot(i_kh, self.P), i_kh.T) + np.dot(np.dot(k, r), k.T)
