"""Fault injection in the lockstep node graph (issue 6, item 5): each test asserts the safe
behaviour, so it fails when that behaviour is removed, and, where the run is recorded, that its
bag is still readable.

The faults are applied by plant_sim at the device boundary (parameter ``faults``, the program of
twip_sim.faults), so the real drivers, controllers, safety supervisor and watchdogs see them:
IMU dropout, IMU bias step, encoder glitch, delayed messages, force sensor unplugged, a
controller process killed with SIGKILL (the mixer: plant_sim's MCU-like watchdog acts; the
cascade: the mixer's watchdog acts), the user letting go while walking, a push at handrail
height. Garbage on a serial line: tests/test_emulated_faults.py.
"""
import json
import math
import os
import re
import signal
import threading

import numpy as np
import pytest
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore

from twip_bringup import launcher as L
from twip_bringup import shm_clean
from twip_msgs_py import contract

DT = 0.025
STEP_DEADLINE = 0.15  # wall s a sample lost to a fault costs (plant_sim's lockstep deadline)
TRANSITION = re.compile(r"\[safety_supervisor\] \[WARN\] t=([0-9.]+) s: (\w+) -> (\w+): (.*)")


ENGAGED = "armed -> balancing"  # the supervisor's log line: sample 5 (0.125 s) is decided


def _run(tmp_path, scenario, duration, faults=(), record=False, over=None, every=None,
         engaged=None, mark=ENGAGED, mode="lockstep"):
    logs = []

    def log(line):
        logs.append(line)
        if engaged is not None and mark in line:
            engaged.set()
    node_over = {"plant_sim": {"faults": json.dumps(list(faults)),
                               "step_deadline": STEP_DEADLINE}}
    for n, o in (over or {}).items():
        node_over.setdefault(n, {}).update(o)
    died = None
    try:
        res = L.run_graph(scenario, mode, seed=0, run_dir=tmp_path, record_bag=record,
                          duration_s=duration, log=log, node_overrides=node_over,
                          every=every)
        bag = res.bag
    except L.NodeDied as e:
        died, bag = e, (tmp_path / "bag" if record else None)
    rec, info = L.load_record(tmp_path / "run")
    trans = [(float(m[1]), m[2], m[3], m[4]) for m in map(TRANSITION.search, logs) if m]
    return rec, info, trans, bag, died, logs


def _states_at(trans, t):
    """The supervisor state at time t from its logged transitions (idle before the first)."""
    s = "idle"
    for tt, _, to, _ in trans:
        if tt <= t + 1e-9:
            s = to
    return s


def _bag(bag):
    """{topic: [(stamp_ns, msg)]} decoded by rosbags (independent of our recorder)."""
    ts = get_typestore(Stores.ROS2_JAZZY)
    out = {}
    with Reader(bag) as r:
        for c, t, raw in r.messages():
            out.setdefault(c.topic, []).append((t, ts.deserialize_cdr(raw, c.msgtype)))
    return out


def _diag_last(msgs, node):
    """The last /diagnostics values of ``node`` as {key: str}."""
    last = {}
    for _, m in msgs:
        for st in m.status:
            if st.name == node:
                last = {kv.key: kv.value for kv in st.values}
    return last


def _balanced(rec, t_from=0.5, max_deg=8.0):
    """Far from the 25 deg fall threshold (walking leans about 4 deg)."""
    sel = rec["t"] >= t_from
    return float(np.max(np.abs(np.degrees(rec["psi"][sel])))) <= max_deg


# ------------------------------------------------------------------ non-fatal faults, recorded
BIAS = math.radians(1.5)
NONFATAL = [
    {"kind": "glitch", "target": "encoders", "t0": 1.0, "t1": 1.05},  # 2 samples
    {"kind": "delay", "target": "imu", "t0": 1.5, "t1": 1.75, "value": 0.04},  # 10 samples
    {"kind": "bias", "target": "imu", "t0": 2.0, "t1": 60.0, "value": BIAS},  # a step
    {"kind": "unplug", "target": "handrail", "t0": 5.0, "t1": 60.0},  # while walking
]


@pytest.fixture(scope="module")
def nonfatal(tmp_path_factory):
    d = tmp_path_factory.mktemp("nonfatal")
    rec, info, trans, bag, died, logs = _run(d, "walk_assist", 8.0, NONFATAL, record=True)
    assert died is None, died
    return rec, info, trans, _bag(bag), logs


