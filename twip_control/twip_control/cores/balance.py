"""Balance loop (Section 3, Fig. 4a): V_psi = sat(C_psi (psi_ref - psi)), |V_psi| <= 5 V.

C_psi is the delivered discrete balance controller W_psi K_inf^psi (twip_control.design.delivered,
helper A's design; input e = psi_ref - psi in rad, output V). It is run by ``SaturatedLTI`` with
anti-windup so that its state (which has one unstable mode, forced by the plant's zeros at 0 and
infinity) stays bounded and consistent with the saturated voltage.
"""
from __future__ import annotations

from typing import Any, Mapping

from ._util import check_keys, choice, number
from .lti import ANTI_WINDUP, SaturatedLTI, prepare

KEYS = ("voltage_limit_v", "anti_windup", "aw_q", "aw_r")


class BalanceLoop:
    def __init__(self, controller, voltage_limit_v: float = 5.0, anti_windup: str = "observer",
                 aw_q: float = 1.0, aw_r: float = 1.0, batch: int | None = None):
        A, B, C, D, L, k = prepare(controller.A, controller.B, controller.C, controller.D,
                                   anti_windup, aw_q, aw_r)
        self.lti = SaturatedLTI(A, B, C, D, controller.dt, voltage_limit_v, L, batch, k)
        self.dt = controller.dt
        self.anti_windup = anti_windup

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
                   number(params, "aw_r", w, 0, lo_open=True), batch)

    def reset(self, batch="keep") -> None:
        self.lti.reset(batch)

    def step(self, psi_ref, psi):
        """psi_ref, psi (rad) -> V_psi (V), saturated."""
        return self.lti.step(psi_ref - psi)

    @property
    def saturated(self):
        return self.lti.u != self.lti.u_sat
