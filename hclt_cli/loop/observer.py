"""The Tracking State Observer (TSO): HCLT's feedback channel (paper §3.2).

A 6-state Kalman filter over ``x = [cx, cy, d, vcx, vcy, vd]`` (``d`` = box diagonal)
with the constant-velocity transition and a control input for camera motion::

    x⁻ = F x̂ + B u,   F = [[I3, Δt·I3], [0, I3]],   B = [[Δt·I3], [I3]]
    P⁻ = F P Fᵀ + Q
    K  = P⁻ Hᵀ (H P⁻ Hᵀ + R)⁻¹,   x̂ = x⁻ + K (z − H x⁻),   P = (I − K H) P⁻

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

import functools
from dataclasses import dataclass

import numpy as np

from hclt_cli.geometry import Box
from hclt_cli.loop.kalman import LinearKalman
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


@functools.lru_cache(maxsize=16)
def transition(dt: float) -> tuple[np.ndarray, np.ndarray]:
    """``F`` and ``B`` for a step of ``dt`` frames (cached, read-only: the step is almost
    always 1 frame, and building them costs more than the Kalman step itself)."""
    eye = np.eye(3)
    f = np.block([[eye, dt * eye], [np.zeros((3, 3)), eye]])
    b = np.vstack([dt * eye, eye])
    f.flags.writeable = b.flags.writeable = False
    return f, b


class TrackingStateObserver:
    """Kalman filter over centre, diagonal and their velocities, in frame units."""

    def __init__(self, params: ObserverParams) -> None:
        self.params = params
        self.kf = LinearKalman(dim_x=6, dim_z=3, dim_u=3)
        self.kf.H = np.hstack([np.eye(3), np.zeros((3, 3))])
        self._v_cam = np.zeros(3)
        self.u = np.zeros(3)
        """The last control input applied (for the record)."""

    def reset(self, box: Box) -> None:
        """Start (or restart, after a recovery) at ``box`` with zero velocity."""
        d = box.diag
        self.kf.x = np.array([box.cx, box.cy, d, 0.0, 0.0, 0.0])
        pos_var = (0.1 * d) ** 2
        vel_var = (0.1 * d) ** 2
        self.kf.P = np.diag([pos_var, pos_var, pos_var, vel_var, vel_var, vel_var])
        self._v_cam = np.zeros(3)
        self.u = np.zeros(3)

    def predict(self, dt: float = 1.0, v_cam: np.ndarray | None = None) -> ObserverState:
        """Prior for the next frame, ``dt`` frames ahead, with camera-induced image
        velocity ``v_cam = [vx, vy, vs]`` (px/frame; ``None`` = no camera motion)."""
        v_cam = np.zeros(3) if v_cam is None else np.asarray(v_cam, float)
        self.u = v_cam - self._v_cam
        self._v_cam = v_cam
        f, b = transition(dt)
        self.kf.F, self.kf.B = f, b
        self.kf.Q = self._process_noise(dt)
        self.kf.predict(self.u)
        self._keep_diag_positive()
        return self.prior

    def update(self, box: Box, reliable: bool) -> ObserverState:
        """Absorb a measured box; ``reliable`` picks the RD's (smaller) measurement noise."""
        std = (self.params.meas_std_rd if reliable else self.params.meas_std_fd) * max(self.kf.x[2], 1.0)
        self.kf.update(np.array([box.cx, box.cy, box.diag]), np.eye(3) * std**2)
        self._keep_diag_positive()
        return self.posterior

    def coast(self) -> ObserverState:
        """No trustworthy measurement this frame (LOST): keep the prior as the posterior
        and let the velocity decay, so a stale velocity does not run off with it."""
        self.kf.x[3:] *= self.params.coast_velocity_decay
        return self.posterior

    def _process_noise(self, dt: float) -> np.ndarray:
        """White-acceleration ``Q`` per axis: ``σ²·[[dt⁴/4, dt³/2], [dt³/2, dt²]]``."""
        d = max(float(self.kf.x[2]), 1.0)
        sig = np.array([self.params.accel_std, self.params.accel_std, self.params.scale_accel_std]) * d
        q = np.zeros((6, 6))
        for i, s in enumerate(sig):
            var = s * s
            q[i, i] = var * dt**4 / 4
            q[i, i + 3] = q[i + 3, i] = var * dt**3 / 2
            q[i + 3, i + 3] = var * dt**2
        return q

    def _keep_diag_positive(self) -> None:
        self.kf.x[2] = max(float(self.kf.x[2]), 1.0)

    @property
    def prior(self) -> ObserverState:
        return ObserverState(*map(float, self.kf.x_prior))

    @property
    def posterior(self) -> ObserverState:
        return ObserverState(*map(float, self.kf.x))

    @property
    def predicted_center(self) -> tuple[float, float]:
        return float(self.kf.x_prior[0]), float(self.kf.x_prior[1])

    @property
    def velocity(self) -> tuple[float, float]:
        """Smoothed image velocity (px/frame) of the centre: the fan direction at a loss."""
        return float(self.kf.x[3]), float(self.kf.x[4])
