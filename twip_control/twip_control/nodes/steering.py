"""steering node: /imu/data (yaw) + /handrail/intent -> /steering/voltage (V_phi), same stamp.

Thin shell over twip_control.cores.steering.SteeringLoop (W_phi K_phi, Eq. 30-31, discrete),
fired when the IMU sample and the motion command of stamp t_k are paired. In a protective stop
with the motors on, the yaw-rate command is the supervisor's ramp to zero
(twip_control.safety.walk_override). While the newest /device/motor_cmd is 0 V (gated), the loop
is reset before each step: the heading reference restarts from the heading
(twip_control.safety.applied_voltage).
"""
from __future__ import annotations

import sys

from twip_control.cores.steering import SteeringLoop
from twip_control.nodes._common import control_section, declare_design, join_values
from twip_control.nodes.design_cache import controller
from twip_control.nodes._decision import NewestDecision, NewestMotorCommand
from twip_msgs_py import convert as cv
from twip_msgs_py.frames import attitude_from_wire
from twip_msgs_py.join import StampJoin
from twip_msgs_py.node_tools import ShellNode, Stage, build_core, declare_tree, run_node


class Steering(ShellNode):
    def __init__(self):
        super().__init__("steering")
        params = declare_tree(self, control_section("steering"), "", "steering")
        design = declare_design(self)
        self.core = build_core(self.get_name(), SteeringLoop.from_params, params,
                               build_core(self.get_name(), controller, "steering", design), design)
        self.pub_v = self.publisher("steering_voltage")
        self.join = StampJoin(("imu", "intent"))
        self.stage = Stage(self)
        self.subscribe("imu", cv.imu_from_msg, lambda s: self._in("imu", s))
        self.subscribe("intent", cv.intent_from_msg, lambda s: self._in("intent", s))
        self.decision = NewestDecision(self)
        self.motors = NewestMotorCommand(self)

    def _in(self, key, s):
        self.mark_started()
        self.stage.input(s.stamp_ns)
        got = self.join.add(key, s.stamp_ns, s)
        if got is None:
            return
        imu, cmd = got["imu"], got["intent"]
        phi = attitude_from_wire(imu.orientation, imu.angular_velocity).phi
        wc = self.decision.walk_command(cmd)
        if self.motors.gated():  # 0 V on the motors: the heading reference restarts from phi
            self.core.reset()
        so = self.core.step(phi, wc.yaw_rate_ff, wc.phi_cmd)
        self.pub_v.publish(cv.voltage_to_msg("steering_voltage", cmd.stamp_ns, so.v_phi))
        self.stage.done(cmd.stamp_ns)
        self.tick_diagnostics(cmd.stamp_ns)

    def diagnostics_values(self):
        return join_values("join", self.join)


def main(args=None) -> int:
    return run_node(Steering, args)


if __name__ == "__main__":
    sys.exit(main())
