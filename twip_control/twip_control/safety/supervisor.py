"""The safety supervisor: one state machine that decides, every control period, whether the
motors may run, whether the outer loops may run, and whether the walk command must stop.

Why one explicit machine: a person leans on this robot. Fall, stale sensors, e-stop and the
hands leaving the handrail all have one defined answer each (docs/safety.md), the answers are
prioritised in one place, and every transition carries its reason so the bag of a run explains
itself. For an inverted pendulum, motors off means falling: the normal protective stop is a
*controlled* stop that keeps balancing (IEC 60204-1 category 2, ISO 13482 6.2.3); motors go off
(category 0) only when balancing is impossible (fallen, no valid attitude, or the motor
controller's hardware e-stop has cut them already).

States::

    idle --arm--> armed --upright N samples--> balancing --hands on--> walking
    walking --hands off--> holding --hands on--> walking
    any motors-on state --e-stop / stale encoders--> protective_stop (category 2, balancing)
    any motors-on state --stale IMU / hardware e-stop--> protective_stop (category 0, motors off)
    any motors-on state, and armed --|pitch| > fall angle--> fallen (motors off)
    protective_stop(0) --|pitch| > fall angle--> fallen (the unpowered robot tipped over)
    fallen / protective_stop(0) --reset--> idle;  protective_stop(2) --reset--> holding

Pure core: no rclpy, no clock. The caller passes sample time, ages and flags (SupervisorInput).
"""
from __future__ import annotations

import dataclasses
import enum
import math
from typing import Any, Mapping, Optional

from twip_control.safety.params import (ParamError, at_most, count, from_mapping, non_negative,
                                         positive)


class State(str, enum.Enum):
    IDLE = "idle"
    ARMED = "armed"
    BALANCING = "balancing"
    WALKING = "walking"
    HOLDING = "holding"
    PROTECTIVE_STOP = "protective_stop"
    FALLEN = "fallen"


STOP_POWER_OFF = 0  # IEC 60204-1 category 0: motors off
STOP_CONTROLLED = 2  # category 2: controlled stop, power kept, standstill held

_PREFIX = "supervisor."


# Upper bounds of the thresholds: beyond them a rule no longer protects (a stale-IMU limit of
# seconds, a fall angle past any catch), so such a value is refused, not run.
MAX_FALL_ANGLE_DEG = 45.0
MAX_ENGAGE_ANGLE_DEG = 10.0
MAX_IMU_AGE_S = 0.1  # issue 6: stale IMU (3 control periods, 75 ms at 40 Hz): motors off
MAX_INPUT_AGE_S = 0.25  # encoders, force sensors
MAX_GRIP_CONFIRM_S = 0.5  # hands on / off confirmation


@dataclasses.dataclass(frozen=True)
class SupervisorParams:
    """Every threshold of the supervisor. Angles in degrees (as people configure them)."""

    control_period: float  # s; required: the paper's Arduino Due ran at 0.025 s (Section 2)
    fall_angle_deg: float = 25.0  # |pitch| beyond this: fallen (issue 6)
    engage_angle_deg: float = 5.0  # re-arm hysteresis: balance only once upright within this
    engage_samples: int = 5  # ... for this many consecutive samples
    imu_max_age_periods: float = 3.0  # IMU older than this many periods: motors off (issue 6)
    encoder_max_age_periods: float = 3.0  # encoders older: outer loops off, controlled stop
    force_max_age_periods: float = 3.0  # force sensors older: treated as hands off
    hands_on_samples: int = 2  # grip confirmation before walking
    hands_off_samples: int = 4  # release confirmation before the controlled stop
    standstill_speed: float = 0.02  # m/s: below this the robot counts as standing still
    standstill_samples: int = 8

    def __post_init__(self):
        p = _PREFIX
        positive(p, "control_period", self.control_period)
        fall = at_most(p, "fall_angle_deg", positive(p, "fall_angle_deg", self.fall_angle_deg),
                       MAX_FALL_ANGLE_DEG, "no catch is possible from further over; issue 6: 25")
        engage = at_most(p, "engage_angle_deg",
                         positive(p, "engage_angle_deg", self.engage_angle_deg),
                         MAX_ENGAGE_ANGLE_DEG, "balance starts only from near upright")
        if engage >= fall:
            raise ParamError(f"{p}engage_angle_deg={self.engage_angle_deg!r}: must be below "
                             f"fall_angle_deg={self.fall_angle_deg!r} (re-arm hysteresis)")
        count(p, "engage_samples", self.engage_samples)
        for key, max_s in (("imu_max_age_periods", MAX_IMU_AGE_S),
                           ("encoder_max_age_periods", MAX_INPUT_AGE_S),
                           ("force_max_age_periods", MAX_INPUT_AGE_S)):
            if positive(p, key, getattr(self, key)) < 1.0:
                raise ParamError(f"{p}{key}={getattr(self, key)!r}: must be >= 1 period")
            at_most(p, key, getattr(self, key), max_s / self.control_period,
                    f"{max_s:g} s at the control period {self.control_period:g} s")
        for key in ("hands_on_samples", "hands_off_samples"):
            count(p, key, getattr(self, key))
            at_most(p, key, getattr(self, key),
                    math.floor(MAX_GRIP_CONFIRM_S / self.control_period + 1e-9),
                    f"{MAX_GRIP_CONFIRM_S:g} s of confirmation at the control period")
        non_negative(p, "standstill_speed", self.standstill_speed)
        count(p, "standstill_samples", self.standstill_samples)

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> "SupervisorParams":
        return from_mapping(cls, values, _PREFIX)

    @property
    def imu_max_age(self) -> float:
        return self.imu_max_age_periods * self.control_period

    @property
    def encoder_max_age(self) -> float:
        return self.encoder_max_age_periods * self.control_period

    @property
    def force_max_age(self) -> float:
        return self.force_max_age_periods * self.control_period


