"""Which walk command the cascade and the steering loop follow: the handrail intent's, or the
supervisor's ramp to a stop.

Why: in a protective stop with the motors on (e-stop, stale encoders; docs/safety.md) the robot
must come to a controlled stop even while the walker's hands still push the handrail, so the
intent's command no longer counts. The supervisor's decision carries the walk command through
its limiter, which ramps to zero at the deceleration limits once ``stop_request`` is set (0 at
once for stale encoders); the loops then follow that ramp, the position loop's hold point moves
ahead to where the robot can stop (not on the pitch-carried speed of stale encoders), and the
velocity loop keeps the lean learnt against the push while the supervisor sees hands on the
grips (``walker_release`` False). With the hands off (``hands_on`` False in the decision) the
push is gone, so a walk that ends in the ramp puts the lean back as after a let-go: kept, an
e-stop pressed just after letting go rolled the robot 0.21 m back towards the walker instead
of 0.13 m (a reviewer's harness).

The decision used is the newest one received (not paired by stamp): the supervisor decides in
parallel with the controllers, so this adds no hop to the sample's path, and a stop acts at most
a period or two later. Outside protective stops nothing changes, so healthy runs stay identical
to the offline simulator.
"""
from __future__ import annotations

from typing import NamedTuple, Optional

PROTECTIVE_STOP = "protective_stop"


class WalkCommand(NamedTuple):
    v_ff: float  # m/s
    yaw_rate_ff: float  # rad/s
    e_p: float  # m, position offset
    phi_cmd: float  # rad, heading offset
    overridden: bool  # True: the supervisor's stop ramp, not the intent
    walker_release: bool = True  # False: the ramp, with hands on the grips (they may push)


def walk_command(decision: Optional[dict], v_ff: float, yaw_rate_ff: float, e_p: float = 0.0,
                 phi_cmd: float = 0.0) -> WalkCommand:
    """``decision``: the newest /safety/state as ``state_from_msg`` returns it (None: none yet)."""
    if (decision is not None and decision.get("state") == PROTECTIVE_STOP
            and decision.get("motors_enabled") is True):
        hands = decision.get("hands_on", True) is not False  # unknown: they may push
        return WalkCommand(float(decision["v_ff"]), float(decision["yaw_rate_ff"]), 0.0, 0.0,
                           True, not hands)
    return WalkCommand(v_ff, yaw_rate_ff, e_p, phi_cmd, False)
