"""Validated conversions between domain values and the contract's messages.

Why: a subscriber must never act on a message it has not checked. Every ``*_from_msg`` helper
checks the header (frame id, stamp age against ``now``), the field layout (joint names, lengths)
and the values (finite, within range) and raises :class:`ContractError` naming the topic, the
field and the offending value. Every ``*_to_msg`` helper checks the values it is given the same
way, so a bad value is refused where it is produced.

Values are copied as float64 without any arithmetic, so a message round trip is exact: the ROS
graph and the offline simulator see bit-identical numbers (required by the lockstep equality test).
Stamps travel as integer nanoseconds (``stamp_ns``); sample k of period T is stamped
``k * period_ns``.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Optional, Sequence

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped, TwistStamped, WrenchStamped
from nav_msgs.msg import Odometry
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, JointState

from twip_msgs_py import contract, units
from twip_msgs_py.frames import pitch_yaw_to_quat, quat_to_pitch_yaw  # noqa: F401 (re-exported)
from twip_msgs_py.contract import topic

NS = 1_000_000_000


class ContractError(ValueError):
    """A message or value that breaks the interface contract; the text says which and why."""


# --------------------------------------------------------------------------- stamps
def ns_to_stamp(ns: int) -> Time:
    ns = int(ns)
    if ns < 0:
        raise ContractError(f"stamp {ns} ns is negative")
    return Time(sec=ns // NS, nanosec=ns % NS)


def stamp_to_ns(stamp) -> int:
    return int(stamp.sec) * NS + int(stamp.nanosec)


def sample_stamp_ns(k: int, period_ns: int) -> int:
    """The stamp of sample k: an exact integer, so every process computes the same one."""
    return int(k) * int(period_ns)


def period_to_ns(period_s: float) -> int:
    if not math.isfinite(period_s) or round(period_s * NS) <= 0:
        raise ContractError(f"period {period_s!r} s must be finite and positive")
    return round(period_s * NS)


def check_stamp(key: str, stamp_ns: int, now_ns: Optional[int], max_age: Optional[float],
                max_future: Optional[float] = None) -> None:
    """Refuse a stamp older than ``max_age`` s (or further ahead of ``now`` than ``max_future``).

    ``now`` may lag a stamp a little: under sim time /clock and data travel on separate topics,
    so ``max_future`` (default: ``max_age``) tolerates that.
    """
    if now_ns is None or max_age is None:
        return
    age = (int(now_ns) - int(stamp_ns)) / NS
    if age > max_age:
        raise ContractError(f"{topic(key).name}: stale message: stamp {stamp_ns / NS:.6f} s is "
                            f"{age:.6f} s old at now={now_ns / NS:.6f} s (max_age {max_age} s)")
    fut = max_age if max_future is None else max_future
    if -age > fut:
        raise ContractError(f"{topic(key).name}: stamp {stamp_ns / NS:.6f} s is {-age:.6f} s "
                            f"ahead of now={now_ns / NS:.6f} s (max_future {fut} s)")


def _check_header(key: str, msg, expect_frame: Optional[str] = None, now_ns=None, max_age=None,
                  max_future=None) -> int:
    t = topic(key)
    frame = t.frame_id if expect_frame is None else expect_frame
    if frame and msg.header.frame_id != frame:
        raise ContractError(f"{t.name}: frame_id {msg.header.frame_id!r}, expected {frame!r}")
    if not 0 <= int(msg.header.stamp.nanosec) < NS:  # not normalised: an ambiguous instant
        raise ContractError(f"{t.name}: header.stamp.nanosec={msg.header.stamp.nanosec} is not "
                            f"in 0..{NS - 1}")
    ns = stamp_to_ns(msg.header.stamp)
    check_stamp(key, ns, now_ns, max_age, max_future)
    return ns


def _header(msg, key: str, stamp_ns: int, frame: Optional[str] = None):
    msg.header.stamp = ns_to_stamp(stamp_ns)
    msg.header.frame_id = topic(key).frame_id if frame is None else frame
    return msg


# --------------------------------------------------------------------------- value checks
def _finite(key: str, field: str, value) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ContractError(f"{topic(key).name}: {field}={value!r} is not a number") from None
    if not math.isfinite(v):
        raise ContractError(f"{topic(key).name}: {field}={v!r} is not finite")
    return v


def _bounded(key: str, field: str, value, limit: Optional[float]) -> float:
    v = _finite(key, field, value)
    if limit is not None and abs(v) > limit:
        raise ContractError(f"{topic(key).name}: {field}={v!r} outside [-{limit}, {limit}]")
    return v


def _vec(key: str, field: str, values, n: int, limit: Optional[float] = None) -> tuple:
    values = tuple(values)
    if len(values) != n:
        raise ContractError(f"{topic(key).name}: {field} has {len(values)} values, expected {n}")
    return tuple(_bounded(key, f"{field}[{i}]", v, limit) for i, v in enumerate(values))


# --------------------------------------------------------------------------- orientation
# --------------------------------------------------------------------------- Imu
@dataclasses.dataclass(frozen=True)
class ImuSample:
    stamp_ns: int
    orientation: tuple  # quaternion x, y, z, w
    angular_velocity: tuple  # rad/s about x, y, z of the frame
    linear_acceleration: tuple  # m/s^2


QUAT_NORM_TOL = 0.01  # a quantized unit quaternion (BNO055: 2^-14 LSB) is this close to norm 1
MAX_ROLL_DEG = 45.0  # a two-wheeled robot rolled this far is on its side: no pitch/yaw reading
GOAL_TILT_DEG = 5.0  # a goal is a planar pose: its pitch and roll within this
ODOM_POSITION_LIMIT_M = 1e6  # sanity bound of odometry's x, y (m)
ODOM_SPEED_LIMIT = 20.0  # m/s: four times the speed the unwrap of the encoders allows
GYRO_LIMIT = 2000.0 * math.pi / 180.0  # BNO055 full-scale range, 2000 deg/s, as rad/s
ACCEL_LIMIT = 16.0 * 9.80665  # BNO055 full-scale range, 16 g, as m/s^2


def _check_quat(key, q, max_roll_deg: float = MAX_ROLL_DEG, max_pitch_deg: float = 90.0):
    """A unit quaternion within the contract's attitude: pitch and yaw are read from it and the
    roll is discarded (frames.quat_to_pitch_yaw), so a roll past ``max_roll_deg`` is refused
    (upside down, a 180 deg roll, read as upright), and a pitch past ``max_pitch_deg``."""
    n = math.sqrt(sum(c * c for c in q))
    if abs(n - 1.0) > QUAT_NORM_TOL:
        raise ContractError(f"{topic(key).name}: orientation {q!r} has norm {n:.6f}, "
                            f"expected 1 +- {QUAT_NORM_TOL}")
    x, y, z, w = q
    roll = math.degrees(math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y)))
    if abs(roll) > max_roll_deg:
        raise ContractError(f"{topic(key).name}: orientation rolled {roll:.1f} deg, beyond "
                            f"{max_roll_deg:g} deg (the attitude is pitch and yaw)")
    if max_pitch_deg < 90.0:  # (any pitch is within 90 deg)
        pitch = math.degrees(quat_to_pitch_yaw(q)[0])
        if abs(pitch) > max_pitch_deg:
            raise ContractError(f"{topic(key).name}: orientation pitched {pitch:.1f} deg, "
                                f"beyond {max_pitch_deg:g} deg")


def imu_to_msg(stamp_ns: int, orientation, angular_velocity, linear_acceleration=(0.0, 0.0, 0.0),
               key: str = "imu", frame: Optional[str] = None) -> Imu:
    q = _vec(key, "orientation", orientation, 4)
    _check_quat(key, q)
    m = _header(Imu(), key, stamp_ns, frame)
    m.orientation.x, m.orientation.y, m.orientation.z, m.orientation.w = q
    (m.angular_velocity.x, m.angular_velocity.y,
     m.angular_velocity.z) = _vec(key, "angular_velocity", angular_velocity, 3, GYRO_LIMIT)
    (m.linear_acceleration.x, m.linear_acceleration.y,
     m.linear_acceleration.z) = _vec(key, "linear_acceleration", linear_acceleration, 3,
                                     ACCEL_LIMIT)
    return m


def imu_from_msg(msg: Imu, key: str = "imu", expect_frame: Optional[str] = None,
                 now_ns: Optional[int] = None, max_age: Optional[float] = None,
                 max_future: Optional[float] = None) -> ImuSample:
    ns = _check_header(key, msg, expect_frame, now_ns, max_age, max_future)
    o, w, a = msg.orientation, msg.angular_velocity, msg.linear_acceleration
    q = _vec(key, "orientation", (o.x, o.y, o.z, o.w), 4)
    _check_quat(key, q)
    for cov in ("orientation_covariance", "angular_velocity_covariance",
                "linear_acceleration_covariance"):  # fields not returned: still finite
        _vec(key, cov, getattr(msg, cov), 9)
    if msg.orientation_covariance[0] == -1.0:  # sensor_msgs/Imu: "no orientation estimate"
        raise ContractError(f"{topic(key).name}: orientation_covariance[0] = -1: the message "
                            "says it has no orientation estimate")
    return ImuSample(ns, q, _vec(key, "angular_velocity", (w.x, w.y, w.z), 3, GYRO_LIMIT),
                     _vec(key, "linear_acceleration", (a.x, a.y, a.z), 3, ACCEL_LIMIT))


# --------------------------------------------------------------------------- JointState
@dataclasses.dataclass(frozen=True)
class JointSample:
    stamp_ns: int
    names: tuple
    position: tuple
    velocity: tuple
    effort: tuple


def joints_to_msg(key: str, stamp_ns: int, position=(), velocity=(), effort=(),
                  names: Sequence[str] = contract.WHEEL_JOINTS,
                  limit: Optional[float] = None) -> JointState:
    """A JointState of the contract; each non-empty field has one value per name."""
    names = tuple(names)
    m = _header(JointState(), key, stamp_ns)
    m.name = list(names)
    for field, vals in (("position", position), ("velocity", velocity), ("effort", effort)):
        vals = tuple(vals)
        if vals:
            setattr(m, field, list(_vec(key, field, vals, len(names), limit)))
    return m


def joints_from_msg(msg: JointState, key: str, require=("position",),
                    names: Sequence[str] = contract.WHEEL_JOINTS,
                    limits: Optional[dict] = None, expect_frame: Optional[str] = None,
                    now_ns: Optional[int] = None, max_age: Optional[float] = None,
                    max_future: Optional[float] = None) -> JointSample:
    """Check a JointState: names in contract order, required fields present, values in range."""
    ns = _check_header(key, msg, expect_frame, now_ns, max_age, max_future)
    names = tuple(names)
    if tuple(msg.name) != names:
        raise ContractError(f"{topic(key).name}: joint names {list(msg.name)!r}, "
                            f"expected {list(names)!r}")
    limits = limits or {}
    out = {}
    for field in ("position", "velocity", "effort"):
        vals = tuple(getattr(msg, field))
        if not vals and field not in require:
            out[field] = ()
            continue
        out[field] = _vec(key, field, vals, len(names), limits.get(field))
    return JointSample(ns, names, out["position"], out["velocity"], out["effort"])


# /joint_states sanity bounds: 200 rad/s is 30 m/s on the 0.1524 m wheel (Table 1), 1e9 rad of
# unwrapped angle 150 000 km of travel: anything beyond is a fault, not a reading
WHEEL_JOINT_LIMITS = {"position": 1e9, "velocity": 200.0}


MAX_VOLTAGE = units.MAX_VOLTAGE_V  # sanity bound: above the 22.2 V pack of Section 2 nothing is real


def motor_cmd_to_msg(stamp_ns: int, v_left: float, v_right: float,
                     limit: float = MAX_VOLTAGE, key: str = "device_motor_cmd") -> JointState:
    return joints_to_msg(key, stamp_ns, effort=(v_left, v_right), limit=limit)


def motor_cmd_from_msg(msg: JointState, limit: float = MAX_VOLTAGE,
                       key: str = "device_motor_cmd", **kw) -> tuple:
    """(stamp_ns, v_left, v_right)."""
    s = joints_from_msg(msg, key, require=("effort",), limits={"effort": limit}, **kw)
    return s.stamp_ns, s.effort[0], s.effort[1]


VOLTAGE_CHANNEL = {"balance_voltage": ("v_psi",), "steering_voltage": ("v_phi",)}


def voltage_to_msg(key: str, stamp_ns: int, volts: float, limit: float = MAX_VOLTAGE):
    """One channel voltage (V_psi or V_phi) as JointState effort[0], named after the channel."""
    return joints_to_msg(key, stamp_ns, effort=(volts,), names=VOLTAGE_CHANNEL[key], limit=limit)


def voltage_from_msg(msg: JointState, key: str, limit: float = MAX_VOLTAGE, **kw) -> tuple:
    """(stamp_ns, volts)."""
    s = joints_from_msg(msg, key, require=("effort",), names=VOLTAGE_CHANNEL[key],
                        limits={"effort": limit}, **kw)
    return s.stamp_ns, s.effort[0]


CASCADE_STATE = ("psi_ref", "v_ref", "p_ref", "p", "v", "w")  # w: the momentum speed (m/s)


def cascade_state_to_msg(stamp_ns: int, values: Sequence[float], key: str = "cascade_state"):
    """The cascade's references (CASCADE_STATE order) as JointState.position."""
    return joints_to_msg(key, stamp_ns, position=values, names=CASCADE_STATE)


