"""Sim time that runs backwards under a running graph (/clock restarted: plant_sim or a bag
replay started again) is reported by every node, never absorbed silently: a real driver process
over real DDS, its /clock driven by this test. The node keeps its state (no automatic reset of
a stage on a robot), logs one ERROR line and turns /diagnostics ERROR with
``clock.jumped_back``; a forward jump (a paused simulator resuming) is not a jump back."""
import signal

from diagnostic_msgs.msg import DiagnosticStatus

from node_probe import NodeProbe


def test_a_driver_reports_sim_time_that_jumps_back_and_keeps_running():
    from rosgraph_msgs.msg import Clock

    with NodeProbe(["-m", "twip_drivers.nodes.force_driver", "--ros-args", "-p",
                    "use_sim_time:=true"], "time_jump_probe") as p:
        clock = p.node.create_publisher(Clock, "/clock", 10)

        def diag():
            return p.status("force_driver")

        def tick(sec):  # a few times: /clock is best effort
            for _ in range(3):
                m = Clock()
                m.clock.sec = sec
                clock.publish(m)
                p.spin()

        p.until(lambda: "ready" in diag() and clock.get_subscription_count() > 0, "the node")
        tick(10)
        tick(30)  # forward: not a jump back
        p.spin_for(1.0)  # ten readiness reports (every 0.1 s wall)
        assert diag()["level"] == DiagnosticStatus.OK and "clock.jumped_back" not in diag(), \
            diag()
        tick(2)  # /clock restarted
        p.until(lambda: diag().get("clock.jumped_back") == "1", "the jump back on /diagnostics")
        assert diag()["level"] == DiagnosticStatus.ERROR, diag()
        assert diag()["message"] == "sim time jumped back: restart the graph"
        assert "jumped back by 28.000 s to 2.000 s" in diag()["last_error"]
    assert p.returncode in (0, -signal.SIGINT), p.output
    errors = [ln for ln in p.output.splitlines() if "[ERROR]" in ln]
    assert len(errors) == 1 and "jumped back by 28.000 s" in errors[0], p.output
