"""Velocity loop (Section 4.1, Fig. 6a): psi_ref = sat(C_v (V_ref - w)), |psi_ref| <= 3 deg.

w is the speed the cascade feeds in: the momentum speed v + lambda dpsi by default, the wheel
speed v with ``cascade.momentum_lever_m`` = 0 as in Fig. 6a (cores/cascade.py, docs/model.md).

C_v = K_p + K_i / s (Eq. 15's form; gains from config/design.yaml ``design.velocity``: the
delivered 0.16 + 0.1/s, or the paper's 0.0335 (s + 1)/s from ``design.paper_outer_loops``).
The integrator estimates the balancing point in real time (Fig. 6c). Discretized with a forward
Euler integrator at the control period; anti-windup by back-calculation (Astrom & Rundqwist
1989): the integrator is driven by K_i e + (psi_ref_sat - psi_ref) / T_t, so it stops winding
when the angle limit is active (tracking time T_t = ``tracking_time_s``, 0.15 s in
config/control.yaml; 0 selects the integral time K_p / K_i).
The measured speed may pass a first-order low-pass (``speed_filter_tc_s``, 0 = off). The wheel
speed carries the balance loop's fast corrections, which a proportional term would feed back
into psi_ref; on the momentum speed they cancel, but lambda dpsi carries the IMU sample's age.

The lean learnt while walking (not in the paper): during a walk the integrator learns the balance
point plus the lean that balances the walker's push on the handrail. When the walker lets go the
push is gone at once, but the integrator would take seconds to unlearn it (a 1.6 deg error at
K_i = 0.1 rad/(m/s s) is ~0.28 m of integrated speed error), and the robot rolls back towards the
walker while it does. With ``restore_balance_point_after_walk`` the integrator returns, when the
walk command ends, to the value it had when the walk began (``walk_edge``).
"""
from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np

from ._util import ParamError, as_state, check_keys, is_batch, number, sat, where

KEYS = ("psi_ref_limit_deg", "tracking_time_s", "initial_psi_ref_deg", "speed_filter_tc_s",
        "restore_balance_point_after_walk")