CASCADE_STATE_BEFORE_W = CASCADE_STATE[:-1]  # bags recorded before 2026-12-14


def cascade_state_from_msg(msg: JointState, key: str = "cascade_state", **kw) -> tuple:
    """(stamp_ns, {name: value}); w is NaN in a message of the older layout without it."""
    names = CASCADE_STATE_BEFORE_W if tuple(msg.name) == CASCADE_STATE_BEFORE_W else CASCADE_STATE
    s = joints_from_msg(msg, key, require=("position",), names=names, **kw)
    return s.stamp_ns, {"w": math.nan, **dict(zip(names, s.position))}


# --------------------------------------------------------------------------- wrenches
FORCE_LIMIT = 500.0  # N; far beyond what a hand pushes on a walker grip: anything above is a fault


def force_to_msg(key: str, stamp_ns: int, fx: float, limit: float = FORCE_LIMIT) -> WrenchStamped:
    m = _header(WrenchStamped(), key, stamp_ns)
    m.wrench.force.x = _bounded(key, "force.x", fx, limit)
    return m


def force_from_msg(msg: WrenchStamped, key: str, limit: float = FORCE_LIMIT, **kw) -> tuple:
    """(stamp_ns, force.x)."""
    ns = _check_header(key, msg, kw.pop("expect_frame", None), **kw)
    f, tq = msg.wrench.force, msg.wrench.torque
    for field, v in (("force.y", f.y), ("force.z", f.z), ("torque.x", tq.x), ("torque.y", tq.y),
                     ("torque.z", tq.z)):
        _finite(key, field, v)
    return ns, _bounded(key, "force.x", f.x, limit)


