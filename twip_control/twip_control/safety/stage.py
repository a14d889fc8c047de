"""The safety stage of one control period: grip detection -> supervisor -> walk-command limits.

Why one composition: the supervisor node, the offline simulator and any test must run the same
cores in the same order with the same ages (sample time minus the stamp of the newest sample of
each input). This stage takes the raw per-period facts and returns the supervisor's decision and
the walk command (v_ff, yaw_rate_ff of cores/intent.py) that the cascade and steering may use.

Config section (all three sub-mappings validated, keys named on error)::

    safety:
      supervisor: {fall_angle_deg: 25.0, ...}     # SupervisorParams minus control_period
      grip: {on_threshold: 3.0, off_threshold: 1.5}
      walk_limits: {v_max_forward: 0.5, ...}       # WalkLimitParams
"""
from __future__ import annotations

import dataclasses
import math
from typing import Any, Mapping, Optional

from twip_control.safety.grip import GripDetector, GripParams
from twip_control.safety.limits import WalkLimiter, WalkLimitParams
from twip_control.safety.params import ParamError
from twip_control.safety.supervisor import (
    SafetySupervisor, SupervisorInput, SupervisorOutput, SupervisorParams)

SECTIONS = ("supervisor", "grip", "walk_limits")


@dataclasses.dataclass(frozen=True)
class SafetyDecision:
    out: SupervisorOutput
    v_ff: float  # limited forward speed command, m/s
    yaw_rate_ff: float  # limited yaw-rate command, rad/s
    hands_on: bool  # the grip detector's flag this period (before confirmation)
    ages: tuple  # (imu, encoder, force) ages in s, as the supervisor saw them


def _age(t: float, stamp: Optional[float]) -> float:
    return math.inf if stamp is None else t - stamp


class SafetyStage:
    def __init__(self, supervisor: SupervisorParams, grip: GripParams,
                 walk_limits: WalkLimitParams):
        self.supervisor = SafetySupervisor(supervisor)
        self.grip = GripDetector(grip)
        self.limiter = WalkLimiter(walk_limits)
        self.dt = supervisor.control_period

    @classmethod
    def from_params(cls, params: Mapping[str, Any], control_period: float) -> "SafetyStage":
        if not isinstance(params, Mapping):
            raise ParamError(f"safety: parameters must be a mapping, got {params!r}")
        unknown = sorted(set(params) - set(SECTIONS))
        if unknown:
            raise ParamError(f"safety.{unknown[0]}: unknown section; known: {list(SECTIONS)}")
        missing = [s for s in SECTIONS if s not in params]
        if missing:
            raise ParamError(f"safety.{missing[0]}: missing section")
        sup = dict(params["supervisor"])
        if "control_period" in sup:
            raise ParamError("safety.supervisor.control_period: set by the control rate, "
                             "not here")
        return cls(SupervisorParams.from_mapping({**sup, "control_period": control_period}),
                   GripParams.from_mapping(params["grip"]),
                   WalkLimitParams.from_mapping(params["walk_limits"]))

    def step(self, t: float, pitch: Optional[float], imu_stamp: Optional[float],
             encoder_stamp: Optional[float], force_stamp: Optional[float], f_left: float,
             f_right: float, v_ff: float, yaw_rate_ff: float, estop: bool = False,
             hardware_estop: bool = False, arm_request: bool = False, reset_request: bool = False,
             disarm_request: bool = False, speed: Optional[float] = None) -> SafetyDecision:
        """Stamps in seconds on the same clock as ``t`` (None: never received); force_stamp is
        the older of the two grips' stamps."""
        hands = self.grip.update(f_left, f_right)
        ages = (_age(t, imu_stamp), _age(t, encoder_stamp), _age(t, force_stamp))
        out = self.supervisor.step(SupervisorInput(
            t=t, pitch=pitch, imu_age=ages[0], encoder_age=ages[1], force_age=ages[2],
            hands_on=hands, estop=estop, hardware_estop=hardware_estop,
            arm_request=arm_request, reset_request=reset_request,
            disarm_request=disarm_request, speed=speed))
        if out.motors_enabled and out.outer_loops_enabled:
            v, w = self.limiter.step(v_ff, yaw_rate_ff, self.dt, out.speed_scale,
                                     out.stop_request)
        else:
            self.limiter.reset()  # no outer loops or no motors: the walk command is void
            v, w = 0.0, 0.0
        return SafetyDecision(out, v, w, hands, ages)


def check_walk_limits_cover_intent(limits: WalkLimitParams, intent: Mapping[str, Any]) -> None:
    """The supervisor's stop ramp starts from its limiter's copy of the walk command, so its
    limits must not be tighter than the intent core's (config/control.yaml ``intent``), else
    the command would jump down when a stop begins. Raises ParamError naming both keys."""
    pairs = (("v_max_forward", limits.v_max_forward, "walk_speed_limit_mps",
              float(intent["walk_speed_limit_mps"])),
             ("v_max_backward", limits.v_max_backward, "walk_backward_limit_mps",
              float(intent["walk_backward_limit_mps"])),
             ("yaw_rate_max", limits.yaw_rate_max, "max_turn_rate_dps",
              math.radians(float(intent["max_turn_rate_dps"]))),
             ("decel_max", limits.decel_max, "walk_decel_mps2",
              float(intent["walk_decel_mps2"])),
             # the slews too: a limiter slower than the command lags it, and a stop then
             # starts from the lagging copy (a go-to turn's rate jumped, even upwards)
             ("accel_max", limits.accel_max, "walk_accel_mps2",
              float(intent["walk_accel_mps2"])),
             ("yaw_accel_max", limits.yaw_accel_max, "turn_accel_dps2",
              math.radians(float(intent["turn_accel_dps2"]))),
             # go-to mode: its commands are followed in balancing/holding too (a stop ramps
             # down from the limiter's copy of them, which its limits must not clip)
             ("v_max_forward", limits.v_max_forward, "goto.max_speed_mps",
              float(intent["goto"]["max_speed_mps"])),
             # go-to backs up to a goal it passed, at up to its speed limit (cores/goto.py)
             ("v_max_backward", limits.v_max_backward, "goto.max_speed_mps",
              float(intent["goto"]["max_speed_mps"])),
             ("yaw_rate_max", limits.yaw_rate_max, "goto.max_turn_rate_dps",
              math.radians(float(intent["goto"]["max_turn_rate_dps"]))),
             ("accel_max", limits.accel_max, "goto.max_accel_mps2",
              float(intent["goto"]["max_accel_mps2"])),
             ("decel_max", limits.decel_max, "goto.max_accel_mps2",
              float(intent["goto"]["max_accel_mps2"])),
             ("yaw_accel_max", limits.yaw_accel_max, "goto.max_turn_accel_dps2",
              math.radians(float(intent["goto"]["max_turn_accel_dps2"]))))
    for mine, v, theirs, w in pairs:
        if v < w * (1.0 - 1e-9):
            raise ParamError(f"safety.walk_limits.{mine}={v!r} is below the intent's "
                             f"{theirs} ({w:.6g} in SI units, config/control.yaml): the stop "
                             "ramp would start below the walk command")
