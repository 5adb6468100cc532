"""The Tracking State Observer against hand-computed Kalman steps, and its three
per-axis filters against the 6-state matrix filter they stand for."""

import numpy as np
import pytest

from hclt_cli.geometry import Box
from hclt_cli.loop.observer import TrackingStateObserver
from hclt_cli.params import ObserverParams


def _set_velocity(obs: TrackingStateObserver, *v: float) -> None:
    for axis, value in zip(obs.axes, v, strict=False):  # v may set only the first axes
        axis.v = value


def test_predict_with_control_input_by_hand():
    obs = TrackingStateObserver(ObserverParams())
    obs.reset(Box(0, 0, 30, 40))  # centre (15, 20), d = 50
    _set_velocity(obs, 1.0, -2.0, 0.5)
    # a pan starts: camera-induced image velocity (3, 0, 1) after none before
    prior = obs.predict(dt=1.0, v_cam=np.array([3.0, 0.0, 1.0]))
    # x⁻ = F x + B u with u = (3, 0, 1): position += v + u, velocity += u
    assert (prior.cx, prior.cy, prior.d) == pytest.approx((15 + 1 + 3, 20 - 2 + 0, 50 + 0.5 + 1))
    assert (prior.vcx, prior.vcy, prior.vd) == pytest.approx((1 + 3, -2, 0.5 + 1))
    # the pan holds: u = 0, the velocity already carries it
    prior2 = obs.predict(dt=1.0, v_cam=np.array([3.0, 0.0, 1.0]))
    assert obs.u == (0.0, 0.0, 0.0)
    assert prior2.cx == pytest.approx(prior.cx + 4.0)


def test_predict_dt_two_frames():
    obs = TrackingStateObserver(ObserverParams())
    obs.reset(Box(10, 10, 20, 20))
    _set_velocity(obs, 2.0, 1.0)
    prior = obs.predict(dt=2.0)
    assert (prior.cx, prior.cy) == pytest.approx((20 + 4, 20 + 2))


def test_process_noise_is_white_acceleration():
    obs = TrackingStateObserver(ObserverParams(accel_std=0.1, scale_accel_std=0.0))
    obs.reset(Box(0, 0, 30, 40))  # d = 50 → σ = 5 px/frame², start variances (0.1·d)² = 25
    obs.predict(dt=1.0)
    x, _, d = obs.axes
    # F P Fᵀ = [[25 + 25, 25], [25, 25]], plus Q = 25·[[1/4, 1/2], [1/2, 1]]
    assert (x.pp, x.pv, x.vv) == pytest.approx((50 + 25 / 4, 25 + 25 / 2, 25 + 25))
    assert (d.pp, d.pv, d.vv) == pytest.approx((50, 25, 25))  # no scale acceleration


def _matrix_filter_step(x, p, kind, dt, u, z, params):
    """The observer's step as the 6-state matrix equations (the reference)."""
    eye, zero = np.eye(3), np.zeros((3, 3))
    if kind == "predict":
        f = np.block([[eye, dt * eye], [zero, eye]])
        b = np.vstack([dt * eye, eye])
        d = max(x[2], 1.0)
        q = np.zeros((6, 6))
        for i, sigma in enumerate(np.array([params.accel_std, params.accel_std, params.scale_accel_std]) * d):
            q[i, i], q[i, i + 3] = sigma**2 * dt**4 / 4, sigma**2 * dt**3 / 2
            q[i + 3, i], q[i + 3, i + 3] = sigma**2 * dt**3 / 2, sigma**2 * dt**2
        x, p = f @ x + b @ u, f @ p @ f.T + q
    elif kind == "update":
        h = np.hstack([eye, zero])
        r = eye * (params.meas_std_rd * max(x[2], 1.0)) ** 2
        k = p @ h.T @ np.linalg.inv(h @ p @ h.T + r)
        x = x + k @ (z - h @ x)
        i_kh = np.eye(6) - k @ h
        p = i_kh @ p @ i_kh.T + k @ r @ k.T
    else:
        x = x.copy()
        x[3:] *= params.coast_velocity_decay
    x[2] = max(x[2], 1.0)
    return x, p


def test_the_three_axis_filters_are_the_six_state_filter():
    """The covariance stays block-diagonal (diagonal start, per-axis F, B and Q, H = [I, 0],
    diagonal R), so three 2-state filters give the 6-state filter's numbers."""
    params = ObserverParams()
    rng = np.random.default_rng(7)
    obs = TrackingStateObserver(params)
    box = Box(100, 80, 40, 30)
    obs.reset(box)
    x = np.array([box.cx, box.cy, box.diag, 0.0, 0.0, 0.0])
    p = np.diag([(0.1 * box.diag) ** 2] * 6)
    v_cam, last_cam = np.zeros(3), np.zeros(3)
    for step in range(300):
        kind = "predict" if step % 2 == 0 else ("coast" if rng.random() < 0.2 else "update")
        dt = float(rng.choice([1.0, 1.0, 2.0, 3.0]))
        if kind == "predict":
            v_cam = rng.normal(0, 2, 3) if rng.random() < 0.5 else v_cam
            x, p = _matrix_filter_step(x, p, kind, dt, v_cam - last_cam, None, params)
            last_cam = v_cam
            obs.predict(dt, v_cam)
        elif kind == "update":
            measured = Box.from_center(x[0] + rng.normal(0, 5), x[1] + rng.normal(0, 5), 40, 30)
            z = np.array([measured.cx, measured.cy, measured.diag])
            x, p = _matrix_filter_step(x, p, kind, dt, None, z, params)
            obs.update(measured, reliable=True)
        else:
            x, p = _matrix_filter_step(x, p, kind, dt, None, None, params)
            obs.coast()
        post = obs.posterior
        assert [post.cx, post.cy, post.d, post.vcx, post.vcy, post.vd] == pytest.approx(list(x), rel=1e-9, abs=1e-9)
        for i, axis in enumerate(obs.axes):
            assert (axis.pp, axis.pv, axis.vv) == pytest.approx((p[i, i], p[i, i + 3], p[i + 3, i + 3]), rel=1e-9)
        off_block = p.copy()
        for i in range(3):
            off_block[i, i] = off_block[i, i + 3] = off_block[i + 3, i] = off_block[i + 3, i + 3] = 0.0
        assert np.abs(off_block).max() <= 1e-9 * np.abs(p).max()


def test_update_moves_towards_measurement_and_rd_weighs_more():
    results = {}
    for reliable in (True, False):
        obs = TrackingStateObserver(ObserverParams())
        obs.reset(Box(0, 0, 30, 40))
        obs.predict()
        post = obs.update(Box(10, 0, 30, 40), reliable=reliable)  # measured cx = 25
        assert 15 < post.cx < 25
        results[reliable] = post.cx
    assert results[True] > results[False]


def test_coast_keeps_prior_and_decays_velocity():
    obs = TrackingStateObserver(ObserverParams(coast_velocity_decay=0.5))
    obs.reset(Box(0, 0, 30, 40))
    _set_velocity(obs, 4.0)
    prior = obs.predict()
    post = obs.coast()
    assert post.cx == pytest.approx(prior.cx)
    assert post.vcx == pytest.approx(2.0)
