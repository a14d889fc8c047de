"""Command watchdog, walk-command limiter and grip detector (the supervisor's sibling cores)."""
import math

import pytest

from twip_control.safety import (
    CommandWatchdog, GripDetector, GripParams, ParamError, WalkLimiter, WalkLimitParams)


# ------------------------------------------------------------------ watchdog
def test_no_fresh_command_within_100ms_gives_zero_voltage():
    wd = CommandWatchdog(timeout=0.1)
    assert wd.output(0.0) == (0.0, 0.0)  # nothing received yet
    assert wd.feed(1.0, (3.0, -2.0))
    assert wd.output(1.05) == (3.0, -2.0)
    assert wd.output(1.1) == (3.0, -2.0)
    assert wd.output(1.1001) == (0.0, 0.0)
    assert wd.counters.trips == 1
    wd.feed(1.2, (1.0, 1.0))
    assert wd.output(1.2) == (1.0, 1.0)


def test_nonfinite_command_is_never_applied():
    wd = CommandWatchdog(timeout=0.1)
    wd.feed(0.0, (1.0, 1.0))
    assert not wd.feed(0.05, (float("nan"), 1.0))
    assert wd.counters.rejected_nonfinite == 1
    assert wd.output(0.09) == (1.0, 1.0)  # the last good one, still within its timeout
    assert wd.output(0.11) == (0.0, 0.0)  # the NaN did not refresh it


def test_stale_or_out_of_order_stamp_is_refused():
    wd = CommandWatchdog(timeout=0.1)
    assert not wd.feed(1.0, (1.0, 1.0), stamp=0.85)  # delayed by 150 ms
    assert wd.counters.rejected_stale == 1 and wd.output(1.0) == (0.0, 0.0)
    assert wd.feed(1.0, (1.0, 1.0), stamp=0.975)
    assert not wd.feed(1.01, (5.0, 5.0), stamp=0.95)  # older sample arriving late
    assert wd.counters.rejected_out_of_order == 1 and wd.output(1.01) == (1.0, 1.0)


def test_a_command_stamped_far_ahead_is_refused_and_blocks_nothing():
    # accepted, it became the reference of the order check: 8 healthy commands after it were
    # refused as out of order, and the output went to 0 V (on this robot: a fall)
    wd = CommandWatchdog(timeout=0.1)
    assert wd.feed(1.0, (1.0, 1.0), stamp=1.0)
    assert not wd.feed(1.01, (9.0, 9.0), stamp=6.0)
    assert wd.counters.rejected_future == 1
    for k in range(1, 9):
        t = 1.0 + 0.025 * k
        assert wd.feed(t, (2.0, 2.0), stamp=t)
    assert wd.output(1.2) == (2.0, 2.0)
    with pytest.raises(ParamError, match="beyond 0.5 s"):
        CommandWatchdog(timeout=10.0)


def test_a_stamped_command_ages_from_its_stamp_not_its_arrival():
    wd = CommandWatchdog(timeout=0.1)
    assert wd.feed(1.09, (1.0, 1.0), stamp=1.0)  # arrived 90 ms late: 10 ms left
    assert wd.output(1.1) == (1.0, 1.0)
    assert wd.output(1.1001) == (0.0, 0.0)  # counted from arrival it would last to 1.19
    # a stamp ahead of the arrival (the node clock lags /clock) gains nothing: from arrival
    assert wd.feed(2.0, (2.0, 2.0), stamp=2.05)  # (more than the timeout ahead: refused)
    assert wd.output(2.1) == (2.0, 2.0) and wd.output(2.1001) == (0.0, 0.0)
    assert wd.feed(3.0, (3.0, 3.0))  # no stamp: from its arrival, not the last one's stamp
    assert wd.output(3.1) == (3.0, 3.0) and wd.output(3.1001) == (0.0, 0.0)


def test_clock_running_backwards_counts_as_expired():
    wd = CommandWatchdog(timeout=0.1)
    wd.feed(5.0, (1.0, 2.0))
    assert wd.output(4.0) == (0.0, 0.0)
    wd.reset()
    assert wd.feed(0.0, (1.0, 2.0), stamp=0.0) and wd.output(0.0) == (1.0, 2.0)


def test_watchdog_parameters_are_validated():
    with pytest.raises(ParamError, match="timeout"):
        CommandWatchdog(timeout=0.0)
    with pytest.raises(ParamError, match="expected 2"):
        CommandWatchdog().feed(0.0, (1.0,))


# ------------------------------------------------------------------ walk limiter
LIM = dict(v_max_forward=0.4, v_max_backward=0.2, accel_max=0.5, decel_max=1.0,
           yaw_rate_max=0.5, yaw_accel_max=2.0)
DT = 0.025


