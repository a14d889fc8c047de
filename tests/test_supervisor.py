"""Safety supervisor: each rule of docs/safety.md has a test here that fails without the rule."""
import math
import re

import pytest

from twip_control.safety import (
    STOP_CONTROLLED, STOP_POWER_OFF, ParamError, SafetySupervisor, State, SupervisorInput,
    SupervisorParams)

T = 0.025
DEG = math.pi / 180


class Rig:
    """Drives a supervisor with fresh, upright, hands-off inputs unless told otherwise."""

    def __init__(self, **params):
        self.sup = SafetySupervisor(SupervisorParams(control_period=T, **params))
        self.k = 0
        self.log = []

    def step(self, **kw):
        base = dict(t=self.k * T, pitch=0.0, imu_age=0.0, encoder_age=0.0, force_age=0.0,
                    hands_on=False)
        base.update(kw)
        out = self.sup.step(SupervisorInput(**base))
        self.log += out.transitions
        self.k += 1
        return out

    def steps(self, n, **kw):
        for _ in range(n):
            out = self.step(**kw)
        return out

    def to(self, state):
        """Bring the machine to ``state`` through the normal path."""
        self.step(arm_request=True)
        self.steps(5)
        assert self.sup.state is State.BALANCING
        if state is State.BALANCING:
            return
        self.steps(2, hands_on=True)
        assert self.sup.state is State.WALKING
        if state is State.WALKING:
            return
        self.steps(4, hands_on=False)
        assert self.sup.state is State.HOLDING


# ------------------------------------------------------------------ parameters
@pytest.mark.parametrize("key,value", [
    ("fall_angle_deg", float("nan")), ("fall_angle_deg", 95.0), ("engage_angle_deg", 25.0),
    ("engage_samples", 0), ("imu_max_age_periods", 0.5), ("hands_off_samples", 1.5),
    ("standstill_speed", -1.0), ("encoder_max_age_periods", "3")])
def test_bad_parameter_is_refused_naming_the_key(key, value):
    with pytest.raises(ParamError, match=key):
        SupervisorParams(control_period=T, **{key: value})


def test_unknown_or_missing_key_is_refused():
    with pytest.raises(ParamError, match="fall_angel_deg"):
        SupervisorParams.from_mapping({"control_period": T, "fall_angel_deg": 20.0})
    with pytest.raises(ParamError, match="control_period"):
        SupervisorParams.from_mapping({"fall_angle_deg": 20.0})
    p = SupervisorParams.from_mapping({"control_period": T, "fall_angle_deg": 20.0})
    assert p.fall_angle_deg == 20.0 and p.imu_max_age == pytest.approx(3 * T)


# ------------------------------------------------------------------ arming and engage hysteresis
def test_starts_idle_with_motors_off_and_arm_needs_fresh_sensors():
    r = Rig()
    out = r.step()
    assert out.state is State.IDLE and not out.motors_enabled
    out = r.step(arm_request=True, imu_age=math.inf)
    assert out.state is State.IDLE and "IMU" in out.refused
    out = r.step(arm_request=True, encoder_age=1.0)
    assert out.state is State.IDLE and "encoder" in out.refused
    out = r.step(arm_request=True, estop=True)
    assert out.state is State.IDLE and "e-stop" in out.refused
    out = r.step(arm_request=True)
    assert out.state is State.ARMED and not out.motors_enabled


def test_engage_only_upright_for_n_consecutive_samples():
    r = Rig(engage_angle_deg=5.0, engage_samples=5)
    r.step(arm_request=True)
    out = r.steps(50, pitch=10 * DEG)  # within the fall angle, outside the engage angle
    assert out.state is State.ARMED and not out.motors_enabled
    r.steps(4, pitch=3 * DEG)
    r.step(pitch=6 * DEG)  # one sample outside restarts the count
    out = r.steps(4, pitch=3 * DEG)
    assert out.state is State.ARMED
    out = r.step(pitch=-3 * DEG)
    assert out.state is State.BALANCING and out.motors_enabled and out.outer_loops_enabled
    # the loops may follow the intent in balancing (a slow walk, a go-to): so does the limiter
    assert out.speed_scale == 1.0 and not out.stop_request


