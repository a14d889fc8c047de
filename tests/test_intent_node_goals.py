"""handrail_intent (in process, its handlers): a go-to goal does not outlive a stop. When the
newest /device/motor_cmd is 0 V on both motors (not engaged, or a category-0 stop) the goal is
dropped (``goals.dropped``, a log line), so re-arming never resumes a drive nobody asked for
again; with the motors on the goal is followed."""
import math

import pytest

from inprocess_node import node_capturing
from twip_msgs_py import convert as cv


@pytest.fixture
def node():
    from twip_control.nodes.handrail_intent import HandrailIntent
    with node_capturing(HandrailIntent, cv.intent_from_msg) as n:
        yield n


def _sample(node, k, motors_v):
    stamp = k * node.period_ns
    node.motors.applied.observe(stamp, motors_v, motors_v)  # the newest motor command
    node._odom(cv.OdomSample(stamp, 0.0, 0.0, 0.0, 0.0, 0.0))
    node._in("left", stamp, 0.0)
    node._in("right", stamp, 0.0)
    return node.out[-1]


def test_a_goal_is_followed_with_the_motors_on_and_dropped_when_they_get_zero_volts(node,
                                                                                     capfd):
    node._goal((0, 1.0, 1.0, math.pi / 4))
    out = [_sample(node, k, 1.0) for k in range(1, 5)]
    assert node.core.mode == "goto" and out[-1].yaw_rate_ff > 0.0  # turning towards it
    assert node.counts.get("goals.dropped", 0) == 0
    _sample(node, 5, 0.0)  # a category-0 stop: 0 V on both motors (the loops are held)
    assert node.core.goal is None and node.core.mode == "walk"
    assert node.counts["goals.dropped"] == 1
    assert "go-to goal dropped" in capfd.readouterr().err
    later = [_sample(node, k, 1.0) for k in range(6, 10)]  # re-armed: nothing resumes
    assert all(c.v_ff == 0.0 and c.yaw_rate_ff == 0.0 for c in later)
