"""Absolute wheel-encoder counts -> wheel angle (rad, unwrapped) and rate (rad/s).

The encoders sit on the wheel shafts, mounted on the body: they measure the wheel angle relative
to the body over one turn, 0 .. counts_per_rev - 1 (12-bit absolute encoders assumed: the paper
names "absolute rotary encoders" without a resolution). Successive readings are unwrapped by
taking the count difference modulo one turn into [-N/2, N/2) (valid while a wheel turns less
than half a turn per sample: 20 rev/s at 40 Hz), and the rate is the backward difference over
``periods`` control periods (first sample: rate 0). Left and right are independent.

Why ``periods``: a refused reading in between makes the count difference span several periods;
dividing it by one period gave 3x the rate after the two refused samples of a ``glitch``.
``step(..., periods=n)`` divides by n periods (default 1, so the offline simulator's calls and
results are unchanged); encoder_driver passes 1 + the readings it refused (a reading lost on
DDS is not seen there: 2x for one sample). After a gap of more than
``max_gap_periods`` the wheel may have turned half a turn (the unwrap aliases), so the reading
only re-anchors: angle by the nearest difference, no rate (``step`` returns None); the next
reading gives a one-period rate again.
"""
from __future__ import annotations

import math
from typing import Any, Mapping, NamedTuple, Optional

import numpy as np

from ._params import DeviceParamError, check_keys, positive

KEYS = ("counts_per_rev",)
# 4 periods (0.1 s at 40 Hz): the unwrap holds up to 5 rev/s, 4.8 m/s on r = 0.1524 m wheels,
# ten times the 0.5 m/s walk limit; longer gaps are stale encoders for the supervisor anyway
MAX_GAP_PERIODS = 4.0


class WheelState(NamedTuple):
    angle_l: float  # rad, unwrapped, relative to the body
    angle_r: float
    rate_l: float   # rad/s
    rate_r: float


class EncoderConverter:
    def __init__(self, counts_per_rev: int, dt: float, max_gap_periods: float = MAX_GAP_PERIODS):
        if int(counts_per_rev) != counts_per_rev or counts_per_rev < 2:
            raise DeviceParamError(f"encoder.counts_per_rev={counts_per_rev!r}: an integer >= 2")
        if not dt > 0:
            raise DeviceParamError(f"encoder: sample time {dt!r} must be > 0")
        if not max_gap_periods >= 1:
            raise DeviceParamError(f"encoder: max_gap_periods={max_gap_periods!r} must be >= 1")
        self.max_gap_periods = float(max_gap_periods)
        self.n = int(counts_per_rev)
        self.scale = 2.0 * math.pi / self.n
        self.dt = float(dt)
        self.reset()

    @classmethod
    def from_params(cls, params: Mapping[str, Any], dt: float) -> "EncoderConverter":
        check_keys(params, KEYS, "encoder")
        return cls(positive(params, "counts_per_rev", "encoder"), dt)

    def reset(self) -> None:
        self.last = None
        self.turns = [0, 0]  # unwrapped counts

    def _rate(self, periods) -> Optional[float]:
        """rad/s per count over ``periods``; None beyond ``max_gap_periods`` (re-anchor)."""
        if periods == 1:  # the exact expression of every one-period step (bit-identical)
            return self.scale / self.dt
        if not (math.isfinite(periods) and periods > 0):
            raise DeviceParamError(f"encoder: elapsed periods {periods!r} must be > 0")
        if periods > self.max_gap_periods:
            return None
        return self.scale / (self.dt * periods)

    def _step_batch(self, cl, cr, periods=1) -> Optional[WheelState]:
        c = np.stack([cl, cr])
        if not (np.all(np.isfinite(c)) and np.all(c == np.floor(c)) and np.all(c >= 0)
                and np.all(c < self.n)):
            raise DeviceParamError(f"encoder: counts outside 0..{self.n - 1} or not integer")
        rate = self._rate(periods)
        n, half = self.n, self.n // 2
        if self.last is None:
            d = np.zeros_like(c)
            self.turns = c.copy()
            rate = 0.0 if rate is None else rate
        else:
            d = (c - self.last + half) % n - half
            self.turns = self.turns + d
        self.last = c
        if rate is None:
            return None
        s = self.scale
        return WheelState(self.turns[0] * s, self.turns[1] * s, d[0] * rate, d[1] * rate)

    def _check(self, c):
        if not (math.isfinite(c) and 0 <= c < self.n and c == int(c)):
            raise DeviceParamError(f"encoder: count {c!r} outside 0..{self.n - 1} or not integer")
        return int(c)

    def step(self, count_l: float, count_r: float, periods: float = 1) -> Optional[WheelState]:
        """One reading; ``periods``: control periods since the last accepted reading (2 after a
        lost one). None: a gap beyond ``max_gap_periods``, re-anchored without a rate. A bad
        count raises before any state changes, so the next reading differences against the
        last good one."""
        if isinstance(count_l, np.ndarray):
            return self._step_batch(np.asarray(count_l, float), np.asarray(count_r, float),
                                    periods)
        n, half = self.n, self.n // 2
        cl, cr = int(count_l), int(count_r)  # raises on NaN/inf
        if not (0 <= cl < n and 0 <= cr < n and cl == count_l and cr == count_r):
            self._check(count_l)
            self._check(count_r)
        rate = self._rate(periods)  # a bad ``periods`` raises before the state changes
        if self.last is None:
            self.turns = [cl, cr]
            dl = dr = 0
            rate = 0.0 if rate is None else rate
        else:
            dl = (cl - self.last[0] + half) % n - half
            dr = (cr - self.last[1] + half) % n - half
            self.turns = [self.turns[0] + dl, self.turns[1] + dr]
        self.last = (cl, cr)
        if rate is None:
            return None
        s = self.scale
        return WheelState(self.turns[0] * s, self.turns[1] * s, dl * rate, dr * rate)
