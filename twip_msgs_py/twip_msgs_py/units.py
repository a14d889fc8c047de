"""Physical ranges of the parameters: by unit suffix (``_s``, ``_deg``, ``_rad_s``, ...), and an
explicit table by name where the cores accept less than the unit (or the name has no unit).

Why: the nodes declare every config leaf with a range from here (``ros2 param describe`` then
says what the node accepts), and ``twip sim --set`` must refuse what a node would refuse, so both
read these tables. The rule: a range is never wider than what the node's cores accept (a value
it advertises is not refused later) and never narrower (it would refuse a valid value); where a
core's bound depends on another parameter (the control period, another threshold) the range
keeps the fixed part and the core checks the rest, naming the key.

A bound of ``None`` is open (no limit). ``POSITIVE`` as a lower bound means "> 0": 0 is refused
(a descriptor range is inclusive, so its minimum is the least positive float); ``below(x)`` as
an upper bound means "< x".
"""
from __future__ import annotations

import math
import sys
from typing import Optional

#: lower bound of a value that must be > 0 (descriptor ranges are inclusive)
POSITIVE = sys.float_info.min


def below(x: float) -> float:
    """The upper bound of a value that must be < x."""
    return math.nextafter(x, -math.inf)


#: The largest voltage any message or limit may carry (V): above the 22.2 V battery pack of
#: Section 2 nothing is real. convert.MAX_VOLTAGE checks the voltage messages against it, so a
#: limit parameter cannot be set where the node's own messages would be refused.
MAX_VOLTAGE_V = 24.0

#: (suffix, lo, hi): the physical range of a unit. Angles (_deg) and the other magnitudes are
#: non-negative unless the table below says otherwise (offsets, balance points, initial angles).
SUFFIX_RANGES = (
    ("_v", 0.0, MAX_VOLTAGE_V), ("_deg", 0.0, 360.0), ("_dps", 0.0, 2000.0), ("_s", 0.0, 60.0),
    ("_hz", 0.0, 1e6), ("_n", 0.0, 1000.0), ("_nm", 0.0, 100.0),
    ("_m", 0.0, 1000.0), ("_mps", 0.0, 10.0), ("_mps2", 0.0, 100.0), ("_ohm", 0.0, 1e9),
    ("_rad_s", -1e6, 1e6),
)


def _pos(suffix_hi: float) -> tuple:
    return (POSITIVE, suffix_hi)


def _design() -> dict:
    """config/design.yaml (twip_control.design.config.SCHEMA: float+ > 0, float0 >= 0)."""
    out = {"design.varying_delay_max_s": _pos(60.0),  # > 0, <= one period (cross-checked)
           "design.suboptimality": (1.0, None)}  # gamma = factor x gamma_min, >= 1
    for loop in ("balance", "steering"):
        d = f"design.{loop}."
        out.update({d + "weight_gain": (POSITIVE, None), d + "weight_tc_s": _pos(60.0),
                    d + "weight_zero_rad_s": (0.0, 1e6), d + "origin_pair_rad_s": (0.0, 1e6)})
    for pre in ("design.", "design.paper_outer_loops."):
        out.update({pre + "velocity.kp": (POSITIVE, None), pre + "velocity.ki": (0.0, None),
                    pre + "position.kp": (POSITIVE, None)})
    return out


def _intent() -> dict:
    """handrail_intent (cores/intent.py, cores/goto.py: every number > 0 but the deadband and
    the minimum grip; the node: both timeouts > 0)."""
    out = {"force_timeout_s": _pos(60.0), "one_sided_grip_warn_s": _pos(60.0)}
    for k, hi in (("force_threshold_n", 1000.0), ("sensor_half_distance_m", 1000.0),
                  ("walk_reference_force_n", 1000.0), ("walk_reference_speed_mps", 10.0),
                  ("walk_speed_limit_mps", 10.0), ("walk_backward_limit_mps", 10.0),
                  ("turn_reference_torque_nm", 100.0), ("turn_reference_rate_dps", 2000.0),
                  ("max_turn_rate_dps", 2000.0), ("walk_accel_mps2", 100.0),
                  ("walk_decel_mps2", 100.0), ("turn_accel_dps2", None)):
        out[f"intent.{k}"] = _pos(hi)
    for k, hi in (("distance_gain", None), ("heading_gain", None), ("max_speed_mps", 10.0),
                  ("max_accel_mps2", 100.0), ("max_turn_rate_dps", 2000.0),
                  ("arrive_radius_m", 1000.0), ("heading_gate_deg", 360.0),
                  ("max_turn_accel_dps2", None)):
        out[f"intent.goto.{k}"] = (POSITIVE, hi)
    return out


