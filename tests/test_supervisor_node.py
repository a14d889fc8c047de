"""The safety_supervisor node as a process over real DDS, under sim time.

The test plays the drivers and handrail_intent (/imu/data, /joint_states, /handrail/*/wrench,
/handrail/intent, stamped per sample, with /clock) and the operator (arm, reset, e-stop topic and
service), and reads /safety/state per sample: arm -> engage after 5 upright samples -> walking when
the hands are on (walk command limited by the acceleration limit) -> hands off: a controlled stop,
motors on; e-stop by topic and by service (controlled stop, reset refused while asserted); the
hardware e-stop (/safety/hardware_estop: motors off, reset to idle); stale IMU (no /imu/data for 3
periods) -> motors off, each sample decided on time without it; pitch beyond 25 deg -> fallen,
motors off, latched until reset, re-arm with the engage hysteresis.
"""
import math
import os
import signal
import subprocess
import sys
import time

import pytest

from supervisor_operator import T_NS, supervisor_and_operator


@pytest.fixture(scope="module")
def op():
    with supervisor_and_operator() as o:
        yield o


def _arm_and_engage(op):
    assert op.call("arm").success
    s = op.run(1)[0]
    assert s["state"] == "armed", s
    states = [x["state"] for x in op.run(5)]
    assert states[-1] == "balancing" and states.count("balancing") == 1, states
    assert op.states[(op.k - 1) * T_NS]["motors_enabled"] is True


def _motors_on(op):
    """Balancing with the motors on, whatever ran before (the module's tests share one
    supervisor; ``pytest -k`` may run one alone): armed and engaged from idle if need be."""
    s = op.run(1)[0]
    if not s["motors_enabled"]:
        assert s["state"] == "idle", s  # a stop the test before left latched would be a bug here
        _arm_and_engage(op)


def test_arm_walk_hands_off_controlled_stop(op):
    if op.run(1)[0]["state"] != "idle":  # a test before left it engaged: the walk starts idle
        # a balancing supervisor refuses a disarm (it would drop the robot): a fall, a reset
        op.pitch_deg = 26.0
        assert op.run(1)[0]["state"] == "fallen"
        op.pitch_deg = 0.0
        op.call("reset")
        _until_decided(op, lambda x: x["state"] == "idle", "idle after the fall's reset")
    # moving first, whatever ran before (in the module's order the supervisor has just started:
    # this checks that motion resets the standstill count rather than the count from boot)
    op.speed = 0.3
    op.run(2)
    op.speed = 0.0
    s = op.run(9)
    assert all(x["state"] == "idle" and x["motors_enabled"] is False for x in s)
    # /odom speed below standstill_speed for standstill_samples (8): standstill. /odom is not
    # paired (the cascade publishes it after the decision), so a step sees sample k's or k-1's
    still = [x["standstill"] for x in s]
    assert not any(still[:7]) and still[8], still
    _arm_and_engage(op)
    op.force, op.v_ff, op.speed = 5.0, 0.4, 0.3
    s = op.run(12)
    assert not s[-1]["standstill"]
    assert s[1]["state"] == "walking", [x["state"] for x in s]
    v = [x["v_ff"] for x in s]
    dv = [b - a for a, b in zip(v, v[1:])]
    assert max(dv) <= 0.5 * 0.025 + 1e-12 and v[-1] > 0.1  # accel_max 0.5 m/s^2
    op.force, op.v_ff = 0.0, 0.0  # the user lets go (the intent drops to 0 at once here)
    s = op.run(10)
    states = [x["state"] for x in s]
    assert states[:3] == ["walking"] * 3 and states[3] == "holding", states
    # still balancing; no protective stop: the limiter follows the intent's command
    assert all(x["motors_enabled"] and not x["stop_request"] for x in s[3:])
    v2 = [x["v_ff"] for x in s]
    assert all(b < a for a, b in zip(v2, v2[1:]) if a > 0)  # ramps down at decel_max
    # the supervisor's limiter (safety/limits.py): from the last walking command down by
    # decel_max x period each sample, never below 0, until 0 (config/safety.yaml, the node's own),
    # from the sample the intent dropped, while the supervisor still confirms the hands off
    from twip_control.nodes.supervisor import safety_config
    decel = safety_config()["safety"]["walk_limits"]["decel_max"]
    assert decel == 0.8
    step = decel * T_NS * 1e-9
    v_walk = v[-1]
    n_zero = math.ceil(v_walk / step - 1e-9)  # samples of the ramp to 0
    v2 += [x["v_ff"] for x in op.run(max(0, n_zero - len(v2) + 3))]  # the ramp to its end
    assert v2[0] > 0.0
    assert v2 == [pytest.approx(max(0.0, v_walk - (i + 1) * step), abs=1e-12)
                  for i in range(len(v2))]
    assert v2[n_zero - 2] > 0.0 and v2[n_zero - 1:] == [0.0] * 4


