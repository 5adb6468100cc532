"""The Kalman filter the state observer runs: one constant-velocity filter per axis.

The observer's 6-state filter over ``[cx, cy, d, vcx, vcy, vd]`` has a transition, a
control matrix, a process noise and a measurement matrix that couple each position only
with its own velocity (``F = [[I, Δt·I], [0, I]]``, ``B = [[Δt·I], [I]]``, ``Q`` of a
white acceleration per axis, ``H = [I, 0]``), a diagonal measurement noise and a diagonal
start covariance. Its covariance therefore stays block-diagonal: three independent
2-state filters (position, velocity), each with a scalar measurement. Computed that way
in plain floats, a step is a few dozen multiplications instead of 6×6 matrix products,
and it involves no BLAS: OpenBLAS picks its kernels by CPU model, and the same
evaluation through them gave other boxes on another CPU (the hybrid's tracks diverge
from a last-bit difference); in Python floats the filter gives the same bits on every CPU.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(slots=True)
class AxisFilter:
    """Position ``p`` and velocity ``v`` of one axis with their covariance
    ``[[pp, pv], [pv, vv]]``."""

    p: float
    v: float
    pp: float
    pv: float
    vv: float

    def predict(self, dt: float, u: float, accel_var: float) -> None:
        """``x⁻ = F x + B u`` and ``P⁻ = F P Fᵀ + Q`` with ``F = [[1, Δt], [0, 1]]``,
        ``B = [Δt, 1]`` and the white-acceleration
        ``Q = σ²·[[Δt⁴/4, Δt³/2], [Δt³/2, Δt²]]`` (``σ² = accel_var``)."""
        self.p = self.p + dt * self.v + dt * u
        self.v = self.v + u
        pp, pv, vv = self.pp, self.pv, self.vv
        self.pp = pp + 2.0 * dt * pv + dt * dt * vv + accel_var * dt**4 / 4.0
        self.pv = pv + dt * vv + accel_var * dt**3 / 2.0
        self.vv = vv + accel_var * dt**2

    def update(self, z: float, r: float) -> None:
        """Absorb a measurement ``z`` of the position with noise variance ``r``: gain
        ``K = P Hᵀ / (H P Hᵀ + r)``, then the covariance in Joseph form
        ``(I − K H) P (I − K H)ᵀ + K r Kᵀ``, which stays symmetric and positive for any
        gain."""
        pp, pv, vv = self.pp, self.pv, self.vv
        s = pp + r
        k0, k1 = pp / s, pv / s
        y = z - self.p
        self.p = self.p + k0 * y
        self.v = self.v + k1 * y
        m = 1.0 - k0
        self.pp = m * m * pp + k0 * k0 * r
        self.pv = m * (pv - k1 * pp) + k0 * k1 * r
        self.vv = k1 * k1 * pp - 2.0 * k1 * pv + vv + k1 * k1 * r