def test_acceleration_and_speed_are_limited():
    lim = WalkLimiter(WalkLimitParams(**LIM))
    v, w = lim.step(5.0, 5.0, DT)
    assert v == pytest.approx(0.5 * DT) and w == pytest.approx(2.0 * DT)
    for _ in range(200):
        v, w = lim.step(5.0, 5.0, DT)
    assert v == pytest.approx(0.4) and w == pytest.approx(0.5)
    for _ in range(200):
        v, w = lim.step(-5.0, -5.0, DT)
    assert v == pytest.approx(-0.2) and w == pytest.approx(-0.5)


def test_stop_ramps_down_at_the_decel_limit():
    lim = WalkLimiter(WalkLimitParams(**LIM))
    lim.reset(v=0.4, w=0.4)
    v, w = lim.step(0.4, 0.4, DT, stop=True)
    assert v == pytest.approx(0.4 - 1.0 * DT) and w == pytest.approx(0.4 - 2.0 * DT)
    n = 1
    while v > 0:
        v, w = lim.step(0.4, 0.4, DT, stop=True)
        n += 1
    assert n == math.ceil(0.4 / (1.0 * DT) - 1e-9) and w == 0.0


def test_speed_scale_zero_is_a_stop_and_reversing_passes_through_zero():
    lim = WalkLimiter(WalkLimitParams(**LIM))
    lim.reset(v=0.1)
    assert lim.step(0.3, 0.0, DT, speed_scale=0.0)[0] == pytest.approx(0.1 - DT)
    lim.reset(v=0.01)
    assert lim.step(-0.2, 0.0, DT)[0] == 0.0  # stop first
    assert lim.step(-0.2, 0.0, DT)[0] == pytest.approx(-0.5 * DT)


def test_nonfinite_target_stops_and_is_counted():
    lim = WalkLimiter(WalkLimitParams(**LIM))
    lim.reset(v=0.2)
    v, _ = lim.step(float("nan"), 0.0, DT)
    assert v == pytest.approx(0.2 - DT) and lim.rejected_targets == 1


def test_limit_parameters_are_validated_naming_the_key():
    with pytest.raises(ParamError, match="decel_max"):
        WalkLimitParams(**{**LIM, "decel_max": -1.0})
    with pytest.raises(ParamError, match="v_max"):
        WalkLimitParams.from_mapping({**LIM, "v_max": 1.0})
    with pytest.raises(ParamError, match="dt"):
        WalkLimiter(WalkLimitParams(**LIM)).step(0.0, 0.0, 0.0)


# ------------------------------------------------------------------ grip
def test_grip_hysteresis_and_nonfinite_force():
    g = GripDetector(GripParams(on_threshold=3.0, off_threshold=1.5))
    assert not g.update(2.9, 0.0)
    assert g.update(0.0, -3.0)
    assert g.update(2.0, 0.0)  # between the thresholds: stays on
    assert not g.update(1.5, 1.0)
    g.update(5.0, 5.0)
    assert not g.update(float("nan"), 5.0)
    with pytest.raises(ParamError, match="off_threshold"):
        GripParams(on_threshold=1.0, off_threshold=2.0)


def test_one_sided_grip_names_the_silent_side_only_after_it_lasted():
    from twip_control.safety.grip import OneSidedGrip
    g = OneSidedGrip(push_n=2.0, silent_n=0.3, warn_samples=3)
    assert [g.step(0.0, 7.5) for _ in range(3)] == ["", "", "left"]
    assert g.step(0.29, -7.5) == "left"  # the sign of a force does not matter
    assert g.step(0.3, 7.5) == ""  # both grips read: cleared at once
    assert [g.step(7.5, 0.0) for _ in range(2)] == ["", ""]
    assert g.step(0.0, 7.5) == ""  # the other side starts its own count
    assert [g.step(7.5, float("nan")) for _ in range(3)] == ["", "", "right"]  # NaN: silent
    assert g.step(1.9, 0.0) == ""  # below push_n: not pushing (hands off, not one-sided)
    assert g.step(0.0, 0.0) == "" and g.side == ""
    g.step(7.5, 0.0), g.step(7.5, 0.0), g.step(7.5, 0.0)
    g.reset()
    assert g.side == "" and g.step(7.5, 0.0) == ""
    for bad in ({"push_n": 2.0, "silent_n": 2.0, "warn_samples": 1},
                {"push_n": 2.0, "silent_n": -0.1, "warn_samples": 1},
                {"push_n": 2.0, "silent_n": 0.3, "warn_samples": 0}):
        with pytest.raises(ValueError, match="one-sided grip"):
            OneSidedGrip(**bad)


