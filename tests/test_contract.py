"""The interface contract: exact round trips and every kind of rejection, and docs/topics.md."""
import math
import pathlib
import subprocess
import sys

import pytest

from twip_msgs_py import contract
from twip_msgs_py import convert as cv
from twip_msgs_py.convert import ContractError

ROOT = pathlib.Path(__file__).resolve().parents[1]
T = 25_000_000  # one 0.025 s period in ns


def test_every_topic_is_complete_and_its_type_imports():
    names = set()
    for t in contract.TOPICS.values():
        assert t.name.startswith("/") and t.name not in names
        names.add(t.name)
        assert t.qos in (contract.SENSOR, contract.COMMAND, contract.LATCHED)
        assert t.units and t.description and t.publisher
        cls = t.msg_class()
        assert cls.__name__ == t.msg_type.split("/")[-1]
        if t.frame_id:
            assert hasattr(cls(), "header"), t.name


def test_control_path_topics_carry_a_stamp():
    for key in ("device_imu", "device_encoders", "device_handrail", "device_motor_cmd", "imu",
                "joint_states", "handrail_left", "handrail_right", "intent", "balance_voltage",
                "steering_voltage"):
        assert hasattr(contract.topic(key).msg_class()(), "header"), key


def test_unknown_topic_key_names_it():
    with pytest.raises(KeyError, match="no topic 'nope'"):
        contract.topic("nope")


def test_stamp_round_trip_is_exact():
    for k in (0, 1, 39, 40, 12345):
        ns = cv.sample_stamp_ns(k, T)
        assert cv.stamp_to_ns(cv.ns_to_stamp(ns)) == ns
    assert cv.period_to_ns(0.025) == T
    with pytest.raises(ContractError, match="negative"):
        cv.ns_to_stamp(-1)
    with pytest.raises(ContractError, match="period"):
        cv.period_to_ns(float("nan"))


def test_imu_round_trip_exact():
    q = cv.pitch_yaw_to_quat(0.1234567890123, -0.5)
    m = cv.imu_to_msg(3 * T, q, (0.1, -0.2, 0.3), (0.0, 0.1, 9.81))
    s = cv.imu_from_msg(m, now_ns=3 * T, max_age=0.05)
    assert s.stamp_ns == 3 * T and s.orientation == q
    assert s.angular_velocity == (0.1, -0.2, 0.3) and s.linear_acceleration == (0.0, 0.1, 9.81)
    psi, phi = cv.quat_to_pitch_yaw(s.orientation)
    assert psi == pytest.approx(0.1234567890123, abs=1e-15)
    assert phi == pytest.approx(-0.5, abs=1e-15)
    assert m.header.frame_id == contract.FRAME_IMU


def test_imu_rejections():
    q = cv.pitch_yaw_to_quat(0.0, 0.0)
    with pytest.raises(ContractError, match=r"angular_velocity\[1\]=nan is not finite"):
        cv.imu_to_msg(0, q, (0.0, float("nan"), 0.0))
    with pytest.raises(ContractError, match="norm"):
        cv.imu_to_msg(0, (0.0, 0.0, 0.0, 2.0), (0.0, 0.0, 0.0))
    with pytest.raises(ContractError, match=r"angular_velocity\[2\]=100.0 outside"):
        cv.imu_to_msg(0, q, (0.0, 0.0, 100.0))
    m = cv.imu_to_msg(T, q, (0.0, 0.0, 0.0))
    m.header.frame_id = "base_link"
    with pytest.raises(ContractError, match="frame_id 'base_link', expected 'imu_link'"):
        cv.imu_from_msg(m)
    m = cv.imu_to_msg(T, q, (0.0, 0.0, 0.0))
    with pytest.raises(ContractError, match="stale message"):
        cv.imu_from_msg(m, now_ns=10 * T, max_age=0.05)
    with pytest.raises(ContractError, match="ahead of now"):
        cv.imu_from_msg(m, now_ns=0, max_age=0.05, max_future=0.01)
    m.angular_velocity.x = float("inf")
    with pytest.raises(ContractError, match=r"/imu/data: angular_velocity\[0\]=inf"):
        cv.imu_from_msg(m)


