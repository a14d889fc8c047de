"""Handrail intent (Section 5, Eq. 32-33, Fig. 13b) and the go-to mode: -> motion command.

Walk mode. F = F_l + F_r if min(|F_l|, |F_r|) >= 2 N else 0 (Eq. 32); T = (F_r - F_l) d (Eq. 33).
The paper's M_p = 0.007 and M_phi = 0.1 do not chain to its stated behaviour (0.007 x 15 N through
C_p = 0.09 is 0.0095 m/s, not 0.4 m/s, and Section 4.2 limits V_ref to 0.3 m/s), so this core
maps the user's effort to *rates*, calibrated on the behaviour the paper states:

    v_ff        = clip(M_p F, -walk_backward_limit, walk_speed_limit),  M_p = 0.4 m/s / 15 N
    yaw_rate_ff = sat(M_phi T, max_turn_rate),    M_phi = 15 deg/s / 0.5 N m (Section 5 text)

(T inside +-``torque_deadband_nm`` is treated as 0 so sensor noise does not turn the robot, and
there is no turn unless both grips read at least ``min_grip_n``: one hand off, or one sensor
unplugged at 0 N, is not a twist; neither is in the paper.) Both
commands are then slew-limited (issue 6: "speed and acceleration limits on the walk commands";
not in the paper): |v_ff| grows by at most ``walk_accel_mps2`` and shrinks by at most
``walk_decel_mps2`` per second, yaw_rate_ff changes by at most ``turn_accel_dps2``, so a shove
on the handrail never becomes a jump under the walker and letting go stops at a known rate. The
position loop integrates v_ff into its hold point and the steering loop integrates yaw_rate_ff
into its heading reference (position.py, steering.py): pushing walks, twisting turns on the spot
(F = 0 below the threshold), letting go stops and holds where the robot can stop.

Go-to mode (after ``set_goal``): the GotoPlanner (goto.py) generates the same two commands from
the goal and the odometry; the handrail forces are not used. A new goal continues from the
command being followed. Once the planner has reached the goal pose, go-to mode ends (back to the
configured ``mode``: with ``walk`` the handrail moves the robot again; the loops hold the pose).

Output ``MotionCommand`` has the fields of ``twip_msgs_py.convert.IntentSample`` (without the
stamp), carried by the /handrail/intent TwistStamped: v_ff -> twist.linear.x (m/s),
yaw_rate_ff -> twist.angular.z (rad/s), e_p -> twist.linear.y (m, position offset, 0 here),
phi_cmd -> twist.angular.x (rad, heading offset, 0 here).
"""
from __future__ import annotations

import math
from typing import Any, Mapping, NamedTuple, Optional

import numpy as np

from ._util import ParamError, check_keys, choice, is_batch, number, sat
from .goto import GotoPlanner

KEYS = ("mode", "force_threshold_n", "sensor_half_distance_m", "walk_reference_force_n",
        "walk_reference_speed_mps", "walk_speed_limit_mps", "walk_backward_limit_mps",
        "turn_reference_torque_nm", "turn_reference_rate_dps", "max_turn_rate_dps",
        "torque_deadband_nm", "min_grip_n", "walk_accel_mps2", "walk_decel_mps2",
        "turn_accel_dps2", "goto")
MODES = ("walk", "goto")


class MotionCommand(NamedTuple):
    e_p: float = 0.0          # position offset for the position loop, m
    phi_cmd: float = 0.0      # heading offset for the steering loop, rad
    v_ff: float = 0.0         # forward speed command, m/s
    yaw_rate_ff: float = 0.0  # yaw-rate command, rad/s (counter-clockwise positive)


def handrail_force_torque(f_l: float, f_r: float, threshold: float, d: float, batch=None):
    """(F, T) of Eq. (32)-(33) (scalars or arrays; ``batch``: whether they are arrays, when the
    caller knows)."""
    if batch is None:
        batch = is_batch(f_l) or is_batch(f_r)
    if batch:
        f = np.where(np.minimum(np.abs(f_l), np.abs(f_r)) >= threshold, f_l + f_r, 0.0)
        return f, f_r * d - f_l * d
    f = f_l + f_r if min(abs(f_l), abs(f_r)) >= threshold else 0.0
    return f, f_r * d - f_l * d