@dataclasses.dataclass(frozen=True)
class SupervisorInput:
    """What the supervisor sees in one control period (sample time t, seconds)."""

    t: float
    pitch: Optional[float]  # rad, REP 103 (+ leaning forward); None: no IMU sample yet
    imu_age: float  # s since the stamp of the newest IMU sample (math.inf: none)
    encoder_age: float  # s, newest encoder sample
    force_age: float  # s, newest handrail force sample (both grips)
    hands_on: bool  # grip detected from the forces (GripDetector)
    estop: bool = False  # e-stop asserted (level, not edge)
    # the motor controller's own e-stop input (the MCU's status bit 2, docs/protocol.md): its
    # outputs are already zero, whatever is commanded; a level
    hardware_estop: bool = False
    arm_request: bool = False
    reset_request: bool = False
    disarm_request: bool = False
    speed: Optional[float] = None  # measured forward speed m/s (standstill monitoring)


@dataclasses.dataclass(frozen=True)
class Transition:
    t: float
    from_state: State
    to_state: State
    reason: str


@dataclasses.dataclass(frozen=True)
class SupervisorOutput:
    state: State
    motors_enabled: bool  # the balance loop may drive the motors; False: zero voltage
    outer_loops_enabled: bool  # velocity / position / steering loops may run (need encoders)
    speed_scale: float  # 0..1, scales the walk command limits (1 while the motors are on
    #                     outside a protective stop, 0 otherwise)
    stop_request: bool  # ramp the walk command to zero at the decel limit (a protective stop,
    #                     or motors off); else the limiter follows the walk command in every
    #                     motors-on state: the loops follow the intent in balancing and holding
    #                     too (a slow walk on grips of 2-3 N, a go-to goal), so a stop must ramp
    #                     down from that command, not from 0
    stop_category: Optional[int]  # STOP_POWER_OFF / STOP_CONTROLLED while stopped for a fault
    standstill: bool  # |speed| below standstill_speed for standstill_samples
    reason: str  # why the machine is in this state
    transitions: tuple  # Transition(s) taken in this period (log them)
    refused: str  # why a request of this period was refused ("" if none)

    def as_dict(self) -> dict:
        """Flat str/number/bool values for /diagnostics key-values and the bag."""
        return {
            "state": self.state.value, "motors_enabled": self.motors_enabled,
            "outer_loops_enabled": self.outer_loops_enabled, "speed_scale": self.speed_scale,
            "stop_request": self.stop_request,
            "stop_category": -1 if self.stop_category is None else self.stop_category,
            "standstill": self.standstill, "reason": self.reason, "refused": self.refused,
            "transitions": "; ".join(f"{tr.from_state.value}->{tr.to_state.value}: {tr.reason}"
                                     for tr in self.transitions),
        }


def _which_estop(u: SupervisorInput) -> str:
    """The e-stop(s) asserted in ``u``, as a refusal or a reason names them."""
    both = u.estop and u.hardware_estop
    return ("e-stop and hardware e-stop" if both else
            "hardware e-stop (the motor controller's e-stop input)" if u.hardware_estop
            else "e-stop")


_MOTORS_ON = {State.BALANCING, State.WALKING, State.HOLDING, State.PROTECTIVE_STOP}