# --------------------------------------------------------------------------- poses, odometry
GOAL_LIMIT_M = 1000.0  # sanity bound of a goal's x, y in odom (m): a walk-assist goal is near


def goal_to_msg(stamp_ns: int, x: float, y: float, yaw: float, key: str = "goal") -> PoseStamped:
    m = _header(PoseStamped(), key, stamp_ns)
    m.pose.position.x = _bounded(key, "position.x", x, GOAL_LIMIT_M)
    m.pose.position.y = _bounded(key, "position.y", y, GOAL_LIMIT_M)
    qx, qy, qz, qw = pitch_yaw_to_quat(0.0, _finite(key, "yaw", yaw))
    m.pose.orientation.z, m.pose.orientation.w = qz, qw
    return m


def goal_from_msg(msg: PoseStamped, key: str = "goal", **kw) -> tuple:
    """(stamp_ns, x, y, yaw)."""
    ns = _check_header(key, msg, kw.pop("expect_frame", None), **kw)
    p, o = msg.pose.position, msg.pose.orientation
    q = _vec(key, "orientation", (o.x, o.y, o.z, o.w), 4)
    _check_quat(key, q, GOAL_TILT_DEG, GOAL_TILT_DEG)  # pitched 90 deg, a goal read yaw 0
    _finite(key, "position.z", p.z)
    return (ns, _bounded(key, "position.x", p.x, GOAL_LIMIT_M),
            _bounded(key, "position.y", p.y, GOAL_LIMIT_M), quat_to_pitch_yaw(q)[1])


