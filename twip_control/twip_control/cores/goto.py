"""Go-to-target (Section 5, Fig. 12): a goal point -> heading and forward-speed commands.

The planner is a reference generator for the position and steering loops: it commands a yaw
rate proportional to the heading error toward the goal (the bearing while farther than
``arrive_radius_m``, then the goal's own heading) and, once the heading error is below
``heading_gate_deg``, a forward speed proportional to the distance ahead along the current
heading. The cascade integrates the speed into its hold point and the steering loop integrates the
yaw rate into its heading reference, so the robot settles exactly where the commands vanish: on
the goal (in odometry) with the goal heading. Commands are saturated at ``max_speed_mps`` (the
paper's |V_ref| <= 0.3 m/s, Section 4.2) and ``max_turn_rate_dps``, and slew-limited by
``max_accel_mps2`` and ``max_turn_accel_dps2``. The yaw-rate limit (default heading_gain x
max_turn_rate_dps: the proportional law's own largest yaw acceleration) removes the steps only:
a new goal, the switch from the bearing to the goal heading, a reset, each of which stepped the
command from 0 to 60 deg/s in one sample.
"""
from __future__ import annotations

import math
from typing import Any, Mapping, NamedTuple

from ._util import check_keys, number, sat, wrap_pi

KEYS = ("distance_gain", "heading_gain", "max_speed_mps", "max_accel_mps2",
        "max_turn_rate_dps", "arrive_radius_m", "heading_gate_deg", "max_turn_accel_dps2")


class GotoCommand(NamedTuple):
    v: float         # forward speed command, m/s
    yaw_rate: float  # yaw-rate command, rad/s
    distance: float  # distance to the goal, m
    heading_error: float  # rad


class GotoPlanner:
    def __init__(self, distance_gain, heading_gain, max_speed_mps, max_accel_mps2,
                 max_turn_rate_dps, arrive_radius_m, heading_gate_deg, max_turn_accel_dps2,
                 dt):
        self.kd, self.kh = float(distance_gain), float(heading_gain)
        self.v_max = float(max_speed_mps)
        self.dv = float(max_accel_mps2) * dt
        self.r_max = math.radians(max_turn_rate_dps)
        self.r_arrive = float(arrive_radius_m)
        self.gate = math.radians(heading_gate_deg)
        self.dr = math.radians(max_turn_accel_dps2) * dt
        self.reset()

    @classmethod
    def from_params(cls, params: Mapping[str, Any], dt: float) -> "GotoPlanner":
        w = "handrail_intent.intent.goto"
        check_keys(params, KEYS, where=w)
        return cls(*(number(params, k, w, 0, lo_open=True) for k in KEYS), dt=dt)

    def reset(self) -> None:
        self.v = 0.0
        self.r = 0.0  # the slew-limited commands of the last sample
        self.arrived = False

    def step(self, x, y, yaw, gx, gy, gyaw) -> GotoCommand:
        """Odometry pose + goal -> commands. Within ``arrive_radius_m`` (or once past the goal
        within 3 radii) the planner latches "arrived" (until the goal is farther than 3 radii): it then holds the goal heading and
        regulates only the signed distance along it, so passing the goal never turns it round."""
        dx, dy = gx - x, gy - y
        dist = math.hypot(dx, dy)
        along = dx * math.cos(yaw) + dy * math.sin(yaw)
        if dist < self.r_arrive or (along < 0.0 and dist < 3.0 * self.r_arrive):
            self.arrived = True  # close, or just passed it: back up along the goal heading
        elif dist > 3.0 * self.r_arrive:
            self.arrived = False
        target = gyaw if self.arrived else math.atan2(dy, dx)
        e_h = wrap_pi(target - yaw)
        v_des = sat(self.kd * along, self.v_max) if abs(e_h) < self.gate else 0.0
        # acceleration limit: the balance/velocity loops follow a smooth speed profile
        self.v = self.v + sat(v_des - self.v, self.dv)
        self.r = self.r + sat(sat(self.kh * e_h, self.r_max) - self.r, self.dr)
        return GotoCommand(self.v, self.r, dist, e_h)