def test_joint_states_round_trip_and_rejections():
    m = cv.joints_to_msg("joint_states", 2 * T, position=(1.5, -2.25), velocity=(0.1, 0.2))
    s = cv.joints_from_msg(m, "joint_states", require=("position", "velocity"))
    assert s.position == (1.5, -2.25) and s.velocity == (0.1, 0.2) and s.effort == ()
    assert s.names == contract.WHEEL_JOINTS and s.stamp_ns == 2 * T
    bad = cv.joints_to_msg("joint_states", 0, position=(1.0, 2.0))
    bad.name = ["right_wheel_joint", "left_wheel_joint"]
    with pytest.raises(ContractError, match="joint names"):
        cv.joints_from_msg(bad, "joint_states")
    short = cv.joints_to_msg("joint_states", 0, position=(1.0, 2.0))
    with pytest.raises(ContractError, match="velocity has 0 values, expected 2"):
        cv.joints_from_msg(short, "joint_states", require=("position", "velocity"))
    with pytest.raises(ContractError, match="position has 1 values"):
        cv.joints_to_msg("joint_states", 0, position=(1.0,))


def test_motor_and_channel_voltages():
    m = cv.motor_cmd_to_msg(7 * T, 1.25, -3.5)
    assert cv.motor_cmd_from_msg(m) == (7 * T, 1.25, -3.5)
    with pytest.raises(ContractError, match=r"effort\[0\]=30.0 outside \[-24.0, 24.0\]"):
        cv.motor_cmd_to_msg(0, 30.0, 0.0)
    with pytest.raises(ContractError, match=r"effort\[1\]=6.0 outside \[-5.0, 5.0\]"):
        cv.motor_cmd_from_msg(cv.motor_cmd_to_msg(0, 1.0, 6.0), limit=5.0)
    for key in ("balance_voltage", "steering_voltage"):
        m = cv.voltage_to_msg(key, 4 * T, -0.123456789)
        assert cv.voltage_from_msg(m, key) == (4 * T, -0.123456789)
        m.effort[0] = float("nan")
        with pytest.raises(ContractError, match="not finite"):
            cv.voltage_from_msg(m, key)


def test_forces_goal_intent_odometry():
    m = cv.force_to_msg("handrail_left", 5 * T, 12.5)
    assert m.header.frame_id == contract.FRAME_HANDRAIL_LEFT
    assert cv.force_from_msg(m, "handrail_left") == (5 * T, 12.5)
    with pytest.raises(ContractError, match="frame_id 'handrail_left_link'"):
        cv.force_from_msg(m, "handrail_right")
    with pytest.raises(ContractError, match="force.x=1000.0 outside"):
        cv.force_to_msg("handrail_left", 0, 1000.0)
    m.wrench.torque.z = float("nan")
    with pytest.raises(ContractError, match="torque.z=nan"):
        cv.force_from_msg(m, "handrail_left")

    g = cv.goal_from_msg(cv.goal_to_msg(T, 0.7071, 0.7071, math.pi / 4))
    assert g[:3] == (T, 0.7071, 0.7071) and g[3] == pytest.approx(math.pi / 4, abs=1e-15)
    gm = cv.goal_to_msg(T, 1.0, 0.0, 0.0)
    gm.header.frame_id = "map"
    with pytest.raises(ContractError, match="frame_id 'map', expected 'odom'"):
        cv.goal_from_msg(gm)

    s = cv.IntentSample(9 * T, 0.105, -0.05, 0.0, 0.0)
    assert cv.intent_from_msg(cv.intent_to_msg(s)) == s
    with pytest.raises(ContractError, match="e_p=inf"):
        cv.intent_to_msg(cv.IntentSample(0, float("inf"), 0.0))

    o = cv.OdomSample(3 * T, 1.0, -0.5, 0.3, 0.25, -0.1, 0.02, 0.01)
    back = cv.odom_from_msg(cv.odom_to_msg("odom", o), "odom")
    assert (back.stamp_ns, back.x, back.y, back.v, back.yaw_rate, back.pitch_rate) == \
        (o.stamp_ns, o.x, o.y, o.v, o.yaw_rate, o.pitch_rate)
    assert back.yaw == pytest.approx(0.3, abs=1e-14) and back.pitch == pytest.approx(0.02,
                                                                                     abs=1e-14)
    om = cv.odom_to_msg("odom", o)
    om.child_frame_id = "imu_link"
    with pytest.raises(ContractError, match="child_frame_id"):
        cv.odom_from_msg(om, "odom")


def test_clock_and_diagnostics():
    assert cv.clock_from_msg(cv.clock_to_msg(123 * T)) == 123 * T
    from diagnostic_msgs.msg import DiagnosticStatus
    d = cv.diagnostics_to_msg(T, "mixer", DiagnosticStatus.OK, "ok", {"inputs": 3, "missed": 0})
    assert cv.diagnostics_from_msg(d) == {"mixer": {"inputs": "3", "missed": "0"}}
    with pytest.raises(ContractError, match="level"):
        cv.diagnostics_to_msg(T, "mixer", 7, "x", {})


