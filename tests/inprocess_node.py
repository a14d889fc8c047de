"""A node run in the test's own process, its output publisher replaced by a list (not a test
module): tests/test_drivers_encoder_node.py and tests/test_intent_node_goals.py call its
handlers directly and read what it would have published."""
import contextlib


@contextlib.contextmanager
def node_capturing(factory, parse):
    """``factory()`` under a fresh rclpy context; its ``pub`` appends ``parse(msg)`` to ``out``."""
    import rclpy
    rclpy.init(args=[])
    node = None
    try:
        node = factory()
        node.out = []

        class Pub:
            def publish(self, m):
                node.out.append(parse(m))
        node.pub = Pub()
        yield node
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.shutdown()