def test_bag_of_the_faulty_run_is_readable_and_has_the_supervisor_state(nonfatal):
    rec, info, trans, topics, _ = nonfatal
    states = topics[contract.topic("safety_state").name]
    assert len(states) >= len(rec["t"]) - 2  # one decision per sample (a lost one decided late)
    vals = [{kv.key: kv.value for kv in m.status[0].values} for _, m in states]
    assert vals[-1]["motors_enabled"] == "True"
    assert len(topics[contract.topic("device_motor_cmd").name]) >= len(rec["t"]) - 2


def test_encoder_glitch_is_rejected_counted_and_the_robot_stays_balanced(nonfatal):
    rec, info, trans, topics, _ = nonfatal
    enc = _diag_last(topics[contract.topic("diagnostics").name], "encoder_driver")
    assert int(enc["device_encoders.rejected"]) == 2, enc
    # the 2 samples without wheel data were missed deadlines, not used readings (the run's
    # count also holds what the delayed-IMU window costs: 6 in all in a clean-clone CI on a
    # machine running the demo at 2.2x real time, 2-4 on faster ones)
    assert 2 <= info["missed_deadlines"] <= 8
    assert _balanced(rec)
    assert not [x for x in trans if x[2] in ("protective_stop", "fallen")], trans


def test_delayed_imu_messages_count_deadline_misses_and_stay_safe(nonfatal):
    rec, info, trans, topics, _ = nonfatal
    cas = _diag_last(topics[contract.topic("diagnostics").name], "cascade")
    assert int(cas["missed_deadlines"]) >= 5, cas  # 40 ms > the 20 ms stage deadline
    assert _balanced(rec)
    assert _states_at(trans, 1.9) in ("balancing", "walking")


def test_imu_bias_step_keeps_the_robot_balanced_and_the_supervisor_engaged(nonfatal):
    rec, info, trans, topics, _ = nonfatal
    sel = (rec["t"] >= 2.0) & (rec["t"] < 5.0)
    assert np.max(np.abs(np.degrees(rec["psi"][sel]))) < 8.0
    # /imu/data carries the bias from 2 s on (the drivers pass it through: the fault is at the
    # device), the loops balance on the biased pitch
    imu = [m for _, m in topics[contract.topic("imu").name]]
    assert len(imu) >= len(rec["t"]) - 2
    from twip_msgs_py.convert import quat_to_pitch_yaw
    t_imu = np.array([m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in imu])
    o = [m.orientation for m in imu]
    pitch = np.array([quat_to_pitch_yaw((q.x, q.y, q.z, q.w))[0] for q in o])
    err = pitch - np.interp(t_imu, rec["t"], rec["psi"])  # measured - true
    before, after = (t_imu > 0.5) & (t_imu < 1.0), (t_imu > 2.5) & (t_imu < 5.0)
    assert abs(np.median(err[before])) < math.radians(0.2), np.degrees(np.median(err[before]))
    assert np.median(err[after]) == pytest.approx(BIAS, abs=math.radians(0.2)), \
        np.degrees(np.median(err[after]))
    assert _states_at(trans, 4.9) == "walking", trans
    assert not [x for x in trans if x[2] in ("protective_stop", "fallen")], trans


def test_force_sensors_unplugged_while_walking_give_a_controlled_stop_while_balancing(nonfatal):
    rec, info, trans, topics, _ = nonfatal
    hold = [x for x in trans if x[1] == "walking" and x[2] == "holding"]
    assert hold and 5.0 <= hold[0][0] <= 5.0 + 6 * DT, trans  # hands_off_samples 4
    t, v = rec["t"], rec["v"]
    # it was walking (still speeding up to 0.375 m/s: 0.293 m/s in one run, above 0.3 in the
    # others: the run depends on the delayed-IMU fault's timing on this machine)
    assert np.min(v[(t > 4.5) & (t < 5.0)]) > 0.25
    v5 = float(np.interp(5.0, t, v))
    assert abs(float(np.interp(6.5, t, v))) < 0.5 * v5  # decelerating
    assert np.max(np.abs(v[t >= 7.5])) < 0.15  # stopped (0.105 m/s measured: the roll-back)
    assert np.max(np.abs(rec["p"][t >= 5.0] - np.interp(5.0, t, rec["p"]))) < 1.0
    assert _balanced(rec)
    assert np.max(np.abs(rec["v_left"][t >= 6.0])) > 0  # still balancing: motors on


