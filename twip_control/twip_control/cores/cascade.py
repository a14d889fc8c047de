"""The cascade stage (Fig. 11): odometry -> position loop (Eq. 19) -> velocity loop (Eq. 15) ->
balance loop -> V_psi.

A node owns one CascadeCore and calls, for every sample k (t_k = k T_s):

1. ``odometry(imu, wheels)`` as soon as /imu/data and /joint_states of sample k are paired; the
   result is what /odom of sample k carries (the intent stage needs it in go-to mode);
2. ``step(cmd)`` when the motion command (/handrail/intent) of sample k arrives: returns
   ``CascadeOutput`` (V_psi for /balance/voltage, plus the internals psi_ref, v_ref, p_ref, w).

Inputs are SI floats exactly as the messages carry them (psi and phi from the IMU quaternion,
wheel angles/rates from JointState, the intent fields), so the graph and the offline simulator
compute bit-identical values. Every value may also be an array (a batch of plants, the sweep).
"""
from __future__ import annotations

import math
from typing import Any, Mapping, NamedTuple

import numpy as np

from ._util import ParamError, check_keys, is_batch, number
from .balance import BalanceLoop
from .odometry import Odometry, OdomState
from .position import PositionLoop
from .velocity import VelocityLoop

KEYS = ("loops", "outer_gate_deg", "balance", "velocity", "position", "odometry",
        "pitch_to_accel_mps2", "momentum_lever_m")
LOOPS = ("position", "velocity", "balance")


class CascadeOutput(NamedTuple):
    v_psi: Any    # V, saturated balance-loop voltage
    psi_ref: Any  # rad, from the velocity loop
    v_ref: Any    # m/s, from the position loop
    p_ref: Any    # m, the position loop's hold point
    p: Any        # m, odometry path length used
    v: Any        # m/s, odometry speed used
    w: Any        # m/s, the speed the velocity loop regulates: w = v + lambda dpsi (the momentum
    #               speed; = v when momentum_lever_m is 0), before the loop's low-pass