def test_disarm_from_armed_but_refused_while_balancing():
    r = Rig()
    r.step(arm_request=True)
    assert r.step(disarm_request=True).state is State.IDLE
    r.to(State.BALANCING)
    out = r.step(disarm_request=True)
    assert out.state is State.BALANCING and out.motors_enabled
    # the refusal says what does power the robot down (waiting for standstill would not)
    assert out.refused.startswith("disarm refused in state balancing") and \
        "hardware stop" in out.refused
    r.to(State.HOLDING)
    assert "disarm refused in state holding" in r.step(disarm_request=True).refused
    assert r.step(arm_request=True).refused == "arm refused in state holding: already engaged"
    # every motors-on state (docs/safety.md rule 9): walking and the category-2 stop too, and
    # holding at standstill
    r = Rig()
    r.to(State.WALKING)
    out = r.step(disarm_request=True, hands_on=True)
    assert out.state is State.WALKING and out.motors_enabled and "walking" in out.refused
    r = Rig()
    r.to(State.HOLDING)
    r.steps(10, speed=0.0)  # at standstill
    out = r.step(disarm_request=True, speed=0.0)
    assert out.state is State.HOLDING and out.motors_enabled and "holding" in out.refused
    r.step(estop=True)
    out = r.step(estop=True, disarm_request=True)
    assert out.state is State.PROTECTIVE_STOP and out.motors_enabled
    assert "disarm refused in state protective_stop" in out.refused


# ------------------------------------------------------------------ fall
def test_fall_turns_motors_off_and_latches_until_reset():
    r = Rig()
    r.to(State.WALKING)
    out = r.step(pitch=26 * DEG, hands_on=True)
    assert out.state is State.FALLEN and not out.motors_enabled
    assert out.stop_category == STOP_POWER_OFF and "fall" in out.reason
    out = r.steps(100, pitch=0.0, hands_on=True, arm_request=True)
    assert out.state is State.FALLEN and not out.motors_enabled and "latched" in out.refused
    out = r.step(reset_request=True)
    assert out.state is State.IDLE and not out.motors_enabled


def test_fall_threshold_is_the_parameter_and_sign_does_not_matter():
    r = Rig(fall_angle_deg=30.0)
    r.to(State.BALANCING)
    assert r.step(pitch=-26 * DEG).state is State.BALANCING
    assert r.step(pitch=-31 * DEG).state is State.FALLEN


def test_rearm_after_fall_has_hysteresis():
    r = Rig(fall_angle_deg=25.0, engage_angle_deg=5.0, engage_samples=5)
    r.to(State.BALANCING)
    r.step(pitch=30 * DEG)
    r.step(reset_request=True)
    r.step(arm_request=True, pitch=20 * DEG)
    out = r.steps(40, pitch=20 * DEG)  # below the fall angle is not enough to balance again
    assert out.state is State.ARMED and not out.motors_enabled
    out = r.steps(5, pitch=1 * DEG)
    assert out.state is State.BALANCING


def test_fall_has_priority_over_estop_and_stale_encoders():
    r = Rig()
    r.to(State.WALKING)
    out = r.step(pitch=40 * DEG, estop=True, encoder_age=1.0)
    assert out.state is State.FALLEN and not out.motors_enabled


def test_fall_detected_in_protective_stop_too():
    r = Rig()
    r.to(State.WALKING)
    r.step(estop=True)
    assert r.step(estop=True, pitch=30 * DEG).state is State.FALLEN


# ------------------------------------------------------------------ stale IMU
def test_stale_imu_turns_motors_off_after_three_periods():
    r = Rig()
    r.to(State.WALKING)
    out = r.step(imu_age=3 * T, hands_on=True)  # exactly 3 periods: still fresh
    assert out.state is State.WALKING and out.motors_enabled
    out = r.step(imu_age=3 * T + 1e-3, hands_on=True)
    assert out.state is State.PROTECTIVE_STOP and not out.motors_enabled
    assert out.stop_category == STOP_POWER_OFF and "stale IMU" in out.reason
    out = r.steps(10, hands_on=True)  # fresh again: stays latched, motors off
    assert out.state is State.PROTECTIVE_STOP and not out.motors_enabled
    assert r.step(reset_request=True).state is State.IDLE


@pytest.mark.parametrize("pitch", [None, float("nan"), float("inf")])
def test_invalid_pitch_counts_as_stale_imu(pitch):
    r = Rig()
    r.to(State.BALANCING)
    out = r.step(pitch=pitch)
    assert out.state is State.PROTECTIVE_STOP and not out.motors_enabled
    assert out.stop_category == 0  # docs/safety.md rule 3: category 0, latched
    for _ in range(5):  # a valid pitch again does not turn the motors back on
        out = r.step()
        assert out.state is State.PROTECTIVE_STOP and not out.motors_enabled


