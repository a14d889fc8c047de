"""Go-to-target (Section 5, Fig. 12): a goal pose -> heading and forward-speed commands.

The planner is a reference generator for the position and steering loops: it commands a yaw
rate proportional to a heading error and, once that error is below ``heading_gate_deg``, a
forward speed proportional to the distance to the goal along the current heading. The cascade
integrates the speed into its hold point and the steering loop integrates the yaw rate into its
heading reference, so the robot settles where the commands vanish. Commands are saturated at
``max_speed_mps`` (the paper's |V_ref| <= 0.3 m/s, Section 4.2) and ``max_turn_rate_dps``, and
slew-limited by ``max_accel_mps2`` and ``max_turn_accel_dps2`` (the yaw-rate limit, default
heading_gain x max_turn_rate_dps, the proportional law's own largest yaw acceleration, removes
the steps only: the switch between phases, each of which stepped the command from 0 to 60 deg/s
in one sample; a new goal continues from the command being followed, IntentCore.set_goal).

Three phases, because a two-wheeled robot cannot move sideways:

- ``approach`` (farther than ``arrive_radius_m``): turn to the bearing of the goal, drive to it.
- ``near`` (within it): the same pursuit of the goal point, forwards or backwards, whichever
  faces it with less turning, so passing the goal backs up instead of turning round. Within
  ``hold_radius_m`` the bearing no longer means anything: the heading is held (until the robot
  is twice that far again) and only the distance along it is regulated.
- ``align`` (after the robot has stayed within ``hold_radius_m``, or abeam of the goal with the
  heading held, for 1 s: the robot lags its
  commands, and one that turned as it first came that close coasted on and ended 31 mm
  sideways): turn on the spot to the goal's heading, still regulating the distance along it.

The heading the robot ends with is the goal's own, whatever the direction it came from. Before
2026-12-22 the planner held the goal heading from 0.2 m on and regulated only the distance
along it, so a sideways offset stayed: a goal at (1, 0) with heading 90 deg ended 108 mm off.
It counts as reached (``reached``) once it has stayed in ``align`` within twice
``hold_radius_m`` and 0.2 deg of the goal heading for 2 s; IntentCore then ends go-to mode. Pushed
farther than 3 radii away before that, it starts over with the approach.
"""
from __future__ import annotations

import math
from typing import Any, Mapping, NamedTuple

from ._util import check_keys, number, sat, wrap_pi

KEYS = ("distance_gain", "heading_gain", "max_speed_mps", "max_accel_mps2",
        "max_turn_rate_dps", "arrive_radius_m", "heading_gate_deg", "max_turn_accel_dps2",
        "hold_radius_m")
ALIGN_DWELL_S = 1.0  # within hold_radius_m this long before turning to the goal heading
REACHED_HEADING_RAD = math.radians(0.2)  # in align, within 2 hold_radius_m and this of the heading
REACHED_DWELL_S = 2.0  # ... for this long: reached. The robot lags its commands; passing through
                       # the goal on a swing met the bounds for a sample (it came to rest 26 mm off)


class GotoCommand(NamedTuple):
    v: float         # forward speed command, m/s
    yaw_rate: float  # yaw-rate command, rad/s
    distance: float  # distance to the goal, m
    heading_error: float  # rad


