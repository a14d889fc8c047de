"""What the controller nodes learn from downstream: the newest supervisor decision (its stop
ramp overrides the walk command) and the newest motor command (0 V: the loops hold)."""
from __future__ import annotations

from twip_control.nodes.supervisor import state_from_msg
from twip_control.safety.applied_voltage import AppliedVoltage
from twip_control.safety.walk_override import WalkCommand, walk_command
from twip_msgs_py import convert as cv


class NewestMotorCommand:
    """Subscribes ``node`` to /device/motor_cmd (the mixer's output) and keeps whether the
    newest one was 0 V on both motors (safety.applied_voltage: the loops hold their start state
    then); ``gated()`` counts ``loops.held`` per held sample."""

    def __init__(self, node):
        self.node = node
        self.applied = AppliedVoltage()
        node.subscribe("device_motor_cmd", cv.motor_cmd_from_msg, self._on, check_age="future",
                       required=False)
        node.count("loops.held", 0)

    def _on(self, c: tuple) -> None:
        self.applied.observe(*c)

    def gated(self) -> bool:
        if self.applied.gated:
            self.node.count("loops.held")
        return self.applied.gated


class NewestDecision:
    """Subscribes ``node`` to /safety/state and keeps the newest decision (not paired: see
    twip_control.safety.walk_override); counts ``safety.override`` per overridden sample."""

    def __init__(self, node):
        self.node = node
        self.decision = None
        node.subscribe("safety_state", state_from_msg, self._on, check_age="future",
                       required=False)
        node.count("safety.override", 0)

    def _on(self, d: dict) -> None:
        if self.decision is None or d["stamp_ns"] > self.decision["stamp_ns"]:
            self.decision = d

    def walk_command(self, cmd) -> WalkCommand:
        """The command to follow for ``cmd`` (an IntentSample): the intent's or the stop ramp."""
        wc = walk_command(self.decision, cmd.v_ff, cmd.yaw_rate_ff, cmd.e_p, cmd.phi_cmd)
        if wc.overridden:
            self.node.count("safety.override")
        return wc
