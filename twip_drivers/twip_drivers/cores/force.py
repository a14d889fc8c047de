"""Handrail force-sensing resistors (FSR): ADC counts <-> grip force.

Each grip has an FSR (paper ref. [38], Interlink FSR guide) in a voltage divider with a fixed
resistor R_m to the ADC (12-bit on the Arduino Due). The FSR's resistance falls roughly
inversely with force; the guide's log-log curve is a power law, R_fsr = R_ref (F / F_ref)^-alpha,
with alpha a little below 1 (the sensor's nonlinearity). Then

    counts = N_adc R_m / (R_m + R_fsr(F))          (forward curve: the sensor model)
    F      = F_ref (R_ref / R_fsr)^(1/alpha),  R_fsr = R_m (N_adc / counts - 1)   (the driver)

Counts below ``min_counts`` (no hand: the FSR is open, above 1 MOhm) read 0 N. An FSR only
senses pressure: a pull reads 0 N.
"""
from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np

from ._params import check_keys, positive

KEYS = ("adc_full_scale", "divider_ohm", "ref_ohm", "ref_force_n", "exponent", "min_counts")


class FsrCurve:
    def __init__(self, adc_full_scale=4095.0, divider_ohm=10e3, ref_ohm=30e3, ref_force_n=1.0,
                 exponent=0.9, min_counts=8.0):
        self.n = float(adc_full_scale)
        self.rm, self.rref, self.fref = float(divider_ohm), float(ref_ohm), float(ref_force_n)
        self.alpha = float(exponent)
        self.min_counts = float(min_counts)

    @classmethod
    def from_params(cls, params: Mapping[str, Any]) -> "FsrCurve":
        check_keys(params, KEYS, "fsr")
        return cls(*(positive(params, k, "fsr", zero_ok=(k == "min_counts")) for k in KEYS))

    def counts(self, force):
        """Ideal (noise-free, unrounded) ADC counts for a force (N); array or scalar."""
        f = np.maximum(np.asarray(force, float), 0.0)
        with np.errstate(divide="ignore"):
            r = np.where(f > 0, self.rref * (np.maximum(f, 1e-300) / self.fref) ** -self.alpha,
                         np.inf)
        return np.where(f > 0, self.n * self.rm / (self.rm + r), 0.0)

    def counts1(self, force: float) -> float:
        """``counts`` for one float (the scalar fast path, same arithmetic)."""
        if not force > 0:
            return 0.0
        r = self.rref * (force / self.fref) ** -self.alpha
        return self.n * self.rm / (self.rm + r)

    def force(self, counts: float) -> float:
        """Force (N) from ADC counts (the driver's conversion); arrays: a batch. A reading
        outside 0 .. adc_full_scale (or not finite) is no ADC code: refused (ValueError naming
        it). 0 counts, and any below ``min_counts``, read 0 N (min_counts 0 divided by 0)."""
        if isinstance(counts, np.ndarray):
            c = np.asarray(counts, float)
            if not np.all((c >= 0.0) & (c <= self.n)):  # NaN fails too
                raise ValueError(f"fsr: ADC reading outside 0..{self.n:g} or not finite in batch")
            c = np.minimum(c, self.n - 0.5)
            ok = (c >= self.min_counts) & (c > 0.0)
            r = self.rm * (self.n / np.where(ok, c, 1.0) - 1.0)
            return np.where(ok, self.fref * (self.rref / r) ** (1.0 / self.alpha), 0.0)
        if not 0.0 <= counts <= self.n:
            raise ValueError(f"fsr: ADC reading {counts!r} is outside 0..{self.n:g} (or not "
                             "finite): no ADC code")
        if counts < self.min_counts or counts == 0.0:
            return 0.0
        c = min(counts, self.n - 0.5)
        r = self.rm * (self.n / c - 1.0)
        return self.fref * (self.rref / r) ** (1.0 / self.alpha)


class ForceConverter:
    """Both grips: (adc_l, adc_r) -> (F_l, F_r) in N."""

    def __init__(self, curve: FsrCurve):
        self.curve = curve

    @classmethod
    def from_params(cls, params: Mapping[str, Any]) -> "ForceConverter":
        return cls(FsrCurve.from_params(params))

    def reset(self) -> None:
        pass

    def step(self, adc_l: float, adc_r: float):
        return self.curve.force(adc_l), self.curve.force(adc_r)