@pytest.mark.parametrize("key,cap", [("v_max_forward", 1.0), ("v_max_backward", 0.5),
                                     ("accel_max", 2.0), ("decel_max", 3.0),
                                     ("yaw_rate_max", 1.6), ("yaw_accel_max", 6.0)])
def test_walk_limits_beyond_a_walkers_pace_are_refused(key, cap):
    # docs/safety.md: 1.0 / 0.5 m/s, 2 / 3 m/s^2, 1.6 rad/s, 6 rad/s^2; just past is refused
    over = cap * 1.01
    with pytest.raises(ParamError, match=f"walk_limits.{key}={over!r}: must be <= {cap:g} \\("):
        WalkLimitParams(**{**LIM, key: over})
    WalkLimitParams(**{**LIM, key: cap})  # the cap itself is allowed


def test_mixer_passes_voltage_before_engagement_only_in_simulation_and_never_on_estop():
    from twip_control.nodes.mixer import voltage_enabled
    d = {"motors_enabled": False, "state": "armed", "estop": False, "stamp_ns": 5}
    assert voltage_enabled(d, True, None)
    assert not voltage_enabled(d, False, None)  # the robot: 0 V until the supervisor engages
    assert not voltage_enabled({**d, "estop": True}, True, None)
    assert not voltage_enabled({**d, "state": "idle", "estop": True}, True, None)
    assert not voltage_enabled({**d, "state": "fallen"}, True, None)
    assert not voltage_enabled(d, True, 4)  # after the first engagement: the supervisor's word
    assert voltage_enabled({**d, "motors_enabled": True, "state": "walking"}, False, 4)


def test_the_auto_arm_start_up_window_closes_for_good():
    """A fall while armed then a reset, or an e-stop / disarm while armed, brings the
    supervisor back to idle with no engagement ever: voltage must not flow there again (the
    robot could lie on the floor); the supervisor core and the mixer's gate together."""
    from twip_control.nodes.mixer import closes_window, voltage_enabled
    from twip_control.safety import SafetySupervisor, SupervisorInput, SupervisorParams
    T = 0.025

    def run(events):
        sup = SafetySupervisor(SupervisorParams(control_period=T))
        closed, armed_seen, out = None, False, []
        for k, ev in enumerate(events):
            o = sup.step(SupervisorInput(t=k * T, pitch=ev.get("pitch", 0.3),
                                         imu_age=ev.get("imu_age", 0.0),
                                         encoder_age=0.0, force_age=0.0, hands_on=False,
                                         estop=ev.get("estop", False),
                                         arm_request=ev.get("arm", False),
                                         reset_request=ev.get("reset", False),
                                         disarm_request=ev.get("disarm", False)))
            d = {"motors_enabled": o.motors_enabled, "state": o.state.value,
                 "estop": ev.get("estop", False), "stamp_ns": k, "refused": o.refused}
            if closed is None and closes_window(d, armed_seen):
                closed = k
            armed_seen = armed_seen or d["state"] == "armed"
            out.append((d["state"], voltage_enabled(d, True, closed)))
        return out
    # pitch 0.3 rad (17 deg): armed, never upright enough to engage
    s = run([{}, {"arm": True}, {}, {"estop": True}, {}, {}, {"pitch": 1.2}])
    assert s[0] == ("idle", True) and s[2] == ("armed", True)  # start-up: the loops drive
    assert s[3] == ("idle", False) and all(not v for _, v in s[3:]), s  # e-stop, released
    s = run([{"arm": True}, {}, {"pitch": 0.5}, {"reset": True}, {}])
    assert s[2] == ("fallen", False) and s[3] == ("idle", False) and not s[4][1], s
    s = run([{"arm": True}, {"disarm": True}, {}])
    assert s[1] == ("idle", False) and not s[2][1], s
    # the auto-arm refused (the robot lies past the fall angle at start): idle has no fall or
    # stale-IMU rule, and the loops drove the robot from there all run
    s = run([{"arm": True, "pitch": 0.6}, {"pitch": 0.6}, {"pitch": 0.3}])
    assert s == [("idle", False)] * 3, s
    # refused for an input not in yet (no fresh IMU sample): transient, the mixer asks again
    # and the window stays open (closed at once, such a run would never be armed)
    from twip_control.nodes.mixer import arm_refusal
    s = run([{"arm": True, "imu_age": 1.0}, {}, {"arm": True}, {}])
    assert s[0] == ("idle", True) and s[2] == ("armed", True), s
    sup = SafetySupervisor(SupervisorParams(control_period=T))
    o = sup.step(SupervisorInput(t=0.0, pitch=0.0, imu_age=1.0, encoder_age=0.0, force_age=0.0,
                                 hands_on=False, estop=False, arm_request=True))
    assert arm_refusal({"refused": o.refused}) == "transient", o.refused