class IntentCore:
    def __init__(self, *, mode, force_threshold_n, sensor_half_distance_m,
                 walk_reference_force_n, walk_reference_speed_mps, walk_speed_limit_mps,
                 walk_backward_limit_mps, turn_reference_torque_nm, turn_reference_rate_dps,
                 max_turn_rate_dps, torque_deadband_nm, min_grip_n, walk_accel_mps2,
                 walk_decel_mps2, turn_accel_dps2, goto: GotoPlanner, dt: float):
        """Every value comes from config/control.yaml (``from_params``): the paper's figures
        (Eq. 32-33 threshold, the Section 5 walk and turn references) are cited there."""
        self.mode0 = mode
        self.threshold = float(force_threshold_n)
        self.d = float(sensor_half_distance_m)
        self.m_p = walk_reference_speed_mps / walk_reference_force_n
        self.v_max = float(walk_speed_limit_mps)
        self.v_back = float(walk_backward_limit_mps)  # pulling the handrail: slower backwards
        self.m_phi = math.radians(turn_reference_rate_dps) / turn_reference_torque_nm
        self.r_max = math.radians(max_turn_rate_dps)
        self.t_db = float(torque_deadband_nm)
        # both hands on the handrail for any turn: one grip below this (a hand off, or its
        # sensor unplugged: it reads 0 N) would otherwise read the other hand's push as a twist
        self.min_grip = float(min_grip_n)
        self.dv_up, self.dv_down = walk_accel_mps2 * dt, walk_decel_mps2 * dt
        self.dr = math.radians(turn_accel_dps2) * dt
        self.goto = goto
        self.reset()

    @classmethod
    def from_params(cls, params: Mapping[str, Any], dt: Optional[float] = None) -> "IntentCore":
        """params: the ``intent`` section of config/control.yaml (``goto`` a sub-section);
        dt: the control period (default: design.rate_hz of config/design.yaml)."""
        w = "handrail_intent.intent"
        if dt is None:
            from twip_control.design.config import read_design_tree
            dt = 1.0 / float(read_design_tree()["rate_hz"])
        check_keys(params, KEYS, where=w)
        nums = {k: number(params, k, w, 0, lo_open=True) for k in KEYS
                if k not in ("mode", "goto", "torque_deadband_nm", "min_grip_n")}
        nums["torque_deadband_nm"] = number(params, "torque_deadband_nm", w, 0)
        nums["min_grip_n"] = number(params, "min_grip_n", w, 0)
        if nums["min_grip_n"] >= nums["force_threshold_n"]:
            raise ParamError(f"{w}.min_grip_n={nums['min_grip_n']!r}: must be below "
                             f"force_threshold_n={nums['force_threshold_n']!r}")
        return cls(mode=choice(params, "mode", MODES, w), goto=GotoPlanner.from_params(
            params["goto"], dt=dt), dt=dt, **nums)

    def reset(self) -> None:
        self.mode = self.mode0
        self.goal = None
        self.force = 0.0
        self.torque = 0.0
        self.last_goto = None
        self.v = 0.0  # the slew-limited walk commands of the last sample
        self.r = 0.0

    def follow(self, v_ff: float = 0.0, yaw_rate_ff: float = 0.0) -> None:
        """The commands the loops actually follow instead of this core's (0 while the motors
        get 0 V; the supervisor's stop ramp in a protective stop): the slew-limited state
        continues from them, so when the loops follow this core again its command starts
        where theirs ended and rises at the walk limits (after a reset with the hands still
        pushing it stepped from 0 to 0.39 m/s in one sample)."""
        for name, v in (("v_ff", v_ff), ("yaw_rate_ff", yaw_rate_ff)):
            if not math.isfinite(v):
                raise ParamError(f"intent: follow {name}={v!r} is not finite")
        self.v, self.r = float(v_ff), float(yaw_rate_ff)
        if self.mode == "goto":
            self.goto.v, self.goto.r = float(v_ff), float(yaw_rate_ff)  # its slews

    def motors_off(self) -> bool:
        """The motors get 0 V (not engaged yet, or a category-0 stop): the command follows 0,
        and a go-to goal is dropped, so re-arming never resumes a drive nobody asked for again.
        True when a goal was dropped."""
        dropped = self.goal is not None
        if dropped:
            self.goal = None
            self.mode = self.mode0
            self.goto.reset()
        self.follow(0.0, 0.0)
        return dropped

    def set_goal(self, x: float, y: float, yaw: float) -> None:
        """A go-to goal in the odom frame (m, m, rad): switches to go-to mode."""
        for name, v in (("x", x), ("y", y), ("yaw", yaw)):
            if not math.isfinite(v):
                raise ParamError(f"goal {name}={v!r} is not finite")
        # the planner's commands continue from the ones being followed (a reset to 0 stepped a
        # 0.2 m/s drive to 0 in one sample when a goal was sent again)
        v, r = (self.goto.v, self.goto.r) if self.mode == "goto" else (self.v, self.r)
        self.goal = (float(x), float(y), float(yaw))
        self.mode = "goto"
        self.goto.reset(v, r)

    def step(self, f_l: float, f_r: float, odom=None) -> MotionCommand:
        """Grip forces F_l, F_r (N) [+ odometry (x, y, yaw) in go-to mode] -> MotionCommand.

        Non-finite forces are refused (ParamError): with one grip NaN, Eq. (32)'s min() would
        decide on the order of its arguments (min(3, nan) is 3) and walk at a NaN speed."""
        batch = is_batch(f_l) or is_batch(f_r)  # F, T and the commands are batches too
        if batch:
            finite = bool(np.all(np.isfinite(f_l)) and np.all(np.isfinite(f_r)))
        else:  # the one-plant fast path: plain floats
            finite = math.isfinite(f_l) and math.isfinite(f_r)
        if not finite:
            raise ParamError(f"handrail_intent: grip forces F_l={f_l!r}, F_r={f_r!r} are not "
                             "all finite")
        f, t = handrail_force_torque(f_l, f_r, self.threshold, self.d, batch)
        self.force, self.torque = f, t
        if self.mode == "goto":
            if self.goal is None:
                return MotionCommand()
            if odom is None:
                raise ParamError("intent: go-to mode needs the odometry of the sample")
            g = self.goto.step(odom.x, odom.y, odom.yaw, *self.goal)
            self.last_goto = g
            if self.goto.reached:  # go-to ends: the loops hold the goal pose, and the
                self.goal = None   # handrail is the walker's again (mode0: walk)
                self.mode = self.mode0
                self.v, self.r = g.v, g.yaw_rate  # the walk slews continue from here
            return MotionCommand(0.0, 0.0, g.v, g.yaw_rate)
        v = sat(self.m_p * f, self.v_max, -self.v_back)
        if batch:
            grip = np.minimum(np.abs(f_l), np.abs(f_r)) >= self.min_grip
            r = np.where((np.abs(t) < self.t_db) | ~grip, 0.0, sat(self.m_phi * t, self.r_max))
        else:
            grip = min(abs(f_l), abs(f_r)) >= self.min_grip
            r = 0.0 if abs(t) < self.t_db or not grip else sat(self.m_phi * t, self.r_max)
        self.v = _slew(self.v, v, self.dv_up, self.dv_down, batch)
        self.r = _slew(self.r, r, self.dr, self.dr, batch)
        return MotionCommand(0.0, 0.0, self.v, self.r)


def _slew(x, target, up, down, batch):
    """x moved toward target: |x| grows by at most ``up``, shrinks by at most ``down``; a
    reversal first comes to zero (as the supervisor's WalkLimiter does: stepping across zero at
    ``down`` let |x| grow by up to ``down`` in one sample, 0.8 m/s^2 against walk_accel 0.5).
    ``batch``: x and target are (N,) arrays; the caller knows, which saves the checks on one
    plant."""
    if batch:
        x, target = np.asarray(x, float), np.asarray(target, float)
        target = np.where(x * target < 0.0, 0.0, target)
        step = np.where(np.abs(target) > np.abs(x), up, down)
        return x + np.clip(target - x, -step, step)
    if x * target < 0.0:
        target = 0.0
    step = up if abs(target) > abs(x) else down
    return x + sat(target - x, step)