def _safety() -> dict:
    """safety_supervisor (twip_control.safety: supervisor.py, grip.py, limits.py). The caps that
    scale with the control period (input ages, grip confirmation) are checked by the core."""
    s, out = "safety.supervisor.", {}
    out[s + "fall_angle_deg"] = _pos(45.0)  # MAX_FALL_ANGLE_DEG
    out[s + "engage_angle_deg"] = _pos(10.0)  # MAX_ENGAGE_ANGLE_DEG; < fall_angle_deg
    for k in ("imu_max_age_periods", "encoder_max_age_periods", "force_max_age_periods"):
        out[s + k] = (1.0, None)  # >= 1 period, <= 0.1 s (IMU) or 0.25 s
    for k in ("engage_samples", "hands_on_samples", "hands_off_samples", "standstill_samples"):
        out[s + k] = (1, None)  # integers >= 1 (hands_*: <= 0.5 s of samples)
    out[s + "standstill_speed"] = (0.0, None)  # m/s
    out["safety.grip.on_threshold"] = (POSITIVE, None)  # N
    out["safety.grip.off_threshold"] = (0.0, None)  # N, < on_threshold
    caps = {"v_max_forward": 1.0, "v_max_backward": 0.5, "accel_max": 2.0, "decel_max": 3.0,
            "yaw_rate_max": 1.6, "yaw_accel_max": 6.0}  # = safety.limits.WALK_LIMIT_CAPS
    out.update({f"safety.walk_limits.{k}": (POSITIVE, hi) for k, hi in caps.items()})
    return out


#: name -> (lo, hi), matched on the whole name or a dotted tail of it (``velocity.kp`` matches
#: ``cascade.velocity.kp``); ``node.name`` keys apply to that node only (the longest key wins).
NAME_RANGES = {
    # signed angles: offsets, balance points, initial values
    # plant_sim: a CoG offset inside the fall angle (twip_sim.sweep.FALL_DEG, the CLI's
    # --balance-point range); 100 deg was accepted and the robot started on the floor
    "balance_point_deg": (-below(30.0), below(30.0)),
    "devices.imu.pitch_offset_deg": (-360.0, 360.0),  # drivers/cores/imu.py: any finite
    "velocity.initial_psi_ref_deg": (-90.0, 90.0),  # cores/velocity.py
    # angle limits and gates
    "velocity.psi_ref_limit_deg": _pos(90.0),  # (0, 90]
    "outer_gate_deg": (0.0, below(90.0)),  # cores/cascade.py: [0, 90)
    "max_heading_error_deg": _pos(180.0),  # cores/steering.py: (0, 180]
    "floor_contact_deg": (POSITIVE, below(90.0)),  # twip_sim/plant.py: (0, 90)
    # voltage limits (cores: > 0; plant_sim's motor driver clamp: >= 0, twip_sim/_cfg.py)
    "motor_voltage_limit_v": _pos(MAX_VOLTAGE_V), "voltage_limit_v": _pos(MAX_VOLTAGE_V),
    "plant_sim.motor_voltage_limit_v": (0.0, MAX_VOLTAGE_V),
    # observer anti-windup weights (cores/balance.py, cores/steering.py: > 0)
    "aw_q": (POSITIVE, None), "aw_r": (POSITIVE, None),
    # the balance loop's catch (cores/balance.py)
    "balance.catch_threshold_deg": _pos(90.0), "balance.catch_offset_deg": (0.0, 10.0),
    "balance.catch_time_s": (0.0, 2.0),
    # cascade (cores/cascade.py, position.py, odometry.py)
    "pitch_to_accel_mps2": (POSITIVE, below(100.0)), "momentum_lever_m": (0.0, below(2.0)),
    "position.speed_limit_mps": _pos(10.0), "position.walk_speed_limit_mps": _pos(10.0),
    "position.walk_backward_limit_mps": _pos(10.0),
    "goto.hold_radius_m": _pos(1.0), "goto.arrive_radius_m": _pos(100.0),
    "position.max_walk_error_m": _pos(1000.0),
    "odometry.wheel_radius_m": _pos(1000.0), "odometry.track_width_m": _pos(1000.0),
    # plant_sim (twip_sim/_cfg.py: every number >= 0; plant.py)
    "integration_rate_hz": (1000.0, 1e6),  # MIN_INTEGRATION_RATE_HZ (issue 4)
    "imu.output_rate_hz": _pos(1e6),
    # quantization steps (twip_sim/sensors.py: > 0, the readings are divided by them)
    "imu.angle_lsb_deg": _pos(360.0), "imu.gyro_lsb_dps": _pos(2000.0),
    "imu.accel_lsb_mps2": (POSITIVE, None),
    "hand_push_fraction": (0.0, 1.0),  # a share of the grip force (plant.py)
    "imu.gyro_noise_density_dps_rthz": (0.0, None), "fsr.noise_counts": (0.0, None),
    "fsr.force_noise_rel": (0.0, None),
    # devices (twip_drivers/cores: encoder.py, force.py)
    "devices.encoder.counts_per_rev": (2, None),
    "devices.fsr.adc_full_scale": (POSITIVE, None), "devices.fsr.divider_ohm": _pos(1e9),
    "devices.fsr.ref_ohm": _pos(1e9), "devices.fsr.ref_force_n": _pos(1000.0),
    "devices.fsr.exponent": (POSITIVE, None), "devices.fsr.min_counts": (0.0, None),
    # serial backends (twip_drivers/serial/factory.py; declared by twip_drivers.nodes._bridge)
    "serial.baudrate": (1, None), "serial.retries": (0, None), "serial.max_timeouts": (1, None),
    # serial/factory.py: > 0 (the reopen and configure-retry intervals may be 0)
    "serial.response_timeout_s": _pos(60.0), "serial.read_budget_s": _pos(60.0),
    "serial.max_silence_s": _pos(60.0),
    "serial.pitch_sign": (-1, 1), "serial.yaw_sign": (-1, 1),  # and one of NAME_CHOICES
    **_design(), **_intent(), **_safety(),
}

