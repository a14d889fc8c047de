"""handrail_intent node: /handrail/{left,right}/wrench + /odom (+ /goal_pose) -> /handrail/intent.

Thin shell over twip_control.cores.intent.IntentCore (Eq. 32-33, Fig. 13b; go-to planner after a
goal). Fires when both grip forces of stamp t_k are paired -- in go-to mode also the odometry of
t_k (walk mode does not use it, so it does not wait for it: one hop less per sample). Goals are
applied in stamp order before the sample they precede (the simulator publishes a scripted goal,
and waits for its acknowledgement, before the sample it belongs to).

Stale forces (issue 6: "stale force sensors: treated as hands off"): a sample whose grip forces
are not both in ``force_timeout_s`` of wall time after its first sign (one grip, or the odometry
the cascade publishes for it) is stepped with the missing grips at 0 N -- hands off, so the
intent stops the walk and the position loop holds -- instead of stalling the graph. Counted in
``join.forced``; a grip arriving after that is refused as late.

The walk command's slew state continues from what the loops follow (``IntentCore.follow``):
0 while the newest /device/motor_cmd is 0 V on both motors (gated: no walk command builds up
under hands on the handrail of a robot not yet engaged), the supervisor's stop ramp while the
newest /safety/state overrides it (a protective stop: after the reset the command rises from
there at the walk limits instead of jumping to the hands' speed).

A go-to goal is dropped when the newest /device/motor_cmd is 0 V on both motors (not engaged,
or a category-0 stop; ``goals.dropped``, with a log line), so re-arming never resumes it; it
ends by itself once reached (cores/goto.py), and the handrail walks the robot again.

One grip silent while the other pushes (``one_sided_grip_warn_s``; safety.grip.OneSidedGrip):
the robot holds (Eq. 32 needs both grips), and /diagnostics turns WARN naming the silent side,
with one log line when it starts and one when it ends: a hand off, or that sensor unplugged.
"""
from __future__ import annotations

import sys
import time

from diagnostic_msgs.msg import DiagnosticStatus

from twip_control.cores.intent import IntentCore
from twip_control.safety.grip import OneSidedGrip
from twip_control.nodes._common import control_section, join_values
from twip_control.nodes._decision import NewestDecision, NewestMotorCommand
from twip_msgs_py import convert as cv
from twip_msgs_py.join import StampJoin
from twip_msgs_py.node_tools import (ConfigError, ShellNode, Stage, build_core, declare_tree,
                                     run_node)


