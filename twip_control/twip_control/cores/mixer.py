"""Decoupling mixer, Section 5 (Eq. 23-26): V_r = 0.5 V_psi - 0.5 V_phi, V_l = 0.5 V_psi + 0.5 V_phi.

D_11 = D_21 = 0.5 and D_12 = -D_22 = -0.5 make the balance (psi) and steering (phi) channels
independent because G_22 = G_21 and G_31 = -G_32 (Eq. 22). Per-motor saturation |V_l|, |V_r| <=
``motor_voltage_limit_v`` keeps the pitch channel's priority: V_psi is applied in full (clipped
only if it alone exceeds 2 V_max), and V_phi gets whatever headroom is left,
|V_phi| <= 2 (V_max - |V_psi| / 2), so balancing never gives way to turning.
"""
from __future__ import annotations

import math
from typing import Any, Mapping, NamedTuple

import numpy as np

from ._util import ParamError, check_keys, is_batch, number, sat

KEYS = ("motor_voltage_limit_v",)


class MixerOutput(NamedTuple):
    v_left: Any
    v_right: Any
    v_psi: Any  # as applied (after priority saturation)
    v_phi: Any


class Mixer:
    def __init__(self, motor_voltage_limit_v: float = 5.0):
        self.v_max = float(motor_voltage_limit_v)

    @classmethod
    def from_params(cls, params: Mapping[str, Any]) -> "Mixer":
        check_keys(params, KEYS, where="mixer")
        return cls(number(params, "motor_voltage_limit_v", "mixer", 0, lo_open=True))

    def reset(self, batch="keep") -> None:  # stateless; here for a uniform core API
        pass

    def step(self, v_psi, v_phi) -> MixerOutput:
        """A non-finite input is refused (ParamError): NaN passes every comparison of the
        saturation, and both motors would get NaN while v_phi read back as applied."""
        vmax = self.v_max
        if not (is_batch(v_psi) or is_batch(v_phi)):  # one plant: floats, same arithmetic
            if not (math.isfinite(v_psi) and math.isfinite(v_phi)):
                raise ParamError(f"mixer: V_psi={v_psi!r}, V_phi={v_phi!r} are not both finite")
            lim = 2.0 * vmax
            v_psi = -lim if v_psi < -lim else (lim if v_psi > lim else v_psi)
            head = lim - abs(v_psi)
            v_phi = -head if v_phi < -head else (head if v_phi > head else v_phi)
            return MixerOutput(0.5 * v_psi + 0.5 * v_phi, 0.5 * v_psi - 0.5 * v_phi, v_psi, v_phi)
        if not (np.all(np.isfinite(v_psi)) and np.all(np.isfinite(v_phi))):
            raise ParamError("mixer: V_psi and V_phi are not all finite")
        v_psi = sat(v_psi, 2.0 * vmax)
        head = 2.0 * vmax - abs(v_psi)
        v_phi = sat(v_phi, head)
        return MixerOutput(0.5 * v_psi + 0.5 * v_phi, 0.5 * v_psi - 0.5 * v_phi, v_psi, v_phi)