def test_one_grip_unplugged_while_walking_stops_the_walk_and_is_named_on_diagnostics(tmp_path):
    """The left FSR reads 0 counts from 5 s (unplugged) while the right hand still pushes 7.5 N:
    Eq. (32) needs both grips, so the walk stops while the robot keeps balancing, and after
    one_sided_grip_warn_s (2 s) handrail_intent logs the silent side once and /diagnostics goes
    WARN naming it. The supervisor still sees a hand on: no protective stop, no hands-off."""
    rec, info, trans, bag, died, logs = _run(
        tmp_path, "walk_assist", 8.0,
        [{"kind": "unplug", "target": "handrail_left", "t0": 5.0, "t1": 60.0}], record=True)
    assert died is None, died
    t, v = rec["t"], rec["v"]
    assert np.min(v[(t > 4.5) & (t < 5.0)]) > 0.25  # it was walking
    assert np.max(np.abs(v[t >= 7.5])) < 0.15  # the walk stopped
    # both hands still push the body (the fault is the sensor's): it brakes against the push
    # within the 3 deg lean limit, as after an e-stop with hands on (0.70 m measured)
    assert np.max(np.abs(rec["p"][t >= 5.0] - np.interp(5.0, t, rec["p"]))) < 0.85
    assert _balanced(rec)
    assert np.max(np.abs(rec["v_left"][t >= 6.0])) > 0  # still balancing: motors on
    assert _states_at(trans, 8.0) == "walking", trans  # one hand on: no hands-off stop
    warned = [ln for ln in logs if "[handrail_intent]" in ln and "the left grip has read" in ln]
    assert len(warned) == 1, warned
    t_warn = float(re.search(r"t=([0-9.]+) s", warned[0])[1])
    assert 7.0 - DT <= t_warn <= 7.0 + DT, warned  # the 80th one-sided sample (5.0 s is the 1st)
    assert "while the right pushes" in warned[0] and "unplugged" in warned[0]
    diags = [(st.level, {kv.key: kv.value for kv in st.values})
             for _, m in _bag(bag)[contract.topic("diagnostics").name] for st in m.status
             if st.name == "handrail_intent"]
    assert diags[-1][0] == 1 and diags[-1][1]["grip.one_sided"] == "left", diags[-1]
    assert diags[-1][1]["grip.one_sided_events"] == "1"
    assert all(d["grip.one_sided"] == "none" for _, d in diags[:3])  # OK while both pushed


def _lost_from_5_s(tmp_path, target, duration, timeouts):
    """A recorded walk_assist run whose ``target`` device messages stop at 5 s, with the stage
    timeouts shortened (``timeouts``) so a lost sample costs ~0.15 s of wall time; asserts that
    no node died and that every sample got its command (nothing stalled)."""
    rec, info, trans, bag, died, _ = _run(
        tmp_path, "walk_assist", duration, [{"kind": "dropout", "target": target, "t0": 5.0,
                                             "t1": 60.0}], record=True,
        over={"plant_sim": {"step_deadline": 0.6},
              "safety_supervisor": {"input_timeout_s": 0.15}, **timeouts})
    assert died is None, died
    assert info["missed_deadlines"] == 0
    return rec, info, trans, bag


def test_force_messages_lost_while_walking_are_hands_off_not_a_stalled_graph(tmp_path):
    """No /device/handrail from 5 s on (a dead force driver link, not an unplugged FSR): the
    intent node steps each sample with the stale grips at 0 N after its force_timeout_s, the
    supervisor sees stale forces (hands off): a controlled stop while balancing, no sample lost."""
    rec, info, trans, bag = _lost_from_5_s(tmp_path, "handrail", 6.0,
                                           {"handrail_intent": {"force_timeout_s": 0.1}})
    t, v = rec["t"], rec["v"]
    assert np.min(v[(t > 4.5) & (t < 5.0)]) > 0.3  # it was walking
    assert abs(float(np.interp(6.0, t, v))) < 0.6 * float(np.interp(5.0, t, v))  # slowing
    hold = [x for x in trans if x[1] == "walking" and x[2] == "holding"]
    assert hold and 5.0 < hold[0][0] <= 5.0 + 10 * DT, trans  # stale after 3 periods + 4
    assert _balanced(rec)
    assert np.max(np.abs(rec["v_left"][t >= 6.0])) > 0  # motors on: balancing
    diag = _diag_last(_bag(bag)[contract.topic("diagnostics").name], "handrail_intent")
    assert int(diag["forces.stale"]) >= 38 and int(diag["join.forced"]) >= 38, diag


def _estop_at(tmp_path, at, duration):
    """walk_assist with /safety/estop asserted from sample ``at`` on (a level, published while
    plant_sim holds that sample, so the press lands there): _run's results and the subscriber
    count seen at each press."""
    import rclpy

    from twip_msgs_py import convert as cv  # noqa: F401  (the contract's message types)
    from twip_msgs_py.qos import qos_profile
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        node = rclpy.create_node("estop_probe", context=ctx)
        t = contract.topic("estop")
        pub = node.create_publisher(t.msg_class(), t.name, qos_profile(t))
        paused = threading.Event()
        pressed = []  # the subscriber count at each press, to tell a DDS match from a rule

        def press(graph):  # while plant_sim holds sample `at`, and from then on (a level)
            if paused.is_set():
                pub.publish(t.msg_class()(data=True))
                pressed.append(pub.get_subscription_count())

        res = _run(tmp_path, "walk_assist", duration,
                   [{"kind": "pause", "target": "clock", "t0": at, "t1": at + DT / 2,
                     "value": 3.0}], every=press, engaged=paused, mark=PAUSED)
    finally:
        rclpy.shutdown(context=ctx)
    return (*res, pressed)


