"""Sim time that runs backwards under a running graph (/clock restarted: plant_sim or a bag
replay started again) is reported by every node, never absorbed silently: a real driver process
over real DDS, its /clock driven by this test. The node keeps its state (no automatic reset of
a stage on a robot), logs one ERROR line and turns /diagnostics ERROR with
``clock.jumped_back``; a forward jump (a paused simulator resuming) is not a jump back."""
import os
import signal
import subprocess
import sys
import time

from diagnostic_msgs.msg import DiagnosticStatus

from twip_msgs_py import contract
from twip_msgs_py.qos import qos_profile


def test_a_driver_reports_sim_time_that_jumps_back_and_keeps_running():
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rosgraph_msgs.msg import Clock

    proc = subprocess.Popen([sys.executable, "-m", "twip_drivers.nodes.force_driver",
                             "--ros-args", "-p", "use_sim_time:=true"],
                            env=dict(os.environ), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, start_new_session=True)
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    diag = {}
    try:
        node = rclpy.create_node("time_jump_probe", context=ctx)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        clock = node.create_publisher(Clock, "/clock", 10)
        td = contract.topic("diagnostics")

        def on_diag(m):
            for st in m.status:
                if st.name == "force_driver":
                    diag.update(level=st.level, message=st.message, stamp=m.header.stamp.sec,
                                **{kv.key: kv.value for kv in st.values})
        node.create_subscription(td.msg_class(), td.name, on_diag, qos_profile(td))

        def until(cond, what, timeout=30.0):
            t0 = time.monotonic()
            while not cond():
                assert proc.poll() is None, f"the node died waiting for {what}"
                assert time.monotonic() - t0 < timeout, f"timed out waiting for {what}: {diag}"
                ex.spin_once(timeout_sec=0.05)

        def tick(sec):  # a few times: /clock is best effort
            for _ in range(3):
                m = Clock()
                m.clock.sec = sec
                clock.publish(m)
                ex.spin_once(timeout_sec=0.05)

        until(lambda: "ready" in diag and clock.get_subscription_count() > 0, "the node")
        tick(10)
        tick(30)  # forward: not a jump back
        t0 = time.monotonic()
        while time.monotonic() - t0 < 1.0:  # ten readiness reports (every 0.1 s wall)
            ex.spin_once(timeout_sec=0.05)
        assert diag["level"] == DiagnosticStatus.OK and "clock.jumped_back" not in diag, diag
        tick(2)  # /clock restarted
        until(lambda: diag.get("clock.jumped_back") == "1", "the jump back on /diagnostics")
        assert diag["level"] == DiagnosticStatus.ERROR, diag
        assert diag["message"] == "sim time jumped back: restart the graph"
        assert "jumped back by 28.000 s to 2.000 s" in diag["last_error"]
        node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGINT)
        out = proc.communicate(timeout=20)[0]
    assert proc.returncode in (0, -signal.SIGINT), out
    errors = [ln for ln in out.splitlines() if "[ERROR]" in ln]
    assert len(errors) == 1 and "jumped back by 28.000 s" in errors[0], out