#: name -> the values allowed, where a range cannot say it (a sign: -1 or 1, never 0)
NAME_CHOICES = {"serial.pitch_sign": (-1, 1), "serial.yaw_sign": (-1, 1)}


def choices_for(name: str, node: Optional[str] = None):
    """The values ``name`` may take (NAME_CHOICES), or None."""
    names = [name] if node is None else [f"{node}.{name}", name]
    hits = [k for k in NAME_CHOICES for n in names if n == k or n.endswith("." + k)]
    return NAME_CHOICES[max(hits, key=len)] if hits else None


def _table_hit(name: str, node: Optional[str]):
    names = [name] if node is None else [f"{node}.{name}", name]
    hits = [k for k in NAME_RANGES for n in names if n == k or n.endswith("." + k)]
    return max(hits, key=len) if hits else None


def has_name_range(name: str, node: Optional[str] = None) -> bool:
    """True if NAME_RANGES (not only a unit suffix) gives ``name`` its range."""
    return _table_hit(name, node) is not None


def range_for(name: str, node: Optional[str] = None):
    """(lo, hi) of parameter ``name`` (of node ``node``, if given): the table's entry, else the
    range of the longest unit suffix ``name`` ends with (``_rad_s`` before ``_s``), else
    (None, None). Either bound may be None (open)."""
    hit = _table_hit(name, node)
    if hit is not None:
        return NAME_RANGES[hit]
    found = [r for r in SUFFIX_RANGES if name.endswith(r[0])]
    if not found:
        return None, None
    _, lo, hi = max(found, key=lambda r: len(r[0]))
    return lo, hi


def interval(lo, hi) -> str:
    """The range as an interval: '[0.0, 24.0]', '(0.0, 24.0]' (> 0), '[0.0, 90.0)' (< 90),
    '[1.0, inf)' (no upper limit)."""
    a = "(0.0" if lo == POSITIVE else ("(-inf" if lo is None else f"[{lo!r}")
    if hi is None:
        b = "inf)"
    else:
        r = round(hi, 9)
        b = f"{float(r)!r})" if hi != r and below(r) == hi else f"{hi!r}]"
    return f"{a}, {b}"


def out_of_range(name: str, value, node: Optional[str] = None) -> Optional[str]:
    """Why a number ``value`` of ``name`` is outside its range, or None (also for values that
    are not numbers, and names with no range)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    lo, hi = range_for(name, node)
    if lo is None and hi is None:
        return None
    if math.isfinite(value) and (lo is None or lo <= value) and (hi is None or value <= hi):
        return None
    whose = "of this key" if _table_hit(name, node) else "of its unit"
    return f"{name}={value!r} is outside the range {interval(lo, hi)} {whose}"
