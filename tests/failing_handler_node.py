"""A node whose /safety/estop handler fails on ``data: true`` (tests/test_node_input_checks.py).

Not a test module. The message passes its checks (a Bool) and the handler raises, as a value
that overflows downstream would: the node must count it and keep running.
"""
import sys

from twip_msgs_py.node_tools import ShellNode, run_node


class FailingHandler(ShellNode):
    def __init__(self):
        super().__init__("failing_handler")
        self.subscribe("estop", lambda m: bool(m.data), self._on, check_age=False)
        self.count("handled", 0)
        self.create_timer(0.05, self.publish_diagnostics)

    def _on(self, pressed: bool) -> None:
        if pressed:
            raise OverflowError("a value the handler cannot use")
        self.count("handled")


if __name__ == "__main__":
    sys.exit(run_node(FailingHandler))