class GotoPlanner:
    def __init__(self, distance_gain, heading_gain, max_speed_mps, max_accel_mps2,
                 max_turn_rate_dps, arrive_radius_m, heading_gate_deg, max_turn_accel_dps2,
                 hold_radius_m, *, dt):
        self.kd, self.kh = float(distance_gain), float(heading_gain)
        self.v_max = float(max_speed_mps)
        self.dv = float(max_accel_mps2) * dt
        self.r_max = math.radians(max_turn_rate_dps)
        self.r_arrive = float(arrive_radius_m)
        self.gate = math.radians(heading_gate_deg)
        self.dr = math.radians(max_turn_accel_dps2) * dt
        self.dwell = max(1, math.ceil(REACHED_DWELL_S / dt - 1e-9))
        self.align_dwell = max(1, math.ceil(ALIGN_DWELL_S / dt - 1e-9))
        self.r_hold = float(hold_radius_m)
        if not self.r_hold < self.r_arrive:
            raise ValueError(f"goto: hold_radius_m={hold_radius_m!r} must be below "
                             f"arrive_radius_m={arrive_radius_m!r}")
        self.reset()

    @classmethod
    def from_params(cls, params: Mapping[str, Any], dt: float) -> "GotoPlanner":
        w = "handrail_intent.intent.goto"
        check_keys(params, KEYS, where=w)
        return cls(*(number(params, k, w, 0, lo_open=True) for k in KEYS), dt=dt)

    def reset(self, v: float = 0.0, r: float = 0.0) -> None:
        """A new goal: the phases start over; the slew-limited commands continue from ``v``
        (m/s) and ``r`` (rad/s), the ones being followed."""
        self.v = float(v)
        self.r = float(r)  # the slew-limited commands of the last sample
        self.phase = "approach"
        self.reached = False
        self.calm = 0  # samples in a row that met the rest conditions
        self.inside = 0  # samples in a row within hold_radius_m (phase near)
        self.held_yaw = None  # the heading held within hold_radius_m (phase near)

    def step(self, x, y, yaw, gx, gy, gyaw) -> GotoCommand:
        """Odometry pose + goal -> commands (module docstring: the three phases)."""
        dx, dy = gx - x, gy - y
        dist = math.hypot(dx, dy)
        along = dx * math.cos(yaw) + dy * math.sin(yaw)
        if dist > 3.0 * self.r_arrive:
            self.phase = "approach"  # pushed away (or a far goal): start over
        elif self.phase == "approach" and dist < self.r_arrive:
            self.phase = "near"
        if self.phase == "near":
            # within the radius, or held abeam of the goal (nothing more to gain along the held
            # heading: a robot held 5-10 mm to the side got no command and never aligned)
            abeam = self.held_yaw is not None and abs(along) < 0.5 * self.r_hold
            self.inside = self.inside + 1 if dist < self.r_hold or abeam else 0
            if self.inside >= self.align_dwell:
                self.phase = "align"
            if dist < self.r_hold and self.held_yaw is None:
                self.held_yaw = yaw  # the bearing of a point this close is noise
            elif dist > 2.0 * self.r_hold:
                self.held_yaw = None
        else:
            self.inside, self.held_yaw = 0, None
        if self.phase == "align":
            target = gyaw
        elif self.held_yaw is not None:
            target = self.held_yaw
        else:
            target = math.atan2(dy, dx)
            if self.phase == "near" and abs(wrap_pi(target - yaw)) > 0.5 * math.pi:
                target += math.pi  # it lies behind: back up to it
        e_h = wrap_pi(target - yaw)
        v_des = sat(self.kd * along, self.v_max) if abs(e_h) < self.gate else 0.0
        # acceleration limit: the balance/velocity loops follow a smooth speed profile
        self.v = self.v + sat(v_des - self.v, self.dv)
        self.r = self.r + sat(sat(self.kh * e_h, self.r_max) - self.r, self.dr)
        # twice the radius: turning on the spot shifts the robot by a few mm it cannot take back
        # sideways (5-7 mm in a 90 deg turn, goto scenario); the commands are proportional to
        # the errors, so v <= 2 kd hold_radius_m and r <= kh 0.2 deg here
        calm = (self.phase == "align" and dist < 2.0 * self.r_hold
                and abs(e_h) < REACHED_HEADING_RAD)
        self.calm = self.calm + 1 if calm else 0
        self.reached = self.calm >= self.dwell
        return GotoCommand(self.v, self.r, dist, e_h)