class HandrailIntent(ShellNode):
    def __init__(self):
        super().__init__("handrail_intent")
        params = declare_tree(self, control_section("handrail_intent"), "", "handrail_intent")
        missing = sorted({"intent", "force_timeout_s", "one_sided_grip_warn_s"} - set(params))
        if missing:
            raise ConfigError(f"handrail_intent: missing key(s) {missing} in config/control.yaml")
        self.core = build_core(self.get_name(), IntentCore.from_params, params["intent"], self.dt)
        self.force_timeout = float(params["force_timeout_s"])
        if not self.force_timeout > 0.0:
            raise ConfigError(f"handrail_intent: force_timeout_s={self.force_timeout!r}: "
                              "must be > 0 s")
        self.one_sided_s = float(params["one_sided_grip_warn_s"])
        if not self.one_sided_s > 0.0:
            raise ConfigError(f"handrail_intent: one_sided_grip_warn_s={self.one_sided_s!r}: "
                              "must be > 0 s")
        self.one_sided = OneSidedGrip(self.core.threshold, self.core.min_grip,
                                      max(1, round(self.one_sided_s / self.dt)))
        self.count("grip.one_sided_events", 0)
        self.pub = self.publisher("intent")
        # grips that stopped are not waited for again in every sample (StampJoin.skip_absent)
        self.join = StampJoin(("left", "right"), skip_absent=True)
        self.odoms: dict = {}  # stamp -> OdomSample, the last few
        self.waiting = None  # (stamp, forces) of a go-to sample waiting for its odometry
        self.goals: list = []
        self.stage = Stage(self)
        # the goal subscription first: when a goal and a sample are ready together, the
        # executor serves the goal first
        # any age (an old goal applies at the next sample), but a goal waits for the sample of
        # its stamp: one stamped beyond max_future (e.g. a wall-clock stamp into a sim-time
        # graph) is refused instead of waiting for good
        self.subscribe("goal", cv.goal_from_msg, self._goal, check_age="future",
                       required=False)
        self.subscribe("handrail_left", lambda m, **kw: cv.force_from_msg(m, "handrail_left", **kw),
                       lambda s: self._in("left", s[0], s[1]))
        self.subscribe("handrail_right",
                       lambda m, **kw: cv.force_from_msg(m, "handrail_right", **kw),
                       lambda s: self._in("right", s[0], s[1]))
        self.subscribe("odom", lambda m, **kw: cv.odom_from_msg(m, "odom", **kw), self._odom)
        self.timeout_timer(self.force_timeout, self._on_wall_tick)
        self.decision = NewestDecision(self)
        self.motors = NewestMotorCommand(self)

    def _on_wall_tick(self):
        """Step the oldest sample whose grips did not both come in force_timeout_s."""
        stamp = self.join.overdue(time.monotonic(), self.force_timeout, since=self.resumed_at)
        if stamp is None:
            return
        for s, got in self.join.force(stamp):  # and those lacking only the absent grips
            self._fire_stale(s, got)

    def _fire_stale(self, stamp, got):
        """A sample with a grip missing (its timeout, or a grip known to have stopped)."""
        self.count("forces.stale")
        for side in ("left", "right"):
            if got[side] is None:
                got[side] = 0.0  # stale grip: hands off
        self._fire(stamp, got)

    def _goal(self, g):
        self.goals.append(g)
        self.goals.sort(key=lambda x: x[0])
        self.count("goals")

    def _in(self, key, stamp, value):
        self.mark_started()
        self.stage.input(stamp)
        got = self.join.add(key, stamp, value, now=time.monotonic())
        if got is None:
            return
        if got["left"] is None or got["right"] is None:  # a grip that stopped: not waited for
            self._fire_stale(stamp, got)
        else:
            self._fire(stamp, got)

    def _fire(self, stamp, got):
        while self.goals and self.goals[0][0] <= stamp:
            _, x, y, yaw = self.goals.pop(0)
            self.core.set_goal(x, y, yaw)
            self.get_logger().info(f"goal x={x:.3f} y={y:.3f} yaw={yaw:.3f} at t={stamp / 1e9}")
        if self.core.mode != "goto":
            self._step(stamp, got, None)
        elif stamp in self.odoms:
            self._step(stamp, got, self.odoms[stamp])
        else:
            if self.waiting is not None:
                self.count("odom.missing")
            self.waiting = (stamp, got)

    def _odom(self, od: cv.OdomSample):
        self.odoms[od.stamp_ns] = od
        if len(self.odoms) > 16:
            del self.odoms[min(self.odoms)]
        # the sample exists: its clock runs (and with both grips stopped, it fires now)
        got = self.join.touch(od.stamp_ns, time.monotonic())
        if got is not None:
            self._fire_stale(od.stamp_ns, got)
            return
        if self.waiting is not None and self.waiting[0] == od.stamp_ns:
            stamp, got = self.waiting
            self.waiting = None
            self._step(stamp, got, od)

    def _step(self, stamp, got, odom):
        cmd = self.core.step(got["left"], got["right"], odom)
        out = cv.IntentSample(stamp, cmd.e_p, cmd.phi_cmd, cmd.v_ff, cmd.yaw_rate_ff)
        self.pub.publish(cv.intent_to_msg(out))
        # the slew state continues from what the loops follow: 0 while the motors get 0 V, the
        # supervisor's ramp in a protective stop (cores/intent.py IntentCore.follow)
        if self.motors.gated():
            if self.core.motors_off():  # a goal does not outlive a stop (cores/intent.py)
                self.count("goals.dropped")
                self.get_logger().warning(
                    f"go-to goal dropped at t={stamp / 1e9}: the motors get 0 V; send it again "
                    "once the robot balances")
        else:
            wc = self.decision.walk_command(out)
            if wc.overridden:
                self.core.follow(wc.v_ff, wc.yaw_rate_ff)
        self.stage.done(stamp)
        self._report_one_sided(stamp, got["left"], got["right"])
        self.tick_diagnostics(stamp)

    def _report_one_sided(self, stamp, f_left, f_right):
        was = self.one_sided.side
        side = self.one_sided.step(f_left, f_right)
        if side == was:
            return
        log = self.get_logger()
        if side:
            self.count("grip.one_sided_events")
            other, f, g = (("right", f_left, f_right) if side == "left"
                           else ("left", f_right, f_left))
            log.warning(f"t={stamp * 1e-9:.3f} s: the {side} grip has read {f:.2f} N for "
                        f"{self.one_sided_s:g} s while the {other} pushes {g:.2f} N: no walk "
                        f"on one grip (Eq. 32 needs both >= {self.core.threshold:g} N); is the "
                        f"{side} hand off the handrail, or its force sensor unplugged?")
        else:
            log.info(f"t={stamp * 1e-9:.3f} s: the {was} grip is no longer silent alone")

    def diagnostics_level(self):
        level, message = super().diagnostics_level()
        side = self.one_sided.side
        if side and level == DiagnosticStatus.OK:
            return DiagnosticStatus.WARN, (f"{side} grip silent while the other pushes: "
                                           "hand off or sensor unplugged")
        return level, message

    def diagnostics_values(self):
        return {**join_values("join", self.join), "join.forced": self.join.forced,
                "mode": self.core.mode, "grip.one_sided": self.one_sided.side or "none"}


def main(args=None) -> int:
    return run_node(HandrailIntent, args)


if __name__ == "__main__":
    sys.exit(main())
