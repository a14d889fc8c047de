"""A timer tick that raises does not end a node (ShellNode.guarded_timer: the mixer's and every
input-timeout tick): it is counted as timer.handler_errors, /diagnostics ERROR, and the timer
keeps ticking. In process, on a real executor."""
import time

from diagnostic_msgs.msg import DiagnosticStatus


def test_a_failing_tick_is_counted_and_the_timer_keeps_ticking(capfd):
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from twip_msgs_py.node_tools import ShellNode
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = ex = None
    try:
        node = ShellNode("guarded_timer_probe", context=ctx)
        ticks = []

        def _on_tick():
            ticks.append(time.monotonic())
            if len(ticks) <= 2:
                raise OverflowError("a value the tick cannot use")
        node.guarded_timer(0.005, _on_tick)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        t_end = time.monotonic() + 5.0
        while len(ticks) < 4 and time.monotonic() < t_end:
            ex.spin_once(timeout_sec=0.05)  # an unguarded failure would raise out of here
        assert len(ticks) >= 4
        assert node.counts["timer.handler_errors"] == 2
        assert node.last_error == "_on_tick: OverflowError: a value the tick cannot use"
        assert node.diagnostics_level() == (DiagnosticStatus.ERROR, node.last_error)
        err = capfd.readouterr().err
        assert err.count("Traceback") == 1 and "the timer tick _on_tick failed" in err, err
    finally:
        if ex is not None:
            ex.shutdown()
        if node is not None:
            node.destroy_node()
        rclpy.shutdown(context=ctx)
