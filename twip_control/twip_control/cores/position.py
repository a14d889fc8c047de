"""Position loop (Section 4.2, Fig. 8a): V_ref = sat(v_ff + C_p (p_ref - p + e_p)).

C_p (Eq. 19's form; config/design.yaml ``design.position.kp``: the delivered 0.5, the paper's
0.09 in ``design.paper_outer_loops``), |V_ref| <= 0.3 m/s (Section 4.2).

The motion command (``IntentSample``) moves the hold point: p_ref integrates the commanded speed
v_ff, and v_ff is fed forward, so a walker's speed command is tracked without the large position
lag a pure P loop would need (0.4 m/s through C_p = 0.09 would need 4.4 m of error), and when the
command stops the robot holds where it can stop (below). e_p is an extra position offset (m)
added to the error (0 in walk-assist and go-to; kept for callers that command a position step).

Walk mode: while v_ff != 0 the speed limit is ``walk_speed_limit_mps`` forwards (default 0.5 m/s,
a documented deviation: the paper's 0.3 m/s limit would cap its own 0.4 m/s walking speed) and
``walk_backward_limit_mps`` backwards (config/control.yaml: 0.2 m/s, the handrail intent's limit for pulling:
the robot then comes towards the walker, and catching up with a hold point that trails it must not
make it come faster than the walker may pull it), and the hold point may lead or trail the robot by at most ``max_walk_error_m`` (anti-windup of p_ref when
the robot cannot follow). With v_ff == 0 (holding, or the user let go) the paper's limit applies.

Stopping after a walk (not in the paper): when the command returns to 0 the robot is still moving,
and it can brake only as hard as the lean limit lets it: w' = kappa (psi - b) (docs/model.md),
kappa = 5.03 m/s^2 per rad, with psi_ref >= -3 deg and a balance point b of 0-1 deg gives
0.26-0.35 m/s^2. A hold point left where the command stopped would lie behind the robot once it
has coasted past it, and pull it back towards the walker. So until the robot has stopped (its
speed in the walk's direction at most ``STOPPED_MPS``), the hold point moves ahead to the
predicted stopping point p + w |w| / (2 ``stop_decel_mps2``) whenever that lies further along,
never back (0 = off: the hold point stays where the command left it). ``follow_stop`` False
ends it at once (the cascade passes it during the supervisor's stop ramp on the pitch-carried
speed of stale encoders, an estimate that drifts).
"""
from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from ._util import check_keys, is_batch, number, sat, where

KEYS = ("speed_limit_mps", "walk_speed_limit_mps", "walk_backward_limit_mps", "max_walk_error_m",
        "stop_decel_mps2")
STOPPED_MPS = 0.02  # the stop after a walk is over below this speed in the walk's direction


class PositionLoop:
    def __init__(self, kp: float, dt: float, speed_limit_mps: float = 0.3,
                 walk_speed_limit_mps: float = 0.5, max_walk_error_m: float = 0.1,
                 batch: int | None = None, stop_decel_mps2: float = 0.0,
                 walk_backward_limit_mps: float | None = None):
        self.kp, self.dt = float(kp), float(dt)
        self.v_lim, self.v_walk = float(speed_limit_mps), float(walk_speed_limit_mps)
        # None: the forward limit (symmetric)
        self.v_walk_back = self.v_walk if walk_backward_limit_mps is None \
            else float(walk_backward_limit_mps)
        self.e_max = float(max_walk_error_m)
        self.stop_decel = float(stop_decel_mps2)
        self.batch = batch
        self.reset()

    @classmethod
    def from_params(cls, params: Mapping[str, Any], kp: float, dt: float,
                    batch: int | None = None) -> "PositionLoop":
        w = "cascade.position"
        check_keys(params, KEYS, where=w)
        return cls(kp, dt, number(params, "speed_limit_mps", w, 0, lo_open=True),
                   number(params, "walk_speed_limit_mps", w, 0, lo_open=True),
                   number(params, "max_walk_error_m", w, 0, lo_open=True), batch,
                   number(params, "stop_decel_mps2", w, 0, 100),
                   number(params, "walk_backward_limit_mps", w, 0, lo_open=True))

    def reset(self, batch="keep") -> None:
        if batch != "keep":
            self.batch = batch
        self.p_ref = None  # the first sample's position becomes the hold point
        self.stop_dir = 0.0  # +-1 while stopping after a walk in that direction, else 0

    def step(self, p, v_ff=0.0, e_p=0.0, v=0.0, follow_stop=True):
        """p (m, odometry path length), v_ff (m/s), e_p (m), v (m/s: the speed the velocity loop
        regulates, for the stop after a walk), follow_stop (bool or (N,) mask) -> V_ref (m/s)."""
        if self.p_ref is None:
            self.p_ref = p * 1.0 if is_batch(p) else float(p)
        a2 = 2.0 * self.stop_decel
        if not (is_batch(p) or is_batch(v_ff) or is_batch(v) or is_batch(follow_stop)):
            p_ref = self.p_ref + v_ff * self.dt  # one plant: plain floats
            lim = self.v_lim
            low = -lim
            if v_ff != 0.0:
                lim, low = self.v_walk, -self.v_walk_back
                lo, hi = p - self.e_max, p + self.e_max
                p_ref = lo if p_ref < lo else (hi if p_ref > hi else p_ref)
                self.stop_dir = (1.0 if v_ff > 0.0 else -1.0) if a2 > 0.0 else 0.0
            elif self.stop_dir != 0.0:
                d = self.stop_dir
                if follow_stop and d * v > STOPPED_MPS:
                    stop = p + v * abs(v) / a2
                    if d * (stop - p_ref) > 0.0:
                        p_ref = stop
                else:
                    self.stop_dir = 0.0
            self.p_ref = p_ref
            u = v_ff + self.kp * (p_ref - p + e_p)
            return low if u < low else (lim if u > lim else u)
        walking = np.asarray(v_ff) != 0.0
        p_ref = self.p_ref + v_ff * self.dt
        lo, hi = p - self.e_max, p + self.e_max
        clamped = where(p_ref < lo, lo, where(p_ref > hi, hi, p_ref))
        p_ref = where(walking, clamped, p_ref)
        if a2 > 0.0:
            d = np.where(walking, np.sign(v_ff), self.stop_dir)
            going = np.logical_and(follow_stop, d * v > STOPPED_MPS)
            d = np.where(np.logical_or(walking, going), d, 0.0)
            stop = p + v * np.abs(v) / a2
            p_ref = np.where(np.logical_and(~walking, d * (stop - p_ref) > 0.0), stop, p_ref)
            self.stop_dir = d
        self.p_ref = p_ref
        lim = where(walking, self.v_walk, self.v_lim)
        low = where(walking, -self.v_walk_back, -self.v_lim)
        return sat(v_ff + self.kp * (p_ref - p + e_p), lim, low)