# ------------------------------------------------------------------ stale encoders
def test_stale_encoders_degraded_balance_without_outer_loops_then_reset():
    r = Rig()
    r.to(State.WALKING)
    out = r.step(encoder_age=4 * T, hands_on=True)
    assert out.state is State.PROTECTIVE_STOP and out.stop_category == STOP_CONTROLLED
    assert out.motors_enabled and not out.outer_loops_enabled
    assert out.stop_request and out.speed_scale == 0.0 and "encoders" in out.reason
    out = r.step(encoder_age=5 * T, reset_request=True)
    assert out.state is State.PROTECTIVE_STOP and "encoders" in out.refused
    out = r.step()  # encoders back: outer loops may hold the position again
    assert out.motors_enabled and out.outer_loops_enabled
    out = r.step(reset_request=True)
    assert out.state is State.HOLDING and out.motors_enabled


# ------------------------------------------------------------------ hands and forces
def test_hands_on_starts_walking_after_confirmation():
    r = Rig(hands_on_samples=3)
    r.to(State.BALANCING)
    r.steps(2, hands_on=True)
    assert r.sup.state is State.BALANCING
    out = r.step(hands_on=True)
    assert out.state is State.WALKING and out.speed_scale == 1.0 and not out.stop_request


def test_hands_on_before_engaging_must_be_confirmed_again_after():
    r = Rig(hands_on_samples=2, engage_samples=5)
    r.step(arm_request=True, hands_on=True)
    out = r.steps(5, hands_on=True)
    assert out.state is State.BALANCING
    out = r.step(hands_on=True)
    assert out.state is State.BALANCING  # not walking off at the first balanced sample
    assert r.step(hands_on=True).state is State.WALKING


def test_hands_off_controlled_stop_while_balancing_then_walk_again():
    r = Rig(hands_off_samples=4)
    r.to(State.WALKING)
    out = r.steps(3, hands_on=False)
    assert out.state is State.WALKING
    out = r.step(hands_on=False)
    assert out.state is State.HOLDING and out.motors_enabled and out.outer_loops_enabled
    # the intent itself brings the command to 0 (hands off): the limiter follows it
    assert not out.stop_request and out.speed_scale == 1.0 and out.stop_category is None
    out = r.steps(2, hands_on=True)
    assert out.state is State.WALKING


def test_stale_force_sensors_count_as_hands_off():
    r = Rig()
    r.to(State.WALKING)
    out = r.steps(4, hands_on=True, force_age=4 * T)
    assert out.state is State.HOLDING and "stale" in out.reason
    out = r.steps(10, hands_on=True, force_age=4 * T)
    assert out.state is State.HOLDING  # no walking on stale forces


def test_standstill_reported_after_n_slow_samples():
    r = Rig(standstill_speed=0.02, standstill_samples=3)
    r.to(State.HOLDING)
    assert not r.steps(2, speed=0.01).standstill
    assert r.step(speed=0.01).standstill
    assert not r.step(speed=0.2).standstill
    assert not r.step(speed=None).standstill


# ------------------------------------------------------------------ e-stop
def test_estop_is_a_controlled_stop_that_keeps_balancing_and_needs_release_and_reset():
    r = Rig()
    r.to(State.WALKING)
    out = r.step(estop=True, hands_on=True)
    assert out.state is State.PROTECTIVE_STOP and out.stop_category == STOP_CONTROLLED
    assert out.motors_enabled and out.stop_request and out.speed_scale == 0.0
    out = r.step(estop=True, reset_request=True, hands_on=True)
    assert out.state is State.PROTECTIVE_STOP and "e-stop" in out.refused
    out = r.steps(20, hands_on=True)  # released but not reset: still stopped
    assert out.state is State.PROTECTIVE_STOP
    assert r.step(reset_request=True).state is State.HOLDING


def test_estop_while_armed_disarms():
    r = Rig()
    r.step(arm_request=True)
    assert r.step(estop=True).state is State.IDLE


