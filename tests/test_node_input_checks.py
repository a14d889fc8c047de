"""What a node does with input that is well-formed on the wire but wrong.

- /safety/state gates the motors: ``state_from_msg`` refuses a decision whose keys the mixer,
  cascade and steering read are missing, mistyped, non-finite, or stamped far ahead.
- /joint_states beyond the physical bounds is refused before the odometry sees it.
- /goal_pose stamped beyond max_future is refused (it would wait for its sample for good).
- A message that passes its checks but fails in a node's handler is counted
  (``KEY.handler_errors``, /diagnostics ERROR, the traceback logged once) and the node keeps
  running: a real process over real DDS (tests/failing_handler_node.py).
"""
import math
import pathlib
import signal
import time

import pytest
from diagnostic_msgs.msg import DiagnosticStatus

from twip_control.nodes.supervisor import NAME, state_from_msg
from twip_msgs_py import convert as cv

HERE = pathlib.Path(__file__).resolve().parent
GOOD = {"state": "balancing", "motors_enabled": True, "stop_request": False, "estop": False,
        "v_ff": 0.25, "yaw_rate_ff": 0.0, "imu_age_s": 0.0, "encoder_age_s": 0.025,
        "force_age_s": math.inf, "reason": "engaged", "sample": 4}


def _msg(stamp_ns=100_000_000, **changes):
    values = dict(GOOD)
    for k, v in changes.items():
        if v is None:
            values.pop(k)
        else:
            values[k] = v
    return cv.diagnostics_to_msg(stamp_ns, NAME, DiagnosticStatus.OK, "balancing: engaged",
                                 values)


def test_a_good_decision_reads_back_typed():
    d = state_from_msg(_msg())
    assert d["stamp_ns"] == 100_000_000 and d["state"] == "balancing"
    assert d["motors_enabled"] is True and d["estop"] is False and d["sample"] == 4
    assert d["v_ff"] == 0.25 and d["force_age_s"] == math.inf


@pytest.mark.parametrize("changes, words", [
    ({"motors_enabled": None}, "motors_enabled=None: expected True or False"),
    ({"motors_enabled": 1}, "motors_enabled='1': expected True or False"),
    ({"estop": "yes"}, "estop='yes'"),
    ({"state": "armd"}, "state='armd': not one of"),
    ({"state": None}, "state=None"),
    ({"v_ff": math.nan}, "v_ff='nan'"),
    ({"v_ff": math.inf}, "v_ff='inf': expected a finite number"),
    ({"yaw_rate_ff": "fast"}, "yaw_rate_ff='fast': expected a number"),
    ({"imu_age_s": math.nan}, "imu_age_s='nan'"),
    ({"encoder_age_s": None}, "encoder_age_s=None"),
])
def test_a_decision_with_a_bad_value_is_refused_naming_it(changes, words):
    with pytest.raises(cv.ContractError, match="/safety/state") as e:
        state_from_msg(_msg(**changes))
    assert words in str(e.value)


def test_a_decision_stamped_far_ahead_is_refused_one_period_ahead_is_not():
    now = 1_000_000_000
    assert state_from_msg(_msg(now + 25_000_000), now_ns=now, max_future=0.05)["state"]
    with pytest.raises(cv.ContractError, match="ahead of now"):
        state_from_msg(_msg(now + 10**18), now_ns=now, max_future=0.05)


def test_a_value_named_stamp_ns_cannot_replace_the_checked_header_stamp():
    now = 1_000_000_000
    forged = cv.diagnostics_to_msg(now, NAME, DiagnosticStatus.OK, "balancing: engaged",
                                   {**GOOD, "stamp_ns": 9 * 10**18})
    with pytest.raises(cv.ContractError, match="stamp_ns='9000000000000000000': a reserved key"):
        state_from_msg(forged, now_ns=now, max_future=0.05)


def test_a_status_of_another_node_is_not_a_decision():
    msg = cv.diagnostics_to_msg(0, "mixer", DiagnosticStatus.OK, "ok", GOOD)
    with pytest.raises(cv.ContractError, match="no status named 'safety_supervisor'"):
        state_from_msg(msg)


