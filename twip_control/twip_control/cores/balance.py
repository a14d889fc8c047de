"""Balance loop (Section 3, Fig. 4a): V_psi = sat(C_psi (psi_ref - psi)), |V_psi| <= 5 V.

C_psi is the delivered discrete balance controller W_psi K_inf^psi (twip_control.design.delivered,
helper A's design; input e = psi_ref - psi in rad, output V). It is run by ``SaturatedLTI`` with
anti-windup so that its state (which has one unstable mode, forced by the plant's zeros at 0 and
infinity) stays bounded and consistent with the saturated voltage.

The catch (not in the paper). Starting from a large lean (Table 2: psi(0) = -9.5 deg, a robot
lifted off its parking lean), the loop saturates at -5 V for a few samples, rolls the wheels
back under the body, and the body then swings past upright: the loop alone overshoots its
reference by 2-3 deg (docs/simulation.md, "Table 2 overshoots"). When the loop starts (the first
step after a reset) with |psi_ref - psi| >= ``catch_threshold_deg``, its reference is offset by
``catch_offset_deg`` towards the side the robot started on for the first ``catch_time_s``: the
loop aims a little behind upright during the swing. The offset is a fixed, finite pulse added to
the reference, not feedback: the closed loop and its verification (docs/design.md) are those of
the controller without it. ``catch_offset_deg`` 0 turns it off.
"""
from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np

from ._util import ParamError, check_keys, choice, is_batch, number, sat
from .lti import ANTI_WINDUP, SaturatedLTI, prepare

KEYS = ("voltage_limit_v", "anti_windup", "aw_q", "aw_r", "catch_threshold_deg",
        "catch_offset_deg", "catch_time_s")


class BalanceLoop:
    def __init__(self, controller, voltage_limit_v: float = 5.0, anti_windup: str = "observer",
                 aw_q: float = 1.0, aw_r: float = 1.0, batch: int | None = None,
                 catch_threshold_rad: float = math.inf, catch_offset_rad: float = 0.0,
                 catch_time_s: float = 0.0):
        A, B, C, D, L, k = prepare(controller.A, controller.B, controller.C, controller.D,
                                   anti_windup, aw_q, aw_r)
        self.lti = SaturatedLTI(A, B, C, D, controller.dt, voltage_limit_v, L, batch, k)
        self.dt = controller.dt
        self.anti_windup = anti_windup
        if not (catch_threshold_rad > 0.0 and catch_offset_rad >= 0.0 and catch_time_s >= 0.0):
            raise ParamError(f"balance catch: threshold {catch_threshold_rad!r} rad must be > 0, "
                             f"offset {catch_offset_rad!r} rad and time {catch_time_s!r} s >= 0")
        self.catch_threshold = float(catch_threshold_rad)
        self.catch_offset = float(catch_offset_rad)
        self.catch_samples = round(catch_time_s / self.dt) if catch_offset_rad > 0.0 else 0
        # |psi_ref + catch| <= this (CascadeCore sets the velocity loop's psi_ref limit: the
        # offset on a psi_ref at -3 deg gave the controller -4 deg, 10 deg of offset -13 deg)
        self.reference_limit = math.inf
        self.reset()

    @classmethod
    def from_params(cls, params: Mapping[str, Any], controller=None, design_cfg=None,
                    batch: int | None = None) -> "BalanceLoop":
        """params: the ``balance`` section of config/control.yaml; controller: a DiscreteLTI
        (default: the delivered one from config/design.yaml)."""
        w = "cascade.balance"
        check_keys(params, KEYS, where=w)
        if controller is None:
            from twip_control.design.delivered import balance_controller
            controller = balance_controller(design_cfg)
        return cls(controller, number(params, "voltage_limit_v", w, 0, lo_open=True),
                   choice(params, "anti_windup", ANTI_WINDUP, w),
                   number(params, "aw_q", w, 0, lo_open=True),
                   number(params, "aw_r", w, 0, lo_open=True), batch,
                   math.radians(number(params, "catch_threshold_deg", w, 0, 90, lo_open=True)),
                   math.radians(number(params, "catch_offset_deg", w, 0, 10)),
                   number(params, "catch_time_s", w, 0, 2))

    def reset(self, batch="keep") -> None:
        """The controller from rest and the catch re-armed. While the motors get 0 V the
        cascade node resets the loops before every step (CascadeCore.reset_loops), judged by
        the previous sample's motor command; so the step of the sample the motors engage at
        still follows a reset, its voltage is applied, and the catch's window starts there."""
        self.lti.reset(batch)
        self.catch = None  # the reference offset of the current catch (rad), set at the start
        self.catch_left = 0  # samples of it still to apply

    def step(self, psi_ref, psi):
        """psi_ref, psi (rad) -> V_psi (V), saturated."""
        if self.catch is None:  # the first step since the reset: a catch from a large lean?
            e0 = psi - psi_ref
            if is_batch(e0):
                self.catch = np.where(np.abs(e0) >= self.catch_threshold,
                                      np.sign(e0) * self.catch_offset, 0.0)
            else:
                self.catch = (math.copysign(self.catch_offset, e0)
                              if abs(e0) >= self.catch_threshold else 0.0)
            self.catch_left = self.catch_samples
        if self.catch_left:
            self.catch_left -= 1
            psi_ref = sat(psi_ref + self.catch, self.reference_limit)
        return self.lti.step(psi_ref - psi)

    @property
    def saturated(self):
        return self.lti.u != self.lti.u_sat