def test_estop_while_walking_with_hands_on_is_a_controlled_stop_while_balancing(tmp_path):
    """/safety/estop asserted at 5 s while the walker still pushes (the scenario's hands stay on
    the handrail until 10.5 s): protective stop category 2, the cascade and the steering follow
    the supervisor's ramp to a stop instead of the intent, the hold point moves ahead to where
    the robot can stop (left where the ramp ended it lay 0.5 m behind the robot, which then
    rolled back 0.6 m towards the walker at up to 0.24 m/s), the motors keep balancing."""
    at = 5.0
    rec, info, trans, bag, died, logs, pressed = _estop_at(tmp_path, at, 10.0)
    assert died is None, died
    stop = [x for x in trans if x[2] == "protective_stop"]
    assert stop and "e-stop" in stop[0][3] and at <= stop[0][0] <= at + 2 * DT, (
        trans, f"{len(pressed)} presses, subscribers seen at the first and last: "
        f"{pressed[:1]} {pressed[-1:]}", [x for x in logs if "safety_supervisor" in x][-8:])
    tt, v = rec["t"], rec["v"]
    assert float(np.interp(at, tt, v)) > 0.3  # walking when pressed
    # the hold point never moves back and stops moving once the robot has stopped, although
    # the hands still push; the robot stops within its lean limit and stays near where it stopped
    after = tt >= at
    p_ref, p = rec["p_ref"][after], rec["p"][after] - np.interp(at, tt, rec["p"])
    assert np.all(np.diff(p_ref) >= 0.0), np.diff(p_ref).min()
    assert np.all(p_ref[tt[after] >= at + 3.0] == p_ref[-1])
    assert 0.3 < p.max() < 0.85  # 0.73 m: from 0.585 m/s, braking against the push
    assert p.max() - np.min(p[np.argmax(p):]) < 0.2  # roll-back towards the walker (was 0.6 m)
    assert np.max(np.abs(v[tt >= at + 4.0])) < 0.12  # stopped (was 0.24 m/s rolling back)
    assert _balanced(rec)
    assert np.max(np.abs(rec["v_left"][tt >= at + 1.0])) > 0  # motors on: balancing


def test_encoders_lost_while_walking_degraded_balance_and_a_controlled_stop(tmp_path):
    """No /device/encoders from 5 s on: the supervisor's stale-encoder stop (category 2, motors
    on), the cascade carries the speed on by the pitch (no wheel angles) and follows the stop
    ramp; the robot keeps balancing and slows down, no sample is lost."""
    rec, info, trans, bag = _lost_from_5_s(tmp_path, "encoders", 10.5,
                                           {"cascade": {"encoder_timeout_s": 0.1}})
    stop = [x for x in trans if x[2] == "protective_stop"]
    assert stop and "encoder" in stop[0][3] and 5.0 < stop[0][0] <= 5.0 + 5 * DT, trans
    t, v = rec["t"], rec["v"]
    assert float(np.interp(5.0, t, v)) > 0.3  # walking
    assert np.max(np.abs(v[t >= 6.5])) < 0.5 * float(np.interp(5.0, t, v))  # slowed down
    # and stays slow on the drifting pitch-carried speed (a hold point following that estimate
    # let the robot run away: 0.4 m/s at 10 s, 0.6 m/s at 10.75 s; 0.11 m/s measured as it is)
    assert np.max(np.abs(v[t >= 8.0])) < 0.2
    assert _balanced(rec)
    assert np.max(np.abs(rec["v_left"][t >= 6.0])) > 0  # motors on: balancing
    diag = _diag_last(_bag(bag)[contract.topic("diagnostics").name], "cascade")
    assert int(diag["wheels.missing"]) >= 75, diag


