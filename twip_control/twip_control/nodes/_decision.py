"""The newest supervisor decision, for the nodes whose walk command it can override."""
from __future__ import annotations

from twip_control.nodes.supervisor import state_from_msg
from twip_control.safety.walk_override import WalkCommand, walk_command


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
