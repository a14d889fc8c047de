"""A recorded run starts only once the recorder has matched every topic a node publishes.

Why: the recorder is one more subscriber. A publisher that another node already matched counts as
ready, so without this check a lockstep run (5x real time) could publish a hundred samples before
the recorder's discovery of that publisher completes; a clean CI run lost samples 0..103 of
/safety/state and /device/motor_cmd that way. ShellNode (parameter ``recorder_node``) holds its
readiness report until the recorder's subscription is matched; plant_sim starts sample 0 only
when every node reports ready.

Real parts: a ShellNode and a second subscriber in this process, the real recorder node in its
own process, Fast DDS between them.
"""
import time

import pytest
from rclpy.parameter import Parameter

from bag_procs import start_recorder, stop


def _spin_until(ex, cond, timeout):
    t0 = time.monotonic()
    while not cond() and time.monotonic() - t0 < timeout:
        ex.spin_once(timeout_sec=0.05)
    return cond()


@pytest.fixture
def ros():
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    nodes = []

    def make(cls, *a, **kw):
        n = cls(*a, context=ctx, **kw)
        nodes.append(n)
        ex.add_node(n)
        return n
    yield make, ex
    for n in nodes:
        n.destroy_node()
    rclpy.shutdown(context=ctx)


def _talker(make, recorder_node):
    from twip_msgs_py.node_tools import ShellNode

    class Talker(ShellNode):
        def __init__(self, **kw):
            super().__init__("readiness_talker", **kw)
            self.publisher("safety_state")
    over = [Parameter("recorder_node", value=recorder_node)] if recorder_node is not None else []
    return make(Talker, parameter_overrides=over)


def _listener(make):
    from rclpy.node import Node

    from twip_msgs_py import contract
    from twip_msgs_py.qos import qos_profile
    t = contract.topic("safety_state")
    n = make(Node, "readiness_listener")
    n.create_subscription(t.msg_class(), t.name, lambda m: None, qos_profile(t))
    return n


def test_without_a_recorder_one_matched_subscriber_is_enough(ros):
    make, ex = ros
    talker = _talker(make, None)
    _listener(make)
    assert _spin_until(ex, talker.ready, 20.0), talker.matched()
    assert talker.unrecorded() == []


def test_a_recorded_node_is_ready_only_once_the_recorder_has_matched_it(ros, tmp_path):
    from twip_msgs_py import contract
    make, ex = ros
    talker = _talker(make, "recorder")
    _listener(make)
    # matched by the listener, and still not ready: nothing records it
    assert _spin_until(ex, lambda: all(v > 0 for v in talker.matched().values()), 20.0)
    ex.spin_once(timeout_sec=0.2)
    assert not talker.ready()
    assert contract.topic("safety_state").name in talker.unrecorded()
    rec = start_recorder(tmp_path / "bag", "topics:=['safety_state', 'diagnostics']")
    try:
        assert _spin_until(ex, talker.ready, 30.0), talker.unrecorded()
        names = {i.node_name for i in
                 talker.get_subscriptions_info_by_topic(contract.topic("safety_state").name)}
        # both matched (a subset: a node of another test still in the domain may be there too)
        assert {"recorder", "readiness_listener"} <= names, names
    finally:
        out = stop(rec)
    assert "recording 2 topics" in out, out
