"""cascade node: IMU + wheels -> odometry (phase 1); + motion command -> V_psi (phase 2).

Thin shell over twip_control.cores.cascade.CascadeCore, in the order of docs/architecture.md:
phase 1 (odometry) fires when the IMU and encoder samples of stamp t_k are paired; phase 2
(position -> velocity -> balance, Eq. 19, 15 and the balance loop) fires when the motion command
of t_k has arrived and phase 1 of t_k is done. Every output carries the stamp t_k. In a
protective stop with the motors on (the newest /safety/state), the walk command is the
supervisor's ramp to a stop instead of the intent's (twip_control.safety.walk_override). While
the newest /device/motor_cmd is 0 V on both motors (gated), the loops are reset before each
step (odometry kept): nothing winds up on an output that is not applied
(twip_control.safety.applied_voltage).
"""
from __future__ import annotations

import sys
import time

from twip_control.cores.cascade import CascadeCore
from twip_control.nodes._common import control_section, declare_design, join_values
from twip_control.nodes.design_cache import controller
from twip_control.nodes._decision import NewestDecision, NewestMotorCommand
from twip_msgs_py import convert as cv
from twip_msgs_py.frames import attitude_from_wire
from twip_msgs_py.join import StampJoin
from twip_msgs_py.node_tools import (ParamSpec, ShellNode, Stage, build_core, declare_tree,
                                     run_node)


SPECS = [  # the shell's own parameters (config/nodes.yaml); the core's come from control.yaml
    ParamSpec("encoder_timeout_s", 0.05, "wall s: an IMU sample whose wheel angles are not in "
              "by then runs with the speed carried on by the pitch (stale encoders: controlled "
              "stop); the samples after it do not wait until a wheel sample comes again",
              lo=1e-3, hi=60.0)]


class Cascade(ShellNode):
    def __init__(self):
        super().__init__("cascade", SPECS)
        params = declare_tree(self, control_section("cascade"), "", "cascade")
        design = declare_design(self)
        self.core = build_core(self.get_name(), CascadeCore.from_params, params, design,
                               build_core(self.get_name(), controller, "balance", design))
        self.pub_odom = self.publisher("odom")
        self.pub_state = self.publisher("cascade_state", required=False)
        self.pub_v = self.publisher("balance_voltage")
        # wheels that stopped are not waited for again in every sample (StampJoin.skip_absent)
        self.sensors = StampJoin(("imu", "joint_states"), skip_absent=True)
        self.phase2 = StampJoin(("odom", "intent"))
        self.stage = Stage(self)
        self.subscribe("imu", cv.imu_from_msg, lambda s: self._sensor("imu", s))
        self.subscribe("joint_states", lambda m, **kw: cv.joints_from_msg(
            m, "joint_states", require=("position", "velocity"), limits=cv.WHEEL_JOINT_LIMITS,
            **kw),
            lambda s: self._sensor("joint_states", s))
        self.subscribe("intent", cv.intent_from_msg, self._intent)
        self.count("wheels.missing", 0)
        self.timeout_timer(self.p["encoder_timeout_s"], self._on_wall_tick)
        self.decision = NewestDecision(self)
        self.motors = NewestMotorCommand(self)

    def _sensor(self, key, s):
        self.mark_started()
        self.stage.input(s.stamp_ns)
        # the IMU sample starts the encoder timeout (without it there is nothing to compute)
        got = self.sensors.add(key, s.stamp_ns, s,
                               now=time.monotonic() if key == "imu" else None)
        if got is None:
            return
        if got["joint_states"] is None:  # the wheels stopped (skip_absent): not waited for
            self._without_wheels(got["imu"])
        else:
            self._phase1(got["imu"], got["joint_states"])

    def _on_wall_tick(self):
        """An IMU sample without its wheel angles after encoder_timeout_s: carry on without."""
        k = self.sensors.overdue(time.monotonic(), self.p["encoder_timeout_s"],
                                 since=self.resumed_at)
        if k is None:
            return
        if self.core.odom.state is None:  # no wheel sample yet: nothing to carry on from (and
            self.sensors.discard_before(k + 1)  # the wheels are not taken for stopped)
            return
        for _, got in self.sensors.force(k):  # and those waiting with only the wheels missing
            self._without_wheels(got["imu"])

    def _without_wheels(self, imu):
        """A sample whose wheel angles did not come (by the timeout, or known stale)."""
        if self.core.odom.state is None:  # no wheel sample yet: nothing to carry on from
            return
        self.count("wheels.missing")
        self._phase1(imu, None)

    def _phase1(self, imu, js):
        a = attitude_from_wire(imu.orientation, imu.angular_velocity)
        if js is None:
            od = self.core.odometry_without_wheels(a.psi, a.dpsi, a.phi, a.dphi)
        else:
            od = self.core.odometry(a.psi, a.dpsi, a.phi, a.dphi, *js.position, *js.velocity)
        k = imu.stamp_ns
        self.pub_odom.publish(cv.odom_to_msg("odom", cv.OdomSample(
            k, od.x, od.y, od.yaw, od.v, od.yaw_rate, od.pitch, od.pitch_rate)))
        self.phase2.discard_before(k)
        self._phase2(self.phase2.add("odom", k, od))

    def _intent(self, cmd: cv.IntentSample):
        self._phase2(self.phase2.add("intent", cmd.stamp_ns, cmd))

    def _phase2(self, got):
        if got is None:
            return
        cmd = got["intent"]
        k = cmd.stamp_ns
        wc = self.decision.walk_command(cmd)
        if self.motors.gated():  # 0 V on the motors: no windup, start from rest when it ends
            self.core.reset_loops()
        co = self.core.step(wc.v_ff, wc.e_p, wc.walker_release, stop_ramp=wc.overridden)
        # V_psi first: the mixer (and so the plant) waits for it; the state is for the record
        self.pub_v.publish(cv.voltage_to_msg("balance_voltage", k, co.v_psi))
        self.pub_state.publish(cv.cascade_state_to_msg(k, (co.psi_ref, co.v_ref, co.p_ref,
                                                           co.p, co.v, co.w)))
        self.stage.done(k)
        self.tick_diagnostics(k)

    def diagnostics_values(self):
        return {**join_values("sensors", self.sensors), **join_values("phase2", self.phase2),
                "sensors.forced": self.sensors.forced}


def main(args=None) -> int:
    return run_node(Cascade, args)


if __name__ == "__main__":
    sys.exit(main())
