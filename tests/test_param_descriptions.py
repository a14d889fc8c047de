"""A node's parameters carry the comment of their line in config/ as description, over the real
parameter service (what `ros2 param describe` calls), and the comment reader's rules."""
import os
import signal
import subprocess
import sys
import time

import pytest

from twip_msgs_py.config_comments import describe, file_comments


def test_comments_of_keys_continuations_and_quotes(tmp_path):
    f = tmp_path / "x.yaml"
    f.write_text(
        "# file header\n"
        "node_a:\n"
        "  ros__parameters:\n"
        "    gain: 2.0          # the gain, 1/s\n"
        "                       # (Eq. 15)\n"
        "    plain: 1.0\n"
        "    # a block comment about the next group: no key's\n"
        "    group:\n"
        "      limit_v: 5.0     # |V| <= 5 V\n"
        "    name: \"a#b\"       # a '#' inside quotes is the value\n"
        "/**:\n"
        "  ros__parameters:\n"
        "    shared_s: 0.1      # shared by every node\n")
    c = file_comments(f)
    assert c == {("node_a", "gain"): "the gain, 1/s (Eq. 15)",
                 ("node_a", "group.limit_v"): "|V| <= 5 V",
                 ("node_a", "name"): "a '#' inside quotes is the value",
                 ("/**", "shared_s"): "shared by every node"}
    assert describe("node_a", "gain", tmp_path) == "the gain, 1/s (Eq. 15) (x.yaml)"
    assert describe("node_b", "shared_s", tmp_path) == "shared by every node (x.yaml)"
    assert describe("node_b", "group.limit_v", tmp_path) is None  # node_a's key, not node_b's
    assert describe("node_a", "plain", tmp_path) is None


def test_a_running_node_describes_its_parameters_with_the_config_comment():
    import rclpy
    from rcl_interfaces.srv import DescribeParameters
    proc = subprocess.Popen([sys.executable, "-m", "twip_control.nodes.mixer"],
                            env=dict(os.environ), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, start_new_session=True)
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("describe_probe", context=ctx)
    try:
        cli = node.create_client(DescribeParameters, "/mixer/describe_parameters")
        deadline = time.monotonic() + 30.0
        while not cli.wait_for_service(timeout_sec=0.2):
            assert proc.poll() is None and time.monotonic() < deadline, "mixer not up"
        fut = cli.call_async(DescribeParameters.Request(names=["motor_voltage_limit_v"]))
        ex = rclpy.executors.SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        ex.spin_until_future_complete(fut, timeout_sec=10.0)
        (d,) = fut.result().descriptors
        expected = describe("mixer", "motor_voltage_limit_v")
        assert expected and expected.endswith("(control.yaml)")
        assert d.description == expected
        assert d.floating_point_range[0].to_value == 24.0  # the unit's range (_v): convert.MAX_VOLTAGE
        assert 0.0 < d.floating_point_range[0].from_value < 1e-300  # > 0: the mixer refuses 0 V
    finally:
        node.destroy_node()
        rclpy.shutdown(context=ctx)
        os.killpg(proc.pid, signal.SIGINT)
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            pytest.fail("mixer did not stop on SIGINT")


@pytest.mark.parametrize("node,name,words", [
    ("cascade", "velocity.psi_ref_limit_deg", "|psi_ref| <= 3 deg, Section 4.1 (control.yaml)"),
    ("cascade", "encoder_timeout_s", "stale encoders"),  # nodes.yaml, a shell parameter
    ("safety_supervisor", "safety.supervisor.engage_samples", "consecutive samples"),
    ("plant_sim", "imu.output_rate_hz", "fusion output data rate (NDOF mode) (sim.yaml)"),
    ("cascade", "design.rate_hz", "(design.yaml)"),
    ("imu_driver", "devices.imu.pitch_offset_deg", "mounting offset"),  # from /**
    ("mixer", "max_age", "stale (4 periods) (nodes.yaml)"),
])
def test_real_config_keys_get_their_own_line_s_comment(node, name, words):
    got = describe(node, name)
    assert got is not None and words in got, got
    assert describe("encoder_driver", "devices.imu.nothing") is None