class CascadeCore:
    def __init__(self, balance: BalanceLoop, velocity: VelocityLoop, position: PositionLoop,
                 odometry: Odometry, loops: str = "position", outer_gate_deg: float = 0.0,
                 pitch_to_accel_mps2: float = 0.0, momentum_lever_m: float = 0.0):
        """loops: which outer loops run. ``position`` (Fig. 8/11, the default), ``velocity``
        (Fig. 6a: V_ref = v_ff, no position loop) or ``balance`` (Fig. 4a: psi_ref = 0).

        momentum_lever_m: lambda (m) of the speed the velocity loop regulates, w = v + lambda
        dpsi (0 = the wheel speed v, the paper's Fig. 6a). With lambda = (m12 r + m22) /
        (m11 r + m12) of the pitch equations, w is the angular momentum about the wheel contact
        per unit of (m11 r + m12): the motor torque drops out of it, and w' = kappa (psi -
        balance point) (docs/model.md, "The momentum speed"). So w carries the motion of the whole
        robot and not the wheels' fast corrections under the body: during a catch from -9.5
        deg |v| reaches 1.5 m/s while |w| stays below 0.07 m/s, and the velocity loop no longer
        leans the robot 3 deg forward against a roll-back the balance loop needs.
        In steady motion (dpsi = 0) w = v."""
        if loops not in LOOPS:
            raise ParamError(f"cascade.loops={loops!r}: expected one of {list(LOOPS)}")
        self.loops = loops
        # Cascade anti-windup: the velocity loop holds psi_ref while the balance loop saturates
        # or |psi_ref - psi| exceeds the gate (0 = off): an outer loop must not act on the
        # transient of an inner loop that cannot follow (e.g. recovering from psi(0) = -9.5 deg,
        # when the wheel speed swings by more than 1 m/s).
        self.gate = math.radians(outer_gate_deg)
        self.balance, self.velocity, self.position, self.odom = balance, velocity, position, odometry
        self.dt = balance.dt
        self.pitch_to_accel = float(pitch_to_accel_mps2)
        self.lever = float(momentum_lever_m)
        self._od = None
        self._wheels = True

    @classmethod
    def from_params(cls, params: Mapping[str, Any], design_cfg=None, balance_controller=None,
                    batch: int | None = None) -> "CascadeCore":
        """params: {balance, velocity, position, odometry} sections of config/control.yaml;
        gains of Eq. (15), (19) and the rate come from config/design.yaml (helper A)."""
        check_keys(params, KEYS, where="cascade")
        from twip_control.design.delivered import position_p, velocity_pi
        bal = BalanceLoop.from_params(params["balance"], balance_controller, design_cfg, batch)
        kp, ki = velocity_pi(design_cfg)
        vel = VelocityLoop.from_params(params["velocity"], kp, ki, bal.dt, batch)
        bal.reference_limit = vel.limit  # the catch's offset keeps |reference| <= the limit
        if bal.catch_offset > vel.limit:
            raise ParamError(f"cascade.balance.catch_offset_deg={math.degrees(bal.catch_offset):g}:"
                             " beyond cascade.velocity.psi_ref_limit_deg="
                             f"{math.degrees(vel.limit):g} (the reference is held within it)")
        pos = PositionLoop.from_params(params["position"], position_p(design_cfg), bal.dt, batch)
        where = "cascade"
        gate = number(params, "outer_gate_deg", where, 0, 90, hi_open=True)
        acc = number(params, "pitch_to_accel_mps2", where, 0, 100, lo_open=True, hi_open=True)
        lever = number(params, "momentum_lever_m", where, 0, 2, hi_open=True)
        return cls(bal, vel, pos, Odometry.from_params(params["odometry"], batch),
                   params["loops"], gate, acc, lever)

    def reset(self, batch="keep") -> None:
        for c in (self.balance, self.velocity, self.position, self.odom):
            c.reset(batch)
        self._od = None
        self._wheels = True  # this sample's odometry came from the wheel angles

    def reset_loops(self) -> None:
        """The control loops to their start state, the odometry kept (call between phase 1
        and phase 2 of a sample): the next ``step`` takes the robot's position as the hold
        point, the velocity integrator starts from ``initial_psi_ref_deg`` and the balance
        controller from rest. Used while the motors get 0 V (safety.applied_voltage), so the
        loops do not wind up on an output that is not applied; /odom stays continuous."""
        for c in (self.balance, self.velocity, self.position):
            c.reset()

    def odometry(self, psi, dpsi, phi, dphi, enc_l, enc_r, denc_l, denc_r) -> OdomState:
        """Phase 1 of sample k: IMU (psi, dpsi, phi, dphi) + wheels -> odometry (for /odom)."""
        self._od = self.odom.step(psi, dpsi, phi, dphi, enc_l, enc_r, denc_l, denc_r)
        self._wheels = True
        return self._od

    def odometry_without_wheels(self, psi, dpsi, phi, dphi) -> OdomState:
        """Phase 1 of a sample whose wheel angles never came: the speed carried on by the pitch
        (``pitch_to_accel_mps2`` = kappa of w' = kappa (psi - b), the balance point b the
        velocity loop's integrator of its last unsaturated sample, ``VelocityLoop.trim``, w the
        momentum speed of ``momentum_lever_m``), so the loops can bring the robot to a
        controlled stop while the encoders are stale."""
        self._od = self.odom.step_without_wheels(psi, dpsi, phi, dphi, self.pitch_to_accel,
                                                 self.velocity.trim, self.dt, self.lever)
        self._wheels = False
        return self._od

    def step(self, v_ff=0.0, e_p=0.0, walker_release=True, stop_ramp=None) -> CascadeOutput:
        """Phase 2 of sample k: motion command -> V_psi (uses the odometry of phase 1).

        stop_ramp: True while the command is the supervisor's stop ramp (safety.walk_override;
        default: ``not walker_release``). The hold point still moves ahead to where the robot
        can stop (cores/position.py; left where the ramp ends, it lay 0.5 m behind the robot,
        which then rolled back that far towards the walker), unless the speed is the
        pitch-carried estimate of stale encoders: that open-loop estimate drifts, and a hold
        point that follows it in the ramp let the robot run away (0.6 m/s within 6 s).
        walker_release: False while the walker may still push in the ramp (hands on the grips),
        so a walk that ends then keeps the lean learnt against the push (cores/velocity.py)."""
        batch = not (type(walker_release) is bool and (stop_ramp is None or
                                                         type(stop_ramp) is bool)) and \
            (is_batch(walker_release) or is_batch(stop_ramp))
        if stop_ramp is None:
            stop_ramp = np.logical_not(walker_release) if batch else not walker_release
        od = self._od
        if od is None:
            raise ParamError("cascade: step() before odometry() of this sample")
        self._od = None
        w = od.v + self.lever * od.pitch_rate if self.lever else od.v
        if self.loops == "position":
            follow = np.logical_or(np.logical_not(stop_ramp), self._wheels) if batch else \
                (not stop_ramp or self._wheels)
            v_ref = self.position.step(od.s, v_ff, e_p, w, follow)
        else:
            v_ref = v_ff + 0.0 * od.s
        if self.loops == "balance":
            psi_ref = 0.0 * od.s
        else:
            hold = False
            if self.gate > 0.0:
                lti = self.balance.lti
                hold = (lti.u != lti.u_sat) | (abs(self.velocity.psi_ref - od.pitch) > self.gate)
            self.velocity.walk_edge(v_ff != 0.0, walker_release)
            psi_ref = self.velocity.step(v_ref, w, hold)
        v_psi = self.balance.step(psi_ref, od.pitch)
        p_ref = self.position.p_ref if self.loops == "position" else 0.0 * od.s
        return CascadeOutput(v_psi, psi_ref, v_ref, p_ref, od.s, od.v, w)