def test_docs_topics_md_is_generated_from_the_contract():
    text = (ROOT / "docs" / "topics.md").read_text()
    out = subprocess.run([sys.executable, "-c", "import argparse, sys; "
                          "from twip_bringup import cmd_topics; "
                          "sys.exit(cmd_topics.run(argparse.Namespace(markdown=True)))"],
                         check=True, capture_output=True, text=True).stdout
    assert out == contract.markdown_table()
    assert out in text, "docs/topics.md is stale: regenerate with `twip topics --markdown`"
    for t in contract.TOPICS.values():
        assert f"`{t.name}`" in text


def test_cascade_state_carries_w_and_reads_the_older_layout():
    vals = (0.01, 0.3, 0.5, 0.4, 0.29, 0.31)
    stamp, got = cv.cascade_state_from_msg(cv.cascade_state_to_msg(7, vals))
    assert stamp == 7 and got == dict(zip(cv.CASCADE_STATE, vals))
    old = cv.joints_to_msg("cascade_state", 7, position=vals[:5],  # a bag from before w
                           names=cv.CASCADE_STATE_BEFORE_W)
    _, got = cv.cascade_state_from_msg(old)
    assert math.isnan(got.pop("w")) and got == dict(zip(cv.CASCADE_STATE_BEFORE_W, vals[:5]))
    bad = cv.cascade_state_to_msg(7, vals)
    bad.name = ["psi_ref", "v_ref", "p_ref", "p", "w", "v"]
    with pytest.raises(ContractError, match="joint names"):
        cv.cascade_state_from_msg(bad)


def test_fields_a_conversion_does_not_return_are_still_checked():
    """A reviewer's harness: NaN in a covariance, in position.z, in twist.linear.y; 1e300 m of
    odometry; an upside-down (180 deg roll) odometry read as upright; a goal pitched 90 deg
    read as yaw 0; nanosec 3999999999; orientation_covariance[0] = -1 (no orientation)."""
    nan, inf = float("nan"), float("inf")
    q = cv.pitch_yaw_to_quat(0.1, 0.2)

    def imu(**edit):
        m = cv.imu_to_msg(1000, q, (0.0, 0.1, 0.0))
        for k, v in edit.items():
            getattr(m, k)[0] = v
        return m
    cv.imu_from_msg(imu())
    for bad, words in ((imu(orientation_covariance=nan), "orientation_covariance[0]=nan"),
                       (imu(linear_acceleration_covariance=inf), "not finite"),
                       (imu(orientation_covariance=-1.0), "no orientation estimate")):
        with pytest.raises(ContractError, match=words.replace("[", r"\[").replace("]", r"\]")):
            cv.imu_from_msg(bad)
    m = imu()
    m.header.stamp.nanosec = 3_999_999_999
    with pytest.raises(ContractError, match="nanosec=3999999999"):
        cv.imu_from_msg(m)

    def odom():
        return cv.odom_to_msg("odom", cv.OdomSample(1000, 1.0, 2.0, 0.3, 0.4, 0.1, 0.05, 0.0))
    cv.odom_from_msg(odom(), "odom")
    for edit, words in ((lambda m: setattr(m.pose.pose.position, "z", nan), "not finite"),
                        (lambda m: setattr(m.twist.twist.linear, "y", inf), "not finite"),
                        (lambda m: m.pose.covariance.__setitem__(0, nan), "pose.covariance"),
                        (lambda m: setattr(m.pose.pose.position, "x", 1e300), "position.x"),
                        (lambda m: setattr(m.twist.twist.linear, "x", 1e300), "linear.x"),
                        (lambda m: [setattr(m.pose.pose.orientation, c, v) for c, v in
                                    zip("xyzw", (1.0, 0.0, 0.0, 0.0))], "rolled 180")):
        m = odom()
        edit(m)
        with pytest.raises(ContractError, match=words):
            cv.odom_from_msg(m, "odom")
    g = cv.goal_to_msg(1000, 1.0, 2.0, 0.5)
    cv.goal_from_msg(g)
    qp = cv.pitch_yaw_to_quat(math.pi / 2 - 1e-3, 0.7)
    (g.pose.orientation.x, g.pose.orientation.y, g.pose.orientation.z,
     g.pose.orientation.w) = qp
    with pytest.raises(ContractError, match="pitched 89.9 deg"):
        cv.goal_from_msg(g)
    t = cv.intent_to_msg(cv.IntentSample(1000, 0.0, 0.0, 0.2, 0.1))
    t.twist.angular.y = inf
    with pytest.raises(ContractError, match="angular.y"):
        cv.intent_from_msg(t)
