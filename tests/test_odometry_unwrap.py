"""Odometry (cores/odometry.py): the heading is the IMU yaw unwrapped across +-pi, and x, y follow
it. Driven round a circle with the wrapped yaw an IMU reports, checked against the analytic
circle."""
import math

import numpy as np
import pytest

from twip_control.cores.odometry import Odometry

R_WHEEL, TRACK, DT = 0.1524, 0.569, 0.025


def wrapped(a):
    """The yaw an IMU reports: within (-pi, pi] (atan2, not the code's wrap_pi)."""
    return math.atan2(math.sin(a), math.cos(a))


def circle(phi0, omega, speed, n, psi=0.01):
    """Samples of a drive at ``speed`` (m/s) turning at ``omega`` (rad/s) from heading phi0:
    (true yaw, IMU args of Odometry.step) per sample k (t = k DT); the wheels roll
    s -+ (W/2)(phi - phi0) for a constant pitch psi (encoders read relative to the body)."""
    out = []
    for k in range(n):
        phi = phi0 + omega * k * DT
        s = speed * k * DT
        turn = 0.5 * TRACK * (phi - phi0)
        enc_l, enc_r = (s - turn) / R_WHEEL - psi, (s + turn) / R_WHEEL - psi
        rate_l = (speed - 0.5 * TRACK * omega) / R_WHEEL
        rate_r = (speed + 0.5 * TRACK * omega) / R_WHEEL
        out.append((phi, (psi, 0.0, wrapped(phi), omega, enc_l, enc_r, rate_l, rate_r)))
    return out


def analytic_xy(phi0, omega, speed, phi):
    """The circle from the origin at heading phi0: radius R = speed / omega. Odometry steps
    ds = R d along the mid heading, the exact chord is 2 R sin(d/2) along it (d = omega DT):
    the odometry path is the circle scaled by f = (d/2) / sin(d/2) about the start."""
    R = speed / omega
    d = omega * DT
    f = (d / 2) / math.sin(d / 2)
    return (f * R * (math.sin(phi) - math.sin(phi0)), -f * R * (math.cos(phi) - math.cos(phi0)))


@pytest.mark.parametrize("phi0,omega", [(math.pi - 0.3, 1.0), (-math.pi + 0.3, -1.0),
                                        (0.0, 1.5)])
def test_yaw_is_unwrapped_and_xy_stay_on_the_circle(phi0, omega):
    speed = 0.3
    n = int(2.2 * 2 * math.pi / abs(omega) / DT)  # two turns and more: crosses +-pi 2-3 times
    od = Odometry(R_WHEEL, TRACK)
    crossings = 0
    prev_imu = None
    for k, (phi, args) in enumerate(circle(phi0, omega, speed, n)):
        st = od.step(*args)
        if prev_imu is not None and abs(args[2] - prev_imu) > math.pi:
            crossings += 1
        prev_imu = args[2]
        assert st.yaw == pytest.approx(phi, abs=1e-9), k  # continuous, no 2 pi jump
        assert st.s == pytest.approx(speed * k * DT, abs=1e-12), k
        x, y = analytic_xy(phi0, omega, speed, phi)
        assert (st.x, st.y) == (pytest.approx(x, abs=1e-9), pytest.approx(y, abs=1e-9)), k
    assert crossings >= (2 if phi0 else 1)
    # two full turns bring the robot back to the start (within the midpoint rule's f ~ 1)
    assert math.hypot(st.x, st.y) <= 2 * speed / abs(omega) + 1e-9


def test_batch_unwraps_each_plant():
    speed, n = 0.3, 600
    runs = [circle(math.pi - 0.3, 1.0, speed, n), circle(-math.pi + 0.3, -1.0, speed, n)]
    od = Odometry(R_WHEEL, TRACK, batch=2)
    for k in range(n):
        args = [np.array([r[k][1][j] for r in runs]) for j in range(8)]
        st = od.step(*args)
        phis = [r[k][0] for r in runs]
        assert st.yaw == pytest.approx(phis, abs=1e-9)
        want = [analytic_xy(p0, w, speed, p) for (p0, w), p in
                zip(((math.pi - 0.3, 1.0), (-math.pi + 0.3, -1.0)), phis)]
        assert st.x == pytest.approx([w[0] for w in want], abs=1e-9)
        assert st.y == pytest.approx([w[1] for w in want], abs=1e-9)


def test_the_wheel_less_bridge_unwraps_the_yaw_too():
    # stale encoders (step_without_wheels): the same circle at the carried-on speed (no pitch
    # error, no lever: v stays), across +pi, then the wheels again
    phi0, omega, speed = math.pi - 0.2, 1.0, 0.3
    samples = circle(phi0, omega, speed, 60)
    od = Odometry(R_WHEEL, TRACK)
    for k, (phi, args) in enumerate(samples):
        if 4 <= k < 24:  # phi crosses pi at k = 8 (0.2 s)
            psi, dpsi, imu_yaw, dphi = args[:4]
            st = od.step_without_wheels(psi, dpsi, imu_yaw, dphi, 5.03, psi, DT)
            assert st.v == pytest.approx(speed, abs=1e-12)
        else:
            st = od.step(*args)
        assert st.yaw == pytest.approx(phi, abs=1e-9), k
        if k < 24:  # bridged exactly (the carried speed is the true one)
            x, y = analytic_xy(phi0, omega, speed, phi)
            assert (st.x, st.y) == (pytest.approx(x, abs=1e-9), pytest.approx(y, abs=1e-9)), k
            assert st.s == pytest.approx(speed * k * DT, abs=1e-12), k


def test_the_path_length_carries_on_from_the_bridge_when_the_wheels_are_back():
    """After a stale-encoder bridge s continues from the bridged estimate, whatever the
    encoders' absolute count says (it may have aliased by a turn over a long gap; the hold
    point lives in the bridged coordinates), and grows by what the wheels measure from then."""
    phi0, omega, speed = 0.0, 0.5, 0.3
    samples = circle(phi0, omega, speed, 40)
    for trim, alias in ((0.0, 0.0), (0.02, 0.0), (0.0, 2 * math.pi)):  # exact, drifting, aliased
        od = Odometry(R_WHEEL, TRACK)
        s = []
        for k, (phi, args) in enumerate(samples):
            if 10 <= k < 20:
                psi, dpsi, imu_yaw, dphi = args[:4]
                st = od.step_without_wheels(psi, dpsi, imu_yaw, dphi, 5.03, psi - trim, DT)
            else:
                a = list(args)
                if k >= 20:
                    a[4] += alias  # the left wheel's turn count aliased during the gap
                st = od.step(*a)
            s.append(st.s)
        v_end = od.state.v  # the wheels' speed again: the true one
        assert v_end == pytest.approx(speed, abs=1e-9)
        bridged = s[19]
        if trim == 0.0:  # carried on at the true speed: the bridge is exact
            assert bridged == pytest.approx(speed * 19 * DT, abs=1e-12)
        else:
            assert abs(bridged - speed * 19 * DT) > 1e-3  # a drifting estimate ...
        ds = np.diff(s[19:])  # ... which s carries on from, with the wheels' increments
        assert ds[1:] == pytest.approx([speed * DT] * (len(ds) - 1), abs=1e-12)
        assert 0.0 < ds[0] < 2 * speed * DT  # no jump when the wheels come back
