"""The Tracking State Observer (TSO): HCLT's feedback channel (paper §3.2).

A 6-state Kalman filter over ``x = [cx, cy, d, vcx, vcy, vd]`` (``d`` = box diagonal)
with the constant-velocity transition and a control input for camera motion::

    x⁻ = F x̂ + B u,   F = [[I3, Δt·I3], [0, I3]],   B = [[Δt·I3], [I3]]
    P⁻ = F P Fᵀ + Q
    K  = P⁻ Hᵀ (H P⁻ Hᵀ + R)⁻¹,   x̂ = x⁻ + K (z − H x⁻),   P = (I − K H) P⁻ (I − K H)ᵀ + K R Kᵀ

with ``z = [cx, cy, d]`` and ``H = [I3, 0]``. The predicted centre is the next search
centre; while the target is LOST the filter coasts (predict only, no update) instead of
absorbing wrong measurements.

The control input, made consistent: the paper adds ``u`` to both the position (``Δt·u``)
and the velocity (``u``) rows, and calls ``u`` the camera-induced image velocity. Adding
a velocity to a velocity state every frame would count a steady pan again and again, so
here ``u_k = v_cam(k) − v_cam(k−1)`` — the *change* of the camera-induced image velocity
since the previous step — and the velocity states hold the target's whole image
velocity. With that, the paper's ``F`` and ``B`` stand as written: when a pan starts, the
prediction jumps with it and the velocity takes it on; while the pan is steady, ``u = 0``.
Signs are image-plane motion of the scene (a background moving right is ``+x``, a
background growing is ``+s``); the paper writes the same thing as camera motion with the
opposite sign on both ``u`` and ``B``. On datasets ``v_cam = 0``, so ``u = 0`` and the
filter is the standard constant-velocity model.

Noise (the paper gives none): ``Q`` from a white-acceleration model with standard
deviations relative to the target diagonal, ``R`` likewise, with the FD trusted less than
the RD (:class:`hclt_cli.params.ObserverParams`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hclt_cli.geometry import Box
from hclt_cli.loop.kalman import AxisFilter
from hclt_cli.params import ObserverParams


@dataclass(frozen=True, slots=True)
class ObserverState:
    """Filter state for the per-frame record: centre, diagonal and their rates."""

    cx: float
    cy: float
    d: float
    vcx: float
    vcy: float
    vd: float


class TrackingStateObserver:
    """Kalman filter over centre, diagonal and their velocities, in frame units: one
    :class:`~hclt_cli.loop.kalman.AxisFilter` each for ``cx``, ``cy`` and ``d``, which is
    the 6-state filter above exactly (its covariance stays block-diagonal)."""

    def __init__(self, params: ObserverParams) -> None:
        self.params = params
        self.axes = (AxisFilter(0.0, 0.0, 1.0, 0.0, 1.0), AxisFilter(0.0, 0.0, 1.0, 0.0, 1.0),
                     AxisFilter(1.0, 0.0, 1.0, 0.0, 1.0))
        """``cx``, ``cy``, ``d``."""
        self._prior = ObserverState(0.0, 0.0, 1.0, 0.0, 0.0, 0.0)
        self._v_cam = (0.0, 0.0, 0.0)
        self.u = (0.0, 0.0, 0.0)
        """The last control input applied (for the record)."""

    def reset(self, box: Box) -> None:
        """Start (or restart, after a recovery) at ``box`` with zero velocity."""
        d = box.diag
        var = (0.1 * d) ** 2
        self.axes = (AxisFilter(box.cx, 0.0, var, 0.0, var), AxisFilter(box.cy, 0.0, var, 0.0, var),
                     AxisFilter(d, 0.0, var, 0.0, var))
        self._prior = self.posterior
        self._v_cam = (0.0, 0.0, 0.0)
        self.u = (0.0, 0.0, 0.0)

    def predict(self, dt: float = 1.0, v_cam: np.ndarray | None = None) -> ObserverState:
        """Prior for the next frame, ``dt`` frames ahead, with camera-induced image
        velocity ``v_cam = [vx, vy, vs]`` (px/frame; ``None`` = no camera motion)."""
        cam = (0.0, 0.0, 0.0) if v_cam is None else (float(v_cam[0]), float(v_cam[1]), float(v_cam[2]))
        self.u = (cam[0] - self._v_cam[0], cam[1] - self._v_cam[1], cam[2] - self._v_cam[2])
        self._v_cam = cam
        for axis, u, var in zip(self.axes, self.u, self._accel_variances(), strict=True):
            axis.predict(dt, u, var)
        self._keep_diag_positive()
        self._prior = self.posterior
        return self._prior

    def update(self, box: Box, reliable: bool) -> ObserverState:
        """Absorb a measured box; ``reliable`` picks the RD's (smaller) measurement noise."""
        std = (self.params.meas_std_rd if reliable else self.params.meas_std_fd) * max(self.axes[2].p, 1.0)
        r = std * std
        for axis, z in zip(self.axes, (box.cx, box.cy, box.diag), strict=True):
            axis.update(z, r)
        self._keep_diag_positive()
        return self.posterior

    def coast(self) -> ObserverState:
        """No trustworthy measurement this frame (LOST): keep the prior as the posterior
        and let the velocity decay, so a stale velocity does not run off with it."""
        for axis in self.axes:
            axis.v *= self.params.coast_velocity_decay
        return self.posterior

    def _accel_variances(self) -> tuple[float, float, float]:
        """``σ²`` of the white acceleration per axis, relative to the diagonal."""
        d = max(self.axes[2].p, 1.0)
        a, s = self.params.accel_std * d, self.params.scale_accel_std * d
        return a * a, a * a, s * s

    def _keep_diag_positive(self) -> None:
        self.axes[2].p = max(self.axes[2].p, 1.0)

    @property
    def prior(self) -> ObserverState:
        """The state after the last :meth:`predict` (the prediction the search starts from)."""
        return self._prior

    @property
    def posterior(self) -> ObserverState:
        x, y, d = self.axes
        return ObserverState(x.p, y.p, d.p, x.v, y.v, d.v)

    @property
    def velocity(self) -> tuple[float, float]:
        """Smoothed image velocity (px/frame) of the centre: the fan direction at a loss."""
        return self.axes[0].v, self.axes[1].v
