"""Grip detection from the handrail forces, with hysteresis between two thresholds.

Why hysteresis: a force hovering at one threshold would flicker the hands-on flag every sample;
the supervisor adds the counted confirmation (hands_on_samples / hands_off_samples) on top.
A non-finite force (a sensor fault the driver let through) counts as hands off.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Any, Mapping

from twip_control.safety.params import ParamError, from_mapping, non_negative, positive

_PREFIX = "grip."


@dataclasses.dataclass(frozen=True)
class GripParams:
    on_threshold: float  # N: either grip at or above this -> hands on
    off_threshold: float  # N: both grips at or below this -> hands off

    def __post_init__(self):
        on = positive(_PREFIX, "on_threshold", self.on_threshold)
        off = non_negative(_PREFIX, "off_threshold", self.off_threshold)
        if off >= on:
            raise ParamError(f"{_PREFIX}off_threshold={self.off_threshold!r}: must be below "
                             f"on_threshold={self.on_threshold!r}")

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> "GripParams":
        return from_mapping(cls, values, _PREFIX)


class GripDetector:
    def __init__(self, params: GripParams):
        self.p = params
        self.hands_on = False

    def update(self, f_left: float, f_right: float) -> bool:
        if not (math.isfinite(f_left) and math.isfinite(f_right)):
            self.hands_on = False
            return False
        f = max(abs(f_left), abs(f_right))
        if f >= self.p.on_threshold:
            self.hands_on = True
        elif f <= self.p.off_threshold:
            self.hands_on = False
        return self.hands_on


class OneSidedGrip:
    """Names a grip that stays silent while the other one pushes.

    Why: the robot walks only when both grips read at least ``push_n`` (Eq. 32's 2 N) and turns
    only when both read at least ``silent_n`` (``min_grip_n``). A walker pushing with one hand,
    or a grip whose sensor is unplugged (the divider's pull-down reads 0 N, exactly as no hand
    does), gets no motion and no fault: the robot simply holds. After ``warn_samples`` samples
    of one grip below ``silent_n`` while the other reads at least ``push_n``, ``step`` names the
    silent side, so /diagnostics can say why the robot does not follow. It is a report, not a
    stop: the robot is already holding. A non-finite force is a silent grip.
    """

    def __init__(self, push_n: float, silent_n: float, warn_samples: int):
        if not 0.0 <= silent_n < push_n:
            raise ValueError(f"one-sided grip: silent_n={silent_n!r} must be in [0, "
                             f"push_n={push_n!r})")
        if int(warn_samples) < 1:
            raise ValueError(f"one-sided grip: warn_samples={warn_samples!r} must be >= 1")
        self.push_n, self.silent_n, self.warn_samples = float(push_n), float(silent_n), int(
            warn_samples)
        self.reset()

    def reset(self) -> None:
        self.side = ""  # the side reported silent ("" while none is)
        self._candidate = ""
        self._samples = 0

    def _silent(self, f: float) -> bool:
        return not math.isfinite(f) or abs(f) < self.silent_n

    def step(self, f_left: float, f_right: float) -> str:
        """The silent side ("left" / "right") once it has lasted ``warn_samples``, else ""."""
        pushing = {"left": math.isfinite(f_left) and abs(f_left) >= self.push_n,
                   "right": math.isfinite(f_right) and abs(f_right) >= self.push_n}
        candidate = ("left" if pushing["right"] and self._silent(f_left) else
                     "right" if pushing["left"] and self._silent(f_right) else "")
        if candidate != self._candidate:
            self._candidate, self._samples = candidate, 0
        self._samples += bool(candidate)
        self.side = candidate if self._samples >= self.warn_samples else ""
        return self.side