def test_hardware_estop_cuts_the_motors_the_supervisor_stops_and_the_loops_hold(tmp_path):
    """The MCU's hardware e-stop input asserted at 5 s while walking, released at 5.5 s
    (plant_sim's ``estop`` fault: 0 V reaches the motors, /safety/hardware_estop as mcu_bridge
    publishes it): the supervisor's category-0 stop from the next decision, latched after the
    release (no reset), the mixer's 0 V from then on, so the cascade and the steering hold
    their loops; the robot, unpowered, tips over onto the floor (``fallen``, "with the motors
    off")."""
    at, end = 5.0, 5.5
    rec, info, trans, bag, died, logs = _run(
        tmp_path, "walk_assist", 6.5, [{"kind": "estop", "target": "mcu", "t0": at,
                                        "t1": end}], record=True)
    assert died is None, died
    stop = [x for x in trans if x[2] == "protective_stop"]
    assert stop and "hardware e-stop" in stop[0][3] and at <= stop[0][0] <= at + 2 * DT, trans
    # latched after the release (no reset); the unpowered robot tips over and that is said
    assert [x[2] for x in trans[-2:]] == ["protective_stop", "fallen"], trans
    assert trans[-1][3].startswith("fall with the motors off (hardware e-stop"), trans
    t = rec["t"]
    assert float(np.interp(at, t, rec["v"])) > 0.3  # walking when the input was asserted
    gated = t >= stop[0][0]
    assert np.all(rec["v_left"][gated] == 0.0) and np.all(rec["v_right"][gated] == 0.0)
    assert np.max(np.abs(np.degrees(rec["psi"][t >= end + 0.5]))) > 25.0  # motors cut: falls
    topics = _bag(bag)
    diag = _diag_last(topics[contract.topic("diagnostics").name], "cascade")
    assert int(diag["loops.held"]) >= int(np.sum(gated)) - 3, (diag, int(np.sum(gated)))
    # plant_sim's H-bridges drove 0 V in every sample of the window, whatever came
    plant = _diag_last(topics[contract.topic("diagnostics").name], "plant_sim")
    assert int(plant["fault.estop_zeroed"]) == round((end - at) / DT), plant
    assert [m.data for _, m in topics[contract.topic("hardware_estop").name]] == \
        [False, True, False]
    assert any("fault estop: the MCU's hardware e-stop input asserted at t=5.000 s" in line
               for line in logs), logs[-20:]


# ------------------------------------------------------------------ IMU dropout: motors off
def test_imu_dropout_turns_the_motors_off_within_three_control_periods(tmp_path):
    t0, t1 = 1.5, 1.75  # 10 samples without IMU; it comes back, the stop stays latched (as
    # `fallen` once the IMU shows the unpowered robot past the fall angle: motors off either way)
    rec, info, trans, bag, died, _ = _run(
        tmp_path, "walk_assist", 4.0, [{"kind": "dropout", "target": "imu", "t0": t0,
                                        "t1": t1}])
    assert died is None, died
    t = rec["t"]
    j = int(round(t0 / DT))  # first sample without an IMU reading
    assert np.max(np.abs(rec["v_left"][j - 5:j])) > 0  # the motors were driving before
    # 0 V from the 3rd period on: plant_sim's MCU watchdog (no command for 100 ms) ...
    off = np.abs(rec["v_left"][j + 3:]) + np.abs(rec["v_right"][j + 3:])
    assert len(off) > 20 and np.all(off == 0.0), (t[j + 3:][off != 0], off[off != 0], trans)
    # ... and the supervisor's stale-IMU stop (category 0), decided for t0 + 3 T, latched: the
    # controllers run again once the IMU is back at t1, the mixer keeps the motors off
    stop = [x for x in trans if x[2] == "protective_stop"]
    assert stop and "stale IMU" in stop[0][3] and stop[0][0] <= t0 + 3 * DT + 1e-9, trans
    after = [x for x in trans if x[0] > stop[0][0]]  # no reset: at most the fall is said
    assert all(x[2] == "fallen" and x[3].startswith("fall with the motors off (stale IMU")
               for x in after), trans
    assert np.all(np.isfinite(rec["psi_ref"][t > t1 + 0.05]))  # the cascade computes again
    # with the motors off the robot falls and then lies on the floor (plant_sim's floor
    # contact, config/sim.yaml floor_contact_deg), not swinging through it
    from twip_sim._cfg import load_sim_config
    floor = load_sim_config()["floor_contact_deg"]
    psi = np.degrees(rec["psi"])
    assert np.max(np.abs(psi)) <= floor + 1e-6, np.max(np.abs(psi))
    assert abs(psi[-1]) == pytest.approx(floor, abs=1e-6), psi[-20:]


# ------------------------------------------------------------------ SIGKILL of a controller
KILL_AT = 2.0  # sim s: plant_sim holds this sample (a `pause` fault) while the test kills
PAUSED = "fault pause:"