@pytest.mark.parametrize("start", [State.WALKING, State.HOLDING, State.PROTECTIVE_STOP])
def test_hardware_estop_stops_with_the_motors_off_and_needs_release_and_reset(start):
    """The MCU's e-stop input has cut the H-bridges: the machine must say so (motors off: the
    mixer sends 0 V and the loops hold) rather than balance on voltage that is not applied;
    also from a software e-stop's controlled stop."""
    r = Rig()
    r.to(State.HOLDING if start is State.PROTECTIVE_STOP else start)
    if start is State.PROTECTIVE_STOP:
        assert r.step(estop=True).stop_category == STOP_CONTROLLED
    out = r.step(hardware_estop=True, hands_on=True)
    assert out.state is State.PROTECTIVE_STOP and out.stop_category == STOP_POWER_OFF
    assert not out.motors_enabled and not out.outer_loops_enabled and out.stop_request
    assert "hardware e-stop" in out.reason
    out = r.step(hardware_estop=True, reset_request=True)
    assert out.state is State.PROTECTIVE_STOP and "hardware e-stop" in out.refused
    assert "still asserted" in out.refused
    out = r.steps(20, hands_on=True)  # released but not reset: still stopped, motors off
    assert out.state is State.PROTECTIVE_STOP and not out.motors_enabled
    assert r.step(reset_request=True).state is State.IDLE  # category 0: arm to restart
    assert "hardware e-stop" in r.step(hardware_estop=True, arm_request=True).refused
    assert r.sup.state is State.IDLE


def test_hardware_estop_comes_before_stale_imu_and_the_software_estop():
    r = Rig()
    r.to(State.WALKING)
    out = r.step(hardware_estop=True, estop=True, imu_age=1.0)
    assert out.stop_category == STOP_POWER_OFF and "hardware e-stop" in out.reason
    out = r.step(hardware_estop=True, estop=True, reset_request=True)
    assert out.refused == "reset refused: e-stop and hardware e-stop still asserted"


def test_a_fall_after_a_motors_off_stop_is_recorded_as_fallen():
    for hw in (True, False):  # the hardware e-stop, a stale-IMU stop
        r = Rig()
        r.to(State.WALKING)
        cut = {"hardware_estop": True} if hw else {"imu_age": 1.0}
        assert r.step(**cut).stop_category == STOP_POWER_OFF
        if not hw:  # a stale IMU says nothing of the pitch: no verdict on it
            assert r.step(imu_age=1.0, pitch=40 * DEG).state is State.PROTECTIVE_STOP
        out = r.step(pitch=40 * DEG, hardware_estop=hw)
        assert out.state is State.FALLEN and not out.motors_enabled, out
        assert out.reason.startswith("fall with the motors off (") and "40.0 deg" in out.reason
        assert r.step(pitch=40 * DEG, reset_request=True).state is State.IDLE  # as from the stop


def test_a_request_no_rule_answers_is_said_not_dropped():
    r = Rig()
    r.to(State.BALANCING)
    out = r.step(reset_request=True)  # nothing to reset
    assert out.state is State.BALANCING
    assert out.refused == "reset request not acted on in state balancing"
    r.step(hardware_estop=True)
    out = r.step(pitch=40 * DEG, reset_request=True)  # the fall is decided first
    assert out.state is State.FALLEN
    assert out.refused == ("reset request not acted on in state protective_stop "
                           "(protective_stop -> fallen first)")
    assert r.step(reset_request=True).state is State.IDLE and r.step().refused == ""


def test_hardware_estop_while_armed_disarms_and_a_fall_still_wins():
    r = Rig()
    r.step(arm_request=True)
    assert r.step(hardware_estop=True).state is State.IDLE
    r = Rig()
    r.to(State.BALANCING)
    out = r.step(hardware_estop=True, pitch=40 * DEG)
    assert out.state is State.FALLEN


# ------------------------------------------------------------------ logging
def test_every_transition_is_returned_with_its_reason():
    r = Rig()
    r.to(State.HOLDING)
    r.step(estop=True)
    r.step(pitch=30 * DEG)
    r.step(reset_request=True)
    path = [(tr.from_state, tr.to_state) for tr in r.log]
    assert path == [(State.IDLE, State.ARMED), (State.ARMED, State.BALANCING),
                    (State.BALANCING, State.WALKING), (State.WALKING, State.HOLDING),
                    (State.HOLDING, State.PROTECTIVE_STOP),
                    (State.PROTECTIVE_STOP, State.FALLEN), (State.FALLEN, State.IDLE)]
    assert all(tr.reason for tr in r.log)
    # a threshold's reason names the value and the threshold (docs/safety.md)
    reasons = {(tr.from_state, tr.to_state): tr.reason for tr in r.log}
    assert reasons[(State.PROTECTIVE_STOP, State.FALLEN)] == \
        "fall: |pitch| 30.0 deg > fall_angle_deg 25"
    assert reasons[(State.ARMED, State.BALANCING)] == \
        "upright within engage_angle_deg 5 for 5 samples"
    assert reasons[(State.WALKING, State.HOLDING)].startswith("hands off for 4 samples")
    assert r.sup.transitions_total == len(r.log)
    assert [tr.t for tr in r.log] == sorted(tr.t for tr in r.log)