@dataclasses.dataclass(frozen=True)
class OdomSample:
    stamp_ns: int
    x: float
    y: float
    yaw: float
    v: float  # forward speed m/s
    yaw_rate: float
    pitch: float = 0.0
    pitch_rate: float = 0.0


def odom_to_msg(key: str, s: OdomSample) -> Odometry:
    m = _header(Odometry(), key, s.stamp_ns)
    m.child_frame_id = contract.FRAME_BASE
    vals = {f.name: _finite(key, f.name, getattr(s, f.name))
            for f in dataclasses.fields(s) if f.name != "stamp_ns"}
    m.pose.pose.position.x, m.pose.pose.position.y = vals["x"], vals["y"]
    q = pitch_yaw_to_quat(vals["pitch"], vals["yaw"])
    (m.pose.pose.orientation.x, m.pose.pose.orientation.y, m.pose.pose.orientation.z,
     m.pose.pose.orientation.w) = q
    m.twist.twist.linear.x = vals["v"]
    m.twist.twist.angular.y = vals["pitch_rate"]
    m.twist.twist.angular.z = vals["yaw_rate"]
    return m


def odom_from_msg(msg: Odometry, key: str, **kw) -> OdomSample:
    ns = _check_header(key, msg, kw.pop("expect_frame", None), **kw)
    if msg.child_frame_id != contract.FRAME_BASE:
        raise ContractError(f"{topic(key).name}: child_frame_id {msg.child_frame_id!r}, "
                            f"expected {contract.FRAME_BASE!r}")
    p, o, tw = msg.pose.pose.position, msg.pose.pose.orientation, msg.twist.twist
    q = _vec(key, "orientation", (o.x, o.y, o.z, o.w), 4)
    _check_quat(key, q)
    pitch, yaw = quat_to_pitch_yaw(q)
    # fields not returned: still finite
    _vec(key, "position.z / twist.linear.y, z / twist.angular.x",
         (p.z, tw.linear.y, tw.linear.z, tw.angular.x), 4)
    _vec(key, "pose.covariance", msg.pose.covariance, 36)
    _vec(key, "twist.covariance", msg.twist.covariance, 36)
    return OdomSample(ns, _bounded(key, "position.x", p.x, ODOM_POSITION_LIMIT_M),
                      _bounded(key, "position.y", p.y, ODOM_POSITION_LIMIT_M), yaw,
                      _bounded(key, "twist.linear.x", tw.linear.x, ODOM_SPEED_LIMIT),
                      _bounded(key, "twist.angular.z", tw.angular.z, GYRO_LIMIT), pitch,
                      _bounded(key, "twist.angular.y", tw.angular.y, GYRO_LIMIT))