def _killer(name, paused):
    """A run_graph ``every`` hook: SIGKILL ``name`` while plant_sim holds sample KILL_AT, then
    let plant_sim finish the run (the watchdogs act on the robot meanwhile)."""
    state = {}

    def watch(graph):
        if not paused.is_set():
            return
        if "killed" not in state:
            os.killpg(graph.procs[name].pid, signal.SIGKILL)
            graph.procs[name].wait(timeout=10)
            state["killed"] = True
        graph.procs["plant_sim"].wait(timeout=60)
    return watch


@pytest.mark.parametrize("victim,over", [
    ("mixer", {"plant_sim": {"step_deadline": 0.05}}),  # no commands: plant_sim's MCU watchdog
    ("cascade", {"mixer": {"input_timeout_s": 0.03}, "plant_sim": {"step_deadline": 1.0}}),
])
def test_killed_controller_zero_voltage_within_100_ms_and_the_dead_node_is_named(
        tmp_path, victim, over):
    paused = threading.Event()
    pause = {"kind": "pause", "target": "clock", "t0": KILL_AT, "t1": KILL_AT + DT / 2,
             "value": 3.0}  # wall s: ample time for the 50 ms supervision poll to kill
    rec, info, trans, bag, died, logs = _run(tmp_path, "walk_assist", 4.0, faults=[pause],
                                             over=over, every=_killer(victim, paused),
                                             engaged=paused, mark=PAUSED)
    assert died is not None and died.name == victim and died.code == -signal.SIGKILL, died
    if shm_clean.find_tool() is not None:  # /dev/shm cleaned once after the killed node
        said = [ln for ln in logs if ln.startswith("[launcher] ") and
                "ended by a signal: fastdds shm clean removed" in ln]
        assert len(said) == 1 and victim in said[0].split(" ended by")[0], logs[-5:]
    t, vl, vr = rec["t"], rec["v_left"], rec["v_right"]
    if victim == "mixer":
        fresh = rec["cmd_fresh"] > 0
    else:  # the cascade's last state marks its last sample (the mixer answered every sample)
        fresh = np.isfinite(rec["psi_ref"])
    j = int(np.nonzero(fresh)[0][-1])  # the last sample with the dead node's output
    assert t[j] == pytest.approx(KILL_AT - DT), "killed while plant_sim held sample KILL_AT"
    zero = (vl == 0.0) & (vr == 0.0)
    first_missing = t[j + 1]
    assert np.all(zero[t > first_missing + 0.1 + 1e-9]), "voltage after the watchdog time"
    z = int(np.nonzero(zero[j + 1:])[0][0]) + j + 1
    assert t[z] - first_missing <= 0.1 + 1e-9
    assert np.all(zero[z:])


# ------------------------------------------------------------------ the user lets go; a push
def test_letting_go_while_walking_stops_within_half_a_metre_and_keeps_balancing(tmp_path):
    rec, info, trans, bag, died, _ = _run(tmp_path, "walk_assist", 12.5)
    assert died is None, died
    t = rec["t"]
    assert abs(float(np.interp(10.0, t, rec["v"]))) > 0.2  # walking when letting go
    p_go = float(np.interp(10.0, t, rec["p"]))  # the hands start to let go at 10 s
    after = rec["p"][t >= 10.0]
    assert np.max(np.abs(after - p_go)) < 0.5  # stops within half a metre (and rolls back)
    assert abs(float(np.interp(12.5, t, rec["v"]))) < abs(float(np.interp(10.0, t, rec["v"])))
    assert _balanced(rec)
    assert _states_at(trans, 12.5) == "holding", trans
    assert np.max(np.abs(rec["v_left"][t >= 11.0])) > 0  # still balancing: motors on


def test_push_at_handrail_height_keeps_the_robot_balanced(tmp_path):
    rec, info, trans, bag, died, _ = _run(tmp_path, "push", 7.0)
    assert died is None, died
    t = rec["t"]
    assert _balanced(rec, max_deg=15.0)
    sel = t >= 5.0
    assert np.max(np.abs(rec["v"][sel])) > 0.05  # the push moved it
    assert np.max(np.abs(np.degrees(rec["psi"][t >= 6.5]))) < 5.0
    assert _states_at(trans, 7.0) in ("balancing", "holding"), trans
    assert not [x for x in trans if x[2] in ("protective_stop", "fallen")], trans