def test_estop_topic_and_service_controlled_stop_reset_refused_while_asserted(op):
    _motors_on(op)
    op.estop(True)
    s = op.run(3)
    assert s[-1]["state"] == "protective_stop" and s[-1]["stop_category"] == 2, s[-1]
    assert s[-1]["motors_enabled"] is True  # category 2: keeps balancing
    op.call("reset")
    s = op.run(1)[0]
    assert s["state"] == "protective_stop" and "e-stop still asserted" in s["refused"], s
    op.estop(False)
    op.run(2)
    op.call("reset")
    assert op.run(1)[0]["state"] == "holding"
    # the service: a latch
    assert op.call("estop").success
    assert op.run(1)[0]["state"] == "protective_stop"
    op.call("reset")
    assert "e-stop still asserted" in op.run(1)[0]["refused"]
    assert op.call("release_estop").success
    op.call("reset")
    assert op.run(1)[0]["state"] == "holding"
    # a press shorter than a sample: asserted and released before the next sample is decided
    op.estop(True)
    op.estop(False)
    op.spin_for(0.3)  # both messages reach the supervisor meanwhile
    s = op.run(1)[0]
    assert s["state"] == "protective_stop" and s["estop"] is True, s
    assert op.run(1)[0]["estop"] is False  # the press counted once
    op.call("reset")
    assert op.run(1)[0]["state"] == "holding"


def test_hardware_estop_stops_with_the_motors_off_until_released_reset_and_rearmed(op):
    """/safety/hardware_estop (mcu_bridge: the MCU's e-stop input has cut the H-bridges)."""
    _motors_on(op)
    op.hardware_estop(True)
    s = op.run(3)[-1]
    assert s["state"] == "protective_stop" and s["stop_category"] == 0, s
    assert s["motors_enabled"] is False and s["estop"] is True and "hardware e-stop" in s["reason"]
    op.call("reset")
    s = op.run(1)[0]
    assert "hardware e-stop (the motor controller's e-stop input) still asserted" in \
        s["refused"], s
    op.hardware_estop(False)
    assert _until_decided(op, lambda s: s["estop_hardware"] is False, "the release")
    op.call("reset")
    assert op.run(1)[0]["state"] == "idle"  # category 0: motors off until armed again
    _arm_and_engage(op)
    # a pulse shorter than a sample (asserted and released before the next sample is decided)
    # has cut the motors too: it stops
    op.hardware_estop(True)
    op.hardware_estop(False)
    op.spin_for(0.3)  # both messages reach the supervisor meanwhile
    s = op.run(1)[0]
    assert s["state"] == "protective_stop" and s["stop_category"] == 0, s
    assert s["estop_hardware"] is True and op.run(1)[0]["estop_hardware"] is False
    op.call("reset")
    assert op.run(1)[0]["state"] == "idle"
    _arm_and_engage(op)


def _until_decided(op, cond, what, samples=40):
    """Step samples until one's /safety/state satisfies ``cond``."""
    for _ in range(samples):
        if cond(op.run(1)[0]):
            return True
    raise AssertionError(f"no sample with {what} in {samples} samples")


def _fresh_step_counts(op):
    """(steps.late, steps.without_absent) from a /diagnostics report that came after this call
    (the reports go out on sim time: samples keep them coming)."""
    op.diag.pop("safety_supervisor", None)
    for _ in range(40):
        d = op.diag.get("safety_supervisor")
        if d is not None:
            return int(d.get("steps.late", 0)), int(d.get("steps.without_absent", 0))
        op.run(1)
    raise AssertionError("no /diagnostics report of safety_supervisor in 40 samples")


def test_stale_imu_turns_the_motors_off(op):
    _motors_on(op)
    late0, without0 = _fresh_step_counts(op)
    k0 = op.k
    op.run(6, imu=False)  # the IMU stops; everything else keeps coming
    s = [op.states[(k0 + i) * T_NS] for i in range(5)]  # each decided one period late
    ages = [x["imu_age_s"] for x in s]
    assert ages[:3] == pytest.approx([0.025, 0.05, 0.075])
    assert [x["motors_enabled"] for x in s] == [True, True, True, False, False], ages
    assert s[3]["state"] == "protective_stop" and s[3]["stop_category"] == 0
    assert "stale IMU" in s[3]["reason"]
    op.call("reset")
    assert op.run(2)[-1]["state"] == "idle"  # IMU back, motors off until armed again
    # this test's samples without an IMU: the first decided late, those after it at once
    # without waiting for the IMU that stopped (StampJoin.skip_absent)
    late, without = _fresh_step_counts(op)
    assert late - late0 >= 1 and (late - late0) + (without - without0) >= 5, \
        (late0, without0, late, without)