# --------------------------------------------------------------------------- intent
@dataclasses.dataclass(frozen=True)
class IntentSample:
    """The motion command of handrail_intent (Fig. 13b): what the position and steering loops get.

    e_p: position offset for the position loop, m (the paper's M_p F, Section 5 / Fig. 13b;
         0 from handrail_intent, which replaces the paper's M_p = 0.007 by a speed command:
         docs/simulation.md "The cores");
    phi_cmd: heading offset, rad (the paper's M_phi T; 0 from handrail_intent, likewise);
    v_ff / yaw_rate_ff: walk speed m/s / yaw rate rad/s commands (F of Eq. 32 and T of Eq. 33
         through the calibrated walk mapping; the go-to planner's commands).
    """
    stamp_ns: int
    e_p: float
    phi_cmd: float
    v_ff: float = 0.0
    yaw_rate_ff: float = 0.0


INTENT_LIMIT = 100.0  # sanity bound for every intent field (m, rad, m/s, rad/s)


def intent_to_msg(s: IntentSample, key: str = "intent") -> TwistStamped:
    m = _header(TwistStamped(), key, s.stamp_ns)
    m.twist.linear.y = _bounded(key, "e_p", s.e_p, INTENT_LIMIT)
    m.twist.angular.x = _bounded(key, "phi_cmd", s.phi_cmd, INTENT_LIMIT)
    m.twist.linear.x = _bounded(key, "v_ff", s.v_ff, INTENT_LIMIT)
    m.twist.angular.z = _bounded(key, "yaw_rate_ff", s.yaw_rate_ff, INTENT_LIMIT)
    return m