# ------------------------------------------------------------------ the fault program (pure)
def test_fault_program_applies_each_kind_only_in_its_window_and_refuses_bad_specs(tmp_path):
    from twip_msgs_py.convert import pitch_yaw_to_quat, quat_to_pitch_yaw
    from twip_sim.faults import FaultError, FaultProgram
    fp = FaultProgram.from_spec(json.dumps(NONFATAL + [
        {"kind": "dropout", "target": "imu", "t0": 9.0, "t1": 9.1}]))
    q = pitch_yaw_to_quat(0.02, 0.3)
    assert fp.imu(1.9, q) == q
    psi, phi = quat_to_pitch_yaw(fp.imu(2.0, q))
    assert psi == pytest.approx(0.02 + BIAS, abs=1e-12) and phi == pytest.approx(0.3, abs=1e-12)
    assert fp.encoders(1.0, (5.0, 7.0), 4096) == (4096.0, 4096.0)  # impossible: >= 4096
    assert fp.encoders(1.05, (5.0, 7.0), 4096) == (5.0, 7.0)  # t1 is exclusive
    assert fp.delay("imu", 1.5) == 0.04 and fp.delay("imu", 1.75) == 0.0
    assert fp.handrail(5.0, (900.0, 950.0)) == (0.0, 0.0)
    one = FaultProgram.from_spec([
        {"kind": "unplug", "target": "handrail_left", "t0": 1.0, "t1": 2.0},
        {"kind": "unplug", "target": "handrail_right", "t0": 1.5, "t1": 3.0, "value": 7}])
    assert [one.handrail(t, (900.0, 950.0)) for t in (0.9, 1.0, 1.5, 2.0, 3.0)] == [
        (900.0, 950.0), (0.0, 950.0), (0.0, 7.0), (900.0, 7.0), (900.0, 950.0)]
    assert one.counts == {"unplug/handrail_left": 2, "unplug/handrail_right": 2}
    assert fp.dropped("imu", 9.05) and not fp.dropped("imu", 9.1)
    assert fp.counts["bias/imu"] == 1 and fp.counts["glitch/encoders"] == 1
    hold = FaultProgram.from_spec([{"kind": "pause", "target": "clock", "t0": 2.0, "t1": 2.01,
                                     "value": 3.0}])
    assert (hold.pause(1.975), hold.pause(2.0), hold.pause(2.025)) == (0.0, 3.0, 0.0)
    cut = FaultProgram.from_spec([{"kind": "estop", "target": "mcu", "t0": 5.0, "t1": 5.5}])
    assert [cut.estop(t) for t in (4.975, 5.0, 5.475, 5.5)] == [False, True, True, False]
    assert not FaultProgram.from_spec("")
    f = tmp_path / "faults.yaml"
    f.write_text("- {kind: dropout, target: encoders, t0: 1.0, t1: 2.0}\n")
    assert FaultProgram.from_spec(str(f)).dropped("encoders", 1.5)
    for bad, word in (('[{"kind": "melt", "target": "imu", "t0": 0, "t1": 1}]', "kind"),
                      ('[{"kind": "bias", "target": "encoders", "t0": 0, "t1": 1}]', "target"),
                      ('[{"kind": "dropout", "target": "imu", "t0": 2, "t1": 1}]', "t0"),
                      ('[{"kind": "delay", "target": "imu", "t0": 0, "t1": 1, "value": 3}]',
                       "value"),
                      ('[{"kind": "dropout", "target": "imu", "t0": 0}]', "t1"),
                      ('[{"kind": "pause", "target": "clock", "t0": 0, "t1": 1}]', "value"),
                      ('[{"kind": "pause", "target": "imu", "t0": 0, "t1": 1, "value": 1}]',
                       "target"),
                      ('[{"kind": "dropout", "target": "handrail_left", "t0": 0, "t1": 1}]',
                       "target"),
                      ('[{"kind": "dropout", "target": "imu", "t0": 0, "t1": 1, "x": 1}]', "x"),
                      ('[{"kind": "estop", "target": "imu", "t0": 0, "t1": 1}]', "target"),
                      # accepted and misread before: a bool as a time, a glitch that reads a
                      # valid count (4096 - 1), two overlapping faults of which one acted
                      ('[{"kind": "dropout", "target": "imu", "t0": true, "t1": 2}]',
                       "t0=True: a finite number"),
                      ('[{"kind": "glitch", "target": "encoders", "t0": 0, "t1": 1, '
                       '"value": -1}]', "value=-1: a whole number >= 0"),
                      ('[{"kind": "glitch", "target": "encoders", "t0": 0, "t1": 1, '
                       '"value": 2.5}]', "value=2.5"),
                      # an unplugged channel's count: a 12-bit ADC reading, whole
                      ('[{"kind": "unplug", "target": "handrail", "t0": 0, "t1": 1, '
                       '"value": -3}]', "value=-3: the ADC count"),
                      ('[{"kind": "unplug", "target": "handrail", "t0": 0, "t1": 1, '
                       '"value": 5000}]', r"0\.\.4095"),
                      ('[{"kind": "unplug", "target": "handrail_left", "t0": 0, "t1": 1, '
                       '"value": 7.5}]', "value=7.5"),
                      ('[{"kind": "bias", "target": "imu", "t0": 0, "t1": 10, "value": 0.02},'
                       ' {"kind": "bias", "target": "imu", "t0": 5, "t1": 6, "value": 0.5}]',
                       r"bias/imu over \[0, 10\) and \[5, 6\) overlap"),
                      ("no/such/file.yaml", "file")):
        with pytest.raises(FaultError, match=word):
            FaultProgram.from_spec(bad)