def test_fall_turns_motors_off_latched_until_reset_with_rearm_hysteresis(op):
    _motors_on(op)
    op.pitch_deg = 26.0
    s = op.run(1)[0]
    assert s["state"] == "fallen" and s["motors_enabled"] is False, s
    assert "fall: |pitch| 26.0 deg > fall_angle_deg 25" in s["reason"]
    op.pitch_deg = 0.0
    assert all(x["state"] == "fallen" and not x["motors_enabled"] for x in op.run(6))
    op.call("arm")
    assert "latched until reset" in op.run(1)[0]["refused"]
    op.call("reset")
    assert op.run(1)[0]["state"] == "idle"
    op.pitch_deg = 10.0  # beyond engage_angle_deg 5: armed, not balancing
    op.call("arm")
    assert all(x["state"] == "armed" and not x["motors_enabled"] for x in op.run(8))
    op.pitch_deg = 2.0
    states = [x["state"] for x in op.run(5)]
    assert states == ["armed"] * 4 + ["balancing"], states


def test_a_message_stamped_ahead_is_refused_and_skips_no_sample(op):
    cv = op.cv
    ahead = (op.k + 400) * T_NS  # 10 s ahead of the clock: would skip 400 samples if taken
    op.pubs["joint_states"].publish(cv.joints_to_msg("joint_states", ahead, position=(0, 0),
                                                     velocity=(0, 0)))
    k0 = op.k
    s = op.run(4)
    assert [x["stamp_ns"] for x in s] == [(k0 + i) * T_NS for i in range(4)]
    op.wait(lambda: int(op.diag["safety_supervisor"]["joint_states.rejected"]) >= 1,
            "the rejection on /diagnostics")
    assert "ahead of now" in op.diag["safety_supervisor"]["last_error"]


def test_joint_states_the_cascade_refuses_do_not_count_as_fresh_encoders(op):
    # the cascade refuses a wheel rate beyond the physical bound and runs without wheels; the
    # supervisor checked only the positions and took it as a fresh encoder sample
    cv = op.cv
    op.run(1)
    before = int(op.diag["safety_supervisor"]["joint_states.rejected"])  # the graph is shared
    op.pubs["joint_states"].publish(cv.joints_to_msg("joint_states", op.k * T_NS,
                                                     position=(0, 0), velocity=(1e3, 0)))
    op.run(2)
    op.wait(lambda: int(op.diag["safety_supervisor"]["joint_states.rejected"]) > before,
            "the rejection on /diagnostics")
    assert "velocity[0]=1000.0 outside [-200.0, 200.0]" in \
        op.diag["safety_supervisor"]["last_error"]


@pytest.mark.parametrize("arg,names", [
    # refused by the declared range (said in its own terms), before any core sees it
    ("safety.supervisor.fall_angle_deg:=95.0",
     "parameter 'safety.supervisor.fall_angle_deg': 95.0 is outside (0, 45]"),
    ("safety.supervisor.engage_angle_deg:=30.0", "engage_angle_deg': 30.0 is outside (0, 10]"),
    ("late_periods:=0", "parameter 'late_periods': 0 is outside [1, 100]"),
    # without the intent a stop stepped the walk command to 0 in one sample
    ("pair_intent:=false", "pair_intent=false: without /handrail/intent"),
])
def test_a_bad_parameter_stops_start_up_naming_the_key(arg, names):
    out = subprocess.run([sys.executable, "-m", "twip_control.nodes.supervisor", "--ros-args",
                          "-p", arg], capture_output=True, text=True, timeout=60)
    assert out.returncode == 2, out.stdout + out.stderr
    assert names in out.stderr, out.stderr


def test_a_stall_of_the_supervisor_itself_is_not_taken_for_stale_sensors(op):
    """A 30-min soak saw several nodes stall 120 ms at once. On resuming, the supervisor took
    the IMU samples still queued behind /clock and /joint_states for missing ones, judged the
    IMU stale and turned the motors off while walking. Here the supervisor is stopped (SIGSTOP)
    while five samples come in, the IMU of each after all the other inputs (as when the IMU
    driver stalled too): every sample must be decided with its own IMU, motors on."""
    if not op.run(1)[0]["motors_enabled"]:  # run alone: arm first
        _arm_and_engage(op)
    assert op.run(1)[0]["motors_enabled"]
    k0 = op.k
    os.kill(op.proc.pid, signal.SIGSTOP)
    try:
        time.sleep(0.15)  # the supervisor has not run for longer than its stall_gap
        for i in range(5):
            op.publish_sample((k0 + i) * T_NS, imu=False)
        for i in range(5):
            op.publish_imu((k0 + i) * T_NS)
        time.sleep(0.05)  # let DDS hand everything over before the supervisor runs again
    finally:
        os.kill(op.proc.pid, signal.SIGCONT)
    want = [(k0 + i) * T_NS for i in range(5)]
    op.wait(lambda: all(w in op.states for w in want), "the five samples' decisions")
    got = [op.states[w] for w in want]
    assert [x["imu_age_s"] for x in got] == [0.0] * 5, got
    assert all(x["motors_enabled"] for x in got), [x["state"] for x in got]
    op.k = k0 + 5
    op.wait(lambda: int(op.diag.get("safety_supervisor", {}).get("self_stalls", 0)) >= 1,
            "the stall in the supervisor's diagnostics")
