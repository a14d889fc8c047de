"""Dead-reckoned odometry from the wheel encoders and the IMU (published on /odom by cascade).

The encoders measure the wheel angles relative to the body, so the wheels' rolling angles are
theta = enc + psi; the path length of the axle centre is s = r (theta_l + theta_r) / 2 and the
forward speed v = r ((denc_l + denc_r) / 2 + dpsi) (the same kinematics as twip_sim.model
``outputs``). The planar position integrates ds along the IMU heading (midpoint rule); the
heading is the IMU yaw, unwrapped. Position and path length start at 0 at the first sample.
"""
from __future__ import annotations

import math
from typing import Any, Mapping, NamedTuple

import numpy as np

from ._util import check_keys, is_batch, number, wrap_pi

KEYS = ("wheel_radius_m", "track_width_m")


class OdomState(NamedTuple):
    s: Any         # path length travelled, m (the position P of Table 2)
    v: Any         # forward speed, m/s
    x: Any         # odom frame position, m
    y: Any
    yaw: Any       # heading, rad (unwrapped)
    yaw_rate: Any  # rad/s
    pitch: Any     # rad
    pitch_rate: Any


class Odometry:
    def __init__(self, wheel_radius_m: float, track_width_m: float, batch: int | None = None):
        self.r, self.w = float(wheel_radius_m), float(track_width_m)
        self.batch = batch
        self.reset()

    @classmethod
    def from_params(cls, params: Mapping[str, Any], batch: int | None = None) -> "Odometry":
        w = "cascade.odometry"
        check_keys(params, KEYS, where=w)
        return cls(number(params, "wheel_radius_m", w, 0, lo_open=True),
                   number(params, "track_width_m", w, 0, lo_open=True), batch)

    def reset(self, batch="keep") -> None:
        if batch != "keep":
            self.batch = batch
        self.s0 = None
        self.state = None
        self._yaw_raw = None
        self._bridge_dt = None  # the last sample was carried on without wheels: its dt

    def step(self, psi, dpsi, phi, dphi, enc_l, enc_r, denc_l, denc_r) -> OdomState:
        r = self.r
        s_abs = r * (0.5 * (enc_l + enc_r) + psi)
        v = r * (0.5 * (denc_l + denc_r) + dpsi)
        if self.state is None:
            self.s0 = s_abs
            self._yaw_raw = phi
            zero = np.zeros(self.batch) if is_batch(s_abs) else 0.0
            st = OdomState(zero, v, zero, zero, phi, dphi, psi, dpsi)
        else:
            prev = self.state
            yaw = prev.yaw + wrap_pi(phi - self._yaw_raw)
            self._yaw_raw = phi
            if self._bridge_dt is not None:  # the wheels are back: carry on from the bridge
                self.s0 = s_abs - (prev.s + 0.5 * (prev.v + v) * self._bridge_dt)
                self._bridge_dt = None
            s = s_abs - self.s0
            ds = s - prev.s
            mid = 0.5 * (prev.yaw + yaw)
            if is_batch(mid):
                c, sn = np.cos(mid), np.sin(mid)
            else:
                c, sn = math.cos(mid), math.sin(mid)
            st = OdomState(s, v, prev.x + ds * c, prev.y + ds * sn, yaw, dphi, psi, dpsi)
        self.state = st
        return st

    def step_without_wheels(self, psi, dpsi, phi, dphi, accel_per_rad, psi_trim,
                            dt, lever_m=0.0) -> OdomState:
        """A sample whose wheel angles never came (stale encoders): the speed is carried on by
        the pitch instead. The momentum speed w = v + lever_m dpsi obeys w' = accel_per_rad
        (psi - psi_trim) whatever the motors do (kappa of the linear model, psi_trim the
        balance-point estimate; docs/model.md "The momentum speed"), so w is integrated and
        v = w - lever_m dpsi (lever_m = 0: v itself, which holds only while dpsi is small);
        the path follows v. Only a bridge for the controlled stop: the error grows with time.
        When the wheels are back, s carries on from the bridged estimate (``step`` re-bases
        s0), it does not jump to what the encoders say: after a long gap their turn count may
        have aliased (a wheel that turned more than half a turn), and the hold point lives in
        the bridged coordinates (a jump of s would move the robot by the estimate's error,
        during a protective stop). Until 2026-12-14 s0 was shifted by each bridged ds, which
        counted the bridged distance twice once the wheels were back."""
        prev = self.state
        if prev is None:
            raise ValueError("odometry: no wheel sample yet to carry on from")
        w = prev.v + lever_m * prev.pitch_rate + dt * accel_per_rad * (psi - psi_trim)
        v = w - lever_m * dpsi
        ds = 0.5 * (prev.v + v) * dt
        yaw = prev.yaw + wrap_pi(phi - self._yaw_raw)
        self._yaw_raw = phi
        mid = 0.5 * (prev.yaw + yaw)
        c, sn = (np.cos(mid), np.sin(mid)) if is_batch(mid) else (math.cos(mid), math.sin(mid))
        s = prev.s + ds
        self._bridge_dt = dt
        st = OdomState(s, v, prev.x + ds * c, prev.y + ds * sn, yaw, dphi, psi, dpsi)
        self.state = st
        return st