def test_joint_states_beyond_the_physical_bounds_are_refused():
    ok = cv.joints_to_msg("joint_states", 0, position=(1.0, 2.0), velocity=(150.0, -150.0))
    assert cv.joints_from_msg(ok, "joint_states", require=("position", "velocity"),
                              limits=cv.WHEEL_JOINT_LIMITS).velocity == (150.0, -150.0)
    bad = cv.joints_to_msg("joint_states", 0, position=(1.0, 2.0), velocity=(1e308, 0.0))
    with pytest.raises(cv.ContractError, match=r"velocity\[0\]"):
        cv.joints_from_msg(bad, "joint_states", require=("position", "velocity"),
                           limits=cv.WHEEL_JOINT_LIMITS)


def test_a_failing_handler_is_counted_and_the_node_keeps_running():
    from std_msgs.msg import Bool

    from node_probe import NodeProbe
    with NodeProbe([str(HERE / "failing_handler_node.py")], "failing_handler_probe") as p:
        pub = p.publisher("estop", Bool)

        def diag():
            return p.status("failing_handler")

        p.until(lambda: "handled" in diag() and pub.get_subscription_count() > 0, "the node")
        for data in (True, False, True, False):  # two failures, two good messages
            pub.publish(Bool(data=data))
            p.until(lambda: int(diag().get("estop.received", 0)) >= 1, "the first message")
            time.sleep(0.05)
        p.until(lambda: diag().get("handled") == "2" and diag().get("estop.handler_errors")
                == "2", "both good messages handled after both failures")
        assert diag()["level"] == DiagnosticStatus.ERROR
        assert "/safety/estop: OverflowError: a value the handler cannot use" in \
            diag()["message"]
    assert p.returncode in (0, -signal.SIGINT), p.output
    assert p.output.count("Traceback") == 1, p.output  # the first failure, then one line
    assert "counted in estop.handler_errors; the node keeps running" in p.output


def test_a_goal_stamped_far_ahead_is_refused_an_old_one_is_not():
    def parse_goal(msg, now_ns, max_future):  # as handrail_intent subscribes: check_age "future"
        return cv.goal_from_msg(msg, now_ns=now_ns, max_age=math.inf, max_future=max_future)
    now = 30_000_000_000
    q = cv.pitch_yaw_to_quat(0.0, 0.5)
    old = cv.goal_to_msg(0, 1.0, 2.0, 0.5)
    assert parse_goal(old, now, 0.05)[:3] == (0, 1.0, 2.0)
    ahead = cv.goal_to_msg(now + 25_000_000, 1.0, 2.0, 0.5)  # /clock lags by a period: fine
    assert parse_goal(ahead, now, 0.05)[3] == pytest.approx(cv.quat_to_pitch_yaw(q)[1])
    wall = cv.goal_to_msg(1_765_000_000 * 10**9, 1.0, 2.0, 0.5)  # wall clock into sim time
    with pytest.raises(cv.ContractError, match="/goal_pose: stamp .* ahead of now"):
        parse_goal(wall, now, 0.05)


def test_a_goal_beyond_the_contract_s_bound_is_refused_naming_the_value():
    far = cv.goal_to_msg(0, 1.0, 2.0, 0.5)
    far.pose.position.x = 1e308  # finite, and the go-to planner would turn and drive to it
    with pytest.raises(cv.ContractError, match=r"/goal_pose: position.x=1e\+308 outside "
                                               r"\[-1000.0, 1000.0\]"):
        cv.goal_from_msg(far)
    with pytest.raises(cv.ContractError, match="position.y"):
        cv.goal_to_msg(0, 1.0, -2e3, 0.0)


def test_a_node_declares_only_the_common_parameters_it_names():
    import rclpy

    from twip_msgs_py.node_tools import ConfigError, ShellNode
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        node = ShellNode("common_probe", common=("diagnostics_period",), context=ctx)
        assert node.has_parameter("diagnostics_period") and not node.has_parameter("max_age")
        assert node.p["max_age"] == 0.1  # the default, not a parameter
        node.destroy_node()
        with pytest.raises(ConfigError, match=r"common parameter\(s\) \['max_agee'\]"):
            ShellNode("common_probe2", common=("max_agee",), context=ctx)
    finally:
        rclpy.shutdown(context=ctx)
