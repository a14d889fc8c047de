"""Test subscriber process: print every hand force that arrives, one JSON line per message
(a Bool topic such as the e-stop: {"key", "data", "recv"}).

Subscribes to the contract's hands_left / hands_right (or --topics KEY...) with the contract QoS
(a deeper history, below)
and prints {"key", "f", "stamp", "recv"} (force.x N, header stamp ns, receive wall time ns).
Prints {"ready": true} once created, so tests can start the publisher side.
"""
import argparse
import json
import sys
import time

import rclpy

from twip_msgs_py import contract
from twip_msgs_py.qos import qos_profile


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--topics", nargs="+", default=["hands_left", "hands_right"])
    a = ap.parse_args()
    rclpy.init()
    node = rclpy.create_node("hands_listener")

    def cb(key):
        def f(m):
            if hasattr(m, "data"):  # std_msgs/Bool (the e-stop): no stamp
                print(json.dumps({"key": key, "data": bool(m.data), "recv": time.time_ns()}),
                      flush=True)
                return
            print(json.dumps({"key": key, "f": m.wrench.force.x,
                              "stamp": m.header.stamp.sec * 10**9 + m.header.stamp.nanosec,
                              "recv": time.time_ns()}), flush=True)
        return f

    for k in a.topics:
        t = contract.topic(k)
        q = qos_profile(t)
        # keep every message until the callback takes it: with the contract's keep-last depth
        # (10) a listener that lags (a loaded machine, or replay's burst to a late-matching
        # reader) has messages overwritten in its own reader history although the writer
        # delivered them; depth is not part of QoS matching
        q.depth = max(q.depth, 5000)
        node.create_subscription(t.msg_class(), t.name, cb(k), q)
    print(json.dumps({"ready": True}), flush=True)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass
    return 0


if __name__ == "__main__":
    sys.exit(main())