# ------------------------------------------------------------------ twip launch --backend emulated
def test_twip_launch_backend_emulated_runs_the_serial_path_with_the_supervisor(tmp_path):
    """The emulated graph of `twip launch` (twip_drivers.emulated_graph): the plant behind the
    pty devices, the serial bridges, the supervisor armed and engaged, the robot balanced."""
    import subprocess
    import sys
    run = tmp_path / "run"
    out = subprocess.run([sys.executable, "-m", "twip_bringup.cli", "launch", "--backend",
                          "emulated", "--duration", "1.5", "--record", str(run)],
                         capture_output=True, text=True, timeout=180)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-2000:]
    assert "balanced: True" in out.stdout and "0 missed deadlines" in out.stdout, out.stdout
    assert "[mcu_bridge]" in out.stdout and "[imu_bridge]" in out.stdout
    assert "armed -> balancing" in out.stdout
    rec, info = L.load_record(run / "run")
    assert np.all(rec["cmd_fresh"] == 1.0)  # every command came through the emulated MCU
    topics = _bag(run / "bag")
    assert len(topics[contract.topic("safety_state").name]) >= len(rec["t"]) - 2


def test_sensors_lost_while_walking_in_realtime_are_a_controlled_stop_not_a_fall(tmp_path):
    """Realtime, as on the robot: the encoders and the force sensors go silent at 5 s. The
    stages that waited their input timeout (50-60 ms, beyond the 25 ms period) for a missing
    input in every sample made every command miss its deadline, and the robot fell within
    0.65 s (measured before StampJoin.skip_absent, each fault alone: fallen at 5.625-5.65 s).
    Now only the samples of the first timeout miss, and it stops while balancing."""
    rec, info, trans, bag, died, _ = _run(
        tmp_path, "walk_assist", 7.5, [{"kind": "dropout", "target": target, "t0": 5.0,
                                        "t1": 60.0} for target in ("encoders", "handrail")],
        mode="realtime")
    assert died is None, died
    t, v = rec["t"], rec["v"]
    fresh = rec["cmd_fresh"].astype(bool)
    if np.sum(~fresh[t < 5.0]) > 2:  # a realtime run needs the machine: not this time
        pytest.skip(f"{int(np.sum(~fresh[t < 5.0]))} commands late before the fault: the "
                    "machine was too loaded for a realtime run")
    assert float(np.interp(5.0, t, v)) > 0.3  # walking
    assert not any(x[2] == "fallen" for x in trans), trans
    assert _balanced(rec)
    # the samples of the first timeouts (the cascade's, then the intent's in series, two
    # samples each before an input counts as absent: 5 measured, 7 in a clean-clone CI on a
    # slower machine; 3-5 for each fault alone), then none
    late = ~fresh[t >= 5.0]
    assert np.sum(late) <= 9 and np.sum(late[t[t >= 5.0] >= 5.5]) <= 1, np.flatnonzero(late)
    assert np.max(np.abs(v[t >= 7.0])) < 0.5 * float(np.interp(5.0, t, v))  # stopping
    assert np.max(np.abs(rec["v_left"][t >= 6.0])) > 0  # motors on: balancing


def test_estop_just_after_letting_go_puts_the_learnt_lean_back(tmp_path):
    """/safety/estop at 10.5 s, as the walker's hands come off the handrail (walk_assist: 7.5 N
    per grip down to 0 over 10-10.5 s): the walk ends inside the supervisor's stop ramp, but
    with the hands off (the decision's hands_on), so the velocity loop puts back the lean it
    learnt against the push, as after a plain let-go. It kept it, as it must while hands may
    still push, and the robot rolled back further towards the walker."""
    at = 10.5
    rec, info, trans, bag, died, logs, pressed = _estop_at(tmp_path, at, 12.4)
    assert died is None, died
    stop = [x for x in trans if x[2] == "protective_stop"]
    assert stop and "e-stop" in stop[0][3] and at <= stop[0][0] <= at + 2 * DT, trans
    tt = rec["t"]
    p = rec["p"][tt >= at]
    back = p.max() - np.min(p[np.argmax(p):])
    assert back < 0.05, back  # towards the walker by 12.4 s: 0.014 m; 0.094 m with it kept
    assert _balanced(rec)