class VelocityLoop:
    def __init__(self, kp: float, ki: float, dt: float, psi_ref_limit_rad: float,
                 tracking_time_s: float, initial_psi_ref_rad: float = 0.0,
                 batch: int | None = None, speed_filter_tc_s: float = 0.0,
                 restore_balance_point_after_walk: bool = False):
        self.kp, self.ki, self.dt = float(kp), float(ki), float(dt)
        self.limit = float(psi_ref_limit_rad)
        self.tt = float(tracking_time_s)
        if not self.tt >= 0.5 * self.dt:  # a back-calculation gain above 2: psi_ref chatters
            raise ParamError(f"cascade.velocity.tracking_time_s={tracking_time_s!r}: must be at "
                             f"least half the sample time ({0.5 * self.dt:g} s), or 0")
        self.i0 = float(initial_psi_ref_rad)
        if abs(self.i0) > self.limit:
            raise ParamError(f"cascade.velocity.initial_psi_ref_deg={math.degrees(self.i0):g}: "
                             f"beyond psi_ref_limit_deg={math.degrees(self.limit):g}")
        self.alpha = self.dt / (speed_filter_tc_s + self.dt)  # 1 = no filter
        self.restore_after_walk = bool(restore_balance_point_after_walk)
        self.batch = batch
        self.reset()

    @classmethod
    def from_params(cls, params: Mapping[str, Any], kp: float, ki: float, dt: float,
                    batch: int | None = None) -> "VelocityLoop":
        """params: ``velocity`` section of config/control.yaml; kp, ki of Eq. (15)."""
        w = "cascade.velocity"
        check_keys(params, KEYS, where=w)
        lim = math.radians(number(params, "psi_ref_limit_deg", w, 0, 90, lo_open=True))
        tt = number(params, "tracking_time_s", w, 0)
        if tt == 0:
            tt = kp / ki if ki > 0 else 1.0
        restore = params["restore_balance_point_after_walk"]
        if not isinstance(restore, bool):
            raise ParamError(f"{w}.restore_balance_point_after_walk={restore!r}: expected true or "
                             "false")
        return cls(kp, ki, dt, lim, tt, math.radians(number(params, "initial_psi_ref_deg", w,
                                                            -90, 90)), batch,
                   number(params, "speed_filter_tc_s", w, 0), restore)

    def reset(self, batch="keep") -> None:
        if batch != "keep":
            self.batch = batch
        self.integ = as_state(self.i0, self.batch)
        self.psi_ref = self.integ
        # the balance-point estimate of a stale-encoder bridge (CascadeCore): the integrator of
        # the last sample whose psi_ref was not saturated or held. The back-calculation settles
        # the integrator beyond the limit while saturated (1.4-7 deg in a 30 N push, balance
        # point 1 deg), and a bridge that took it as the trim read the speed 0.55 m/s off in 2 s
        self.trim = self.integ
        self.v_f = None
        self.walking = False   # bool or (N,) mask: the last sample's walk command was non-zero
        self.rest_integ = self.integ  # the integrator when the current walk began
        self.unrestored = False  # bool or (N,) mask: the last walk ended without a restore

    def walk_edge(self, walking, restore=True) -> None:
        """Called every sample with whether the motion command is non-zero (bool or (N,) mask):
        remembers the integrator as a walk begins and, with restore_balance_point_after_walk,
        puts it back as the walk ends (the walker's push ends with it). ``restore`` False (the
        supervisor's stop ramp ended the walk, the walker may still push): keep what it learnt,
        and keep the rest value for the walk that follows it (after a reset with the hands
        still pushing, a walk that began with the learnt lean stored that as the balance point:
        the next let-go restored it and rolled back at 0.175 m/s instead of 0.075)."""
        if is_batch(walking) or is_batch(self.walking) or is_batch(restore) or \
                is_batch(self.unrestored):
            begin = np.logical_and(walking, np.logical_not(self.walking))
            ended = np.logical_and(self.walking, np.logical_not(walking))
            end = np.logical_and(ended, restore)
            kept = np.logical_or(self.unrestored, np.logical_and(ended, np.logical_not(restore)))
            store = np.logical_and(begin, np.logical_not(kept))
            self.unrestored = np.logical_and(kept, np.logical_not(begin))
            self.rest_integ = where(store, self.integ, self.rest_integ)
            if self.restore_after_walk:
                self.integ = where(end, self.rest_integ, self.integ)
                self.trim = where(end, self.integ, self.trim)
        else:  # one plant's flags: plain conditionals
            begin, ended = walking and not self.walking, self.walking and not walking
            end = ended and restore
            kept = self.unrestored or (ended and not restore)
            store = begin and not kept
            self.unrestored = kept and not begin
            if store:
                self.rest_integ = self.integ
            if end and self.restore_after_walk:
                self.integ = self.trim = self.rest_integ
        self.walking = walking

    def step(self, v_ref, v, hold=False):
        """V_ref, v (m/s) -> psi_ref (rad), |psi_ref| <= limit. ``hold`` (bool or (N,) mask):
        keep the last psi_ref and stop integrating (the cascade holds its outer loops while the
        balance loop is saturated or far from its reference)."""
        if self.v_f is None or self.alpha == 1.0:
            self.v_f = v
        else:
            self.v_f = self.v_f + self.alpha * (v - self.v_f)
        e = v_ref - self.v_f
        raw = self.kp * e + self.integ
        if type(raw) is float and (hold is False or type(hold) is bool):
            # one plant: plain floats, the same arithmetic as below (the offline run's hot path)
            lim = self.limit
            out = -lim if raw < -lim else (lim if raw > lim else raw)
            integ = self.integ + self.dt * (self.ki * e + (out - raw) / self.tt)
            if hold:
                out, integ = self.psi_ref, self.integ
            elif raw == out:  # inside the limit, not held: the trim follows
                self.trim = -lim if integ < -lim else (lim if integ > lim else integ)
            self.integ = integ
            self.psi_ref = out
            return out
        out = sat(raw, self.limit)
        integ = self.integ + self.dt * (self.ki * e + (out - raw) / self.tt)
        free = raw == out  # inside the limit
        if hold is not False:
            out = where(hold, self.psi_ref, out)
            integ = where(hold, self.integ, integ)
            free = np.logical_and(free, np.logical_not(hold)) if is_batch(free) or \
                is_batch(hold) else (free and not hold)
        self.integ = integ
        self.trim = where(free, sat(integ, self.limit), self.trim)
        self.psi_ref = out
        return out