def intent_from_msg(msg: TwistStamped, key: str = "intent", **kw) -> IntentSample:
    ns = _check_header(key, msg, kw.pop("expect_frame", None), **kw)
    t = msg.twist
    _vec(key, "twist.linear.z / twist.angular.y", (t.linear.z, t.angular.y), 2)
    return IntentSample(ns, _bounded(key, "e_p (twist.linear.y)", t.linear.y, INTENT_LIMIT),
                        _bounded(key, "phi_cmd (twist.angular.x)", t.angular.x, INTENT_LIMIT),
                        _bounded(key, "v_ff (twist.linear.x)", t.linear.x, INTENT_LIMIT),
                        _bounded(key, "yaw_rate_ff (twist.angular.z)", t.angular.z,
                                 INTENT_LIMIT))


# --------------------------------------------------------------------------- clock, diagnostics
def clock_to_msg(ns: int) -> Clock:
    return Clock(clock=ns_to_stamp(ns))


def clock_from_msg(msg: Clock) -> int:
    return stamp_to_ns(msg.clock)


def diagnostics_to_msg(stamp_ns: int, node: str, level: int, message: str,
                       values: dict) -> DiagnosticArray:
    """One DiagnosticStatus named after the node; values become key/value strings."""
    if level not in (DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR,
                     DiagnosticStatus.STALE):
        raise ContractError(f"/diagnostics: level {level!r} is not a DiagnosticStatus level")
    arr = DiagnosticArray()
    arr.header.stamp = ns_to_stamp(stamp_ns)
    st = DiagnosticStatus(level=level, name=node, message=message, hardware_id="twip")
    st.values = [KeyValue(key=str(k), value=str(v)) for k, v in values.items()]
    arr.status = [st]
    return arr


def diagnostics_from_msg(msg: DiagnosticArray) -> dict:
    """{status name: {key: value}} (values stay strings)."""
    return {s.name: {kv.key: kv.value for kv in s.values} for s in msg.status}
