"""A node whose DDS teardown hangs still ends, and the launcher does not call it dead.

CI runs saw nodes of the emulated graph hang in rclpy's destroy_node after their summary,
holding the GIL, until the launcher SIGKILLed them (the run then "failed"). run_node now bounds
the teardown with a kernel alarm (node_tools.TEARDOWN_ALARM_S) after on_shutdown has finished,
and launcher.Graph.stop reports that exit as a hung teardown, exit 0 (launcher.clean_exit, which
the tests that start node processes themselves apply too).
"""
import signal
import sys
import time

from bag_procs import HERE

from twip_bringup import launcher as L
from twip_msgs_py.node_tools import TEARDOWN_ALARM_S


def test_a_hung_teardown_ends_by_its_alarm_and_counts_as_a_clean_exit(tmp_path):
    lines = []
    spec = L.NodeSpec("hung_teardown", "tests", "hung_teardown", "hung_teardown_node",
                      sim_time=False)
    g = L.Graph([spec], lambda sp: [sys.executable, str(HERE / "hung_teardown_node.py")],
                log=lines.append, log_dir=tmp_path)
    g.start()
    t0 = time.monotonic()
    while not any("up" in x for x in lines):
        assert time.monotonic() - t0 < 30, lines
        time.sleep(0.05)
    t_stop = time.monotonic()
    codes = g.stop(grace=10.0)  # longer than the alarm: no SIGTERM/SIGKILL from the launcher
    took = time.monotonic() - t_stop
    assert g.procs["hung_teardown"].returncode == -signal.SIGALRM, lines
    assert codes == {"hung_teardown": 0}
    assert TEARDOWN_ALARM_S <= took < TEARDOWN_ALARM_S + 3.0, took
    text = "\n".join(lines)
    assert "on_shutdown done" in text
    assert "Timeout (0:00:02" in text and "destroy_node" in text  # faulthandler's stacks
    assert "its DDS teardown hung" in text


def test_clean_exit_is_the_launchers_rule_for_tests_that_start_nodes_themselves():
    assert L.clean_exit(0) and L.clean_exit(-signal.SIGALRM)
    assert not any(L.clean_exit(c) for c in (1, 2, -signal.SIGKILL, -signal.SIGTERM, None))