def test_output_as_flat_dict_for_diagnostics():
    r = Rig()
    d = r.step(arm_request=True).as_dict()
    assert d["state"] == "armed" and d["stop_category"] == -1
    assert d["transitions"] == "idle->armed: arm request"
    assert all(isinstance(v, (str, int, float, bool)) for v in d.values())


def test_an_armed_robot_past_the_fall_angle_is_fallen_and_latched():
    # auto_arm (simulation) drives the robot before it engages: a fall then must latch too
    r = Rig(fall_angle_deg=25.0)
    r.step(arm_request=True, pitch=10 * DEG)  # armed, not yet upright enough to engage
    assert r.sup.state is State.ARMED
    out = r.step(pitch=26 * DEG)
    assert out.state is State.FALLEN and not out.motors_enabled and "while armed" in out.reason
    assert r.steps(20, pitch=0.0, arm_request=True).state is State.FALLEN


def test_fall_boundary_is_strictly_beyond_the_angle():
    r = Rig(fall_angle_deg=25.0)
    r.to(State.BALANCING)
    assert r.step(pitch=25 * DEG).state is State.BALANCING
    assert r.step(pitch=25.001 * DEG).state is State.FALLEN


def test_reset_from_fallen_is_refused_while_the_estop_is_asserted():
    r = Rig()
    r.to(State.BALANCING)
    r.step(pitch=40 * DEG)
    out = r.step(reset_request=True, estop=True)
    assert out.state is State.FALLEN and "e-stop still asserted" in out.refused
    assert r.step(reset_request=True).state is State.IDLE


def test_engaging_needs_fresh_encoders():
    r = Rig(engage_samples=5)
    r.step(arm_request=True)
    out = r.steps(20, encoder_age=1.0)  # upright, IMU fresh, encoders stale
    assert out.state is State.ARMED and not out.motors_enabled
    assert r.steps(5).state is State.BALANCING


@pytest.mark.parametrize("key,value,needle", [
    ("fall_angle_deg", 60.0, "must be <= 45 "),
    ("engage_angle_deg", 20.0, "must be <= 10 "),
    ("imu_max_age_periods", 1e6, "must be <= 4 "),  # 0.1 s at 40 Hz
    ("encoder_max_age_periods", 1e9, "must be <= 10 "),  # 0.25 s
    ("force_max_age_periods", 11.0, "must be <= 10 "),
    ("hands_on_samples", 21, "must be <= 20 "),  # 0.5 s
    ("hands_off_samples", 10**6, "must be <= 20 "),
])
def test_thresholds_beyond_what_protects_are_refused(key, value, needle):
    # the bound itself, and the value just past it is refused (the text ends in " (why)")
    with pytest.raises(ParamError, match=f"{key}={value!r}: {re.escape(needle)}\\("):
        SupervisorParams(control_period=T, **{key: value})
    bound = float(needle.split("<=")[1])
    SupervisorParams(control_period=T, **{key: type(value)(bound)})  # the bound is allowed


def test_a_slower_rate_refuses_the_shipped_periods_of_imu_age():
    # 3 periods at 25 Hz are 0.12 s > 0.1 s (docs/safety.md)
    with pytest.raises(ParamError, match=r"imu_max_age_periods=3.0: must be <= 2.5 \("):
        SupervisorParams(control_period=0.04, imu_max_age_periods=3.0)


def test_engage_angle_must_be_below_the_fall_angle():
    with pytest.raises(ParamError, match="engage_angle_deg=9.0: must be below fall_angle_deg"):
        SupervisorParams(control_period=T, fall_angle_deg=8.0, engage_angle_deg=9.0)


def test_arming_a_robot_lying_past_the_fall_angle_is_refused():
    r = Rig(fall_angle_deg=25.0)
    out = r.step(arm_request=True, pitch=80 * DEG)
    assert out.state is State.IDLE and "arm refused: |pitch| 80.0 deg" in out.refused
    assert r.step(arm_request=True, pitch=3 * DEG).state is State.ARMED