class SafetySupervisor:
    """The state machine; call :meth:`step` once per control period."""

    def __init__(self, params: SupervisorParams):
        if not isinstance(params, SupervisorParams):
            raise ParamError(f"{_PREFIX}params={params!r}: expected SupervisorParams")
        self.p = params
        self._fall = math.radians(params.fall_angle_deg)
        self._engage = math.radians(params.engage_angle_deg)
        self.state = State.IDLE
        self.stop_category: Optional[int] = None
        self.reason = "start-up"
        self.transitions_total = 0
        self._engage_count = 0
        self._on_count = 0
        self._off_count = 0
        self._still_count = 0
        self._trans: list = []

    # ------------------------------------------------------------------ helpers
    def _go(self, t: float, state: State, reason: str, category: Optional[int] = None):
        self._trans.append(Transition(t, self.state, state, reason))
        self.transitions_total += 1
        self.state, self.reason, self.stop_category = state, reason, category
        # confirmations count within a state: hands already on while engaging must be
        # confirmed again before the robot walks off
        self._engage_count = self._on_count = self._off_count = 0

    @staticmethod
    def _fresh(age: float, limit: float) -> bool:
        return isinstance(age, (int, float)) and math.isfinite(age) and age <= limit + 1e-9

    # ------------------------------------------------------------------ the machine
    def step(self, u: SupervisorInput) -> SupervisorOutput:
        p = self.p
        self._trans = []
        refused = ""
        taken = set()  # the requests a branch below answered (carried out or refused)
        pitch_ok = isinstance(u.pitch, (int, float)) and math.isfinite(u.pitch)
        imu_fresh = pitch_ok and self._fresh(u.imu_age, p.imu_max_age)
        enc_fresh = self._fresh(u.encoder_age, p.encoder_max_age)
        force_fresh = self._fresh(u.force_age, p.force_max_age)
        hands = bool(u.hands_on) and force_fresh  # stale forces: hands off
        if hands:
            self._on_count, self._off_count = self._on_count + 1, 0
        else:
            self._on_count, self._off_count = 0, self._off_count + 1
        spd = u.speed
        if isinstance(spd, (int, float)) and math.isfinite(spd) and abs(spd) < p.standstill_speed:
            self._still_count += 1
        else:
            self._still_count = 0
        s, t = self.state, u.t

        if self._motors_on():
            if pitch_ok and abs(u.pitch) > self._fall:
                self._go(t, State.FALLEN, f"fall: |pitch| {math.degrees(abs(u.pitch)):.1f} deg "
                         f"> fall_angle_deg {p.fall_angle_deg:g}", STOP_POWER_OFF)
            elif u.hardware_estop:
                # the H-bridges are off already: the robot is not balanced any more, so the
                # machine must not go on as if it were (the loops would wind up on voltage
                # that is not applied and pass it at once when the input is released)
                self._go(t, State.PROTECTIVE_STOP, "hardware e-stop: the motor controller's "
                         "e-stop input cut the motors", STOP_POWER_OFF)
            elif not imu_fresh:
                why = (f"no valid pitch ({u.pitch!r})" if not pitch_ok else
                       f"IMU age {u.imu_age * 1e3:.0f} ms > {p.imu_max_age * 1e3:.0f} ms")
                self._go(t, State.PROTECTIVE_STOP, f"stale IMU: {why}: motors off",
                         STOP_POWER_OFF)
            elif u.estop and self.state is not State.PROTECTIVE_STOP:
                self._go(t, State.PROTECTIVE_STOP, "e-stop: controlled stop, balancing",
                         STOP_CONTROLLED)
            elif not enc_fresh and self.state is not State.PROTECTIVE_STOP:
                self._go(t, State.PROTECTIVE_STOP,
                         f"stale encoders: age {u.encoder_age * 1e3:.0f} ms > "
                         f"{p.encoder_max_age * 1e3:.0f} ms: balance only, stopping",
                         STOP_CONTROLLED)
            elif s is State.BALANCING and self._on_count >= p.hands_on_samples:
                self._go(t, State.WALKING, f"hands on for {self._on_count} samples")
            elif s is State.WALKING and self._off_count >= p.hands_off_samples:
                why = "force sensors stale" if not force_fresh else "hands off"
                self._go(t, State.HOLDING, f"{why} for {self._off_count} samples: "
                         "controlled stop, then hold")
            elif s is State.HOLDING and self._on_count >= p.hands_on_samples:
                self._go(t, State.WALKING, f"hands on for {self._on_count} samples")
            elif s is State.PROTECTIVE_STOP and u.reset_request:
                taken.add("reset")
                if u.estop or u.hardware_estop:
                    refused = f"reset refused: {_which_estop(u)} still asserted"
                elif not enc_fresh:
                    refused = "reset refused: encoders still stale"
                else:
                    self._go(t, State.HOLDING, "reset: fault cleared, holding position")
            elif u.disarm_request:
                taken.add("disarm")
                # no software path turns the motors off under a balancing robot: it would drop
                # onto the user; powering down is the hardware stop's (docs/safety.md)
                refused = (f"disarm refused in state {s.value}: motors off would drop the "
                           "balancing robot; to power down, support the robot and use the "
                           "motor driver's hardware stop")
            elif u.arm_request:
                taken.add("arm")
                refused = f"arm refused in state {s.value}: already engaged"
        elif s in (State.FALLEN, State.PROTECTIVE_STOP):  # latched, motors off
            if s is State.PROTECTIVE_STOP and imu_fresh and abs(u.pitch) > self._fall:
                # unpowered (a hardware e-stop, a stale-IMU stop) the robot tips over: say
                # so, so that the bag explains where it ended; the reset is the same
                self._go(t, State.FALLEN, f"fall with the motors off ({self.reason}): |pitch| "
                         f"{math.degrees(abs(u.pitch)):.1f} deg > fall_angle_deg "
                         f"{p.fall_angle_deg:g}", STOP_POWER_OFF)
            elif u.reset_request:
                taken.add("reset")
                if u.estop or u.hardware_estop:
                    refused = f"reset refused: {_which_estop(u)} still asserted"
                else:
                    self._go(t, State.IDLE, f"reset after {s.value}: motors off, arm to restart")
            elif u.arm_request:
                taken.add("arm")
                refused = f"arm refused: {s.value} is latched until reset"
        elif s is State.IDLE:
            if u.arm_request:
                taken.add("arm")
                if u.estop or u.hardware_estop:
                    refused = f"arm refused: {_which_estop(u)} asserted"
                elif not imu_fresh:
                    refused = "arm refused: no fresh IMU sample"
                elif not enc_fresh:
                    refused = "arm refused: no fresh encoder sample"
                elif abs(u.pitch) > self._fall:
                    refused = (f"arm refused: |pitch| {math.degrees(abs(u.pitch)):.1f} deg > "
                               f"fall_angle_deg {p.fall_angle_deg:g}: stand the robot up first")
                else:
                    self._go(t, State.ARMED, "arm request")
        elif s is State.ARMED:
            if pitch_ok and abs(u.pitch) > self._fall:  # an armed robot can fall too (a
                # simulation's auto_arm passes voltage before engaging): latched like any fall
                self._go(t, State.FALLEN, f"fall while armed: |pitch| "
                         f"{math.degrees(abs(u.pitch)):.1f} deg > fall_angle_deg "
                         f"{p.fall_angle_deg:g}", STOP_POWER_OFF)
            elif u.estop or u.hardware_estop:
                self._go(t, State.IDLE, f"{_which_estop(u)} while armed")
            elif u.disarm_request:
                taken.add("disarm")
                self._go(t, State.IDLE, "disarm request")
            elif imu_fresh and enc_fresh and abs(u.pitch) <= self._engage:
                self._engage_count += 1
                if self._engage_count >= p.engage_samples:
                    self._go(t, State.BALANCING,
                             f"upright within engage_angle_deg {p.engage_angle_deg:g} for "
                             f"{p.engage_samples} samples")
            else:
                self._engage_count = 0
        # a request no branch answered (it has no meaning in this state, or a rule of higher
        # priority acted in this sample) is said, never dropped without a word
        ignored = [n for n, asked in (("arm", u.arm_request), ("reset", u.reset_request),
                                      ("disarm", u.disarm_request)) if asked and n not in taken]
        if ignored:
            first = (f" ({self._trans[-1].from_state.value} -> {self._trans[-1].to_state.value}"
                     " first)" if self._trans else "")
            note = f"{' and '.join(ignored)} request not acted on in state {s.value}{first}"
            refused = f"{refused}; {note}" if refused else note
        return self._output(enc_fresh, refused)

    def _motors_on(self) -> bool:
        return self.state in _MOTORS_ON and self.stop_category != STOP_POWER_OFF

    def _output(self, enc_fresh: bool, refused: str) -> SupervisorOutput:
        s = self.state
        motors = self._motors_on()
        stopping = s is State.PROTECTIVE_STOP or not motors
        return SupervisorOutput(
            state=s,
            motors_enabled=motors,
            outer_loops_enabled=motors and enc_fresh,
            speed_scale=0.0 if stopping else 1.0,
            stop_request=stopping,
            stop_category=self.stop_category,
            standstill=self._still_count >= self.p.standstill_samples,
            reason=self.reason,
            transitions=tuple(self._trans),
            refused=refused,
        )
