"""Speed and acceleration limits on the walk command (the handrail intent, Eq. 32-33).

Why a separate core: the walk command comes from a person's hands; a sudden shove must not
become a sudden acceleration under them, and the controlled stop (hands off, e-stop) must
decelerate at a known rate. The supervisor says *whether* to walk (speed_scale, stop_request);
this limiter says *how fast it may change*. Velocity- and acceleration-limited like the
ros2_controllers speed limiter; reversing first decelerates to zero.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Any, Mapping

from twip_control.safety.params import ParamError, at_most, from_mapping, positive

_PREFIX = "walk_limits."
# the loosest walk limits accepted (SI): beyond them a limit no longer limits a walk
WALK_LIMIT_CAPS = {"v_max_forward": 1.0, "v_max_backward": 0.5, "accel_max": 2.0,
                   "decel_max": 3.0, "yaw_rate_max": 1.6, "yaw_accel_max": 6.0}


@dataclasses.dataclass(frozen=True)
class WalkLimitParams:
    """All required: the values belong in config (docs/safety.md suggests them)."""

    v_max_forward: float  # m/s
    v_max_backward: float  # m/s (magnitude)
    accel_max: float  # m/s^2, speeding up
    decel_max: float  # m/s^2, slowing down (the controlled stop)
    yaw_rate_max: float  # rad/s
    yaw_accel_max: float  # rad/s^2

    def __post_init__(self):
        for f in dataclasses.fields(self):
            at_most(_PREFIX, f.name, positive(_PREFIX, f.name, getattr(self, f.name)),
                    WALK_LIMIT_CAPS[f.name], "a walker's pace; docs/safety.md")

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> "WalkLimitParams":
        return from_mapping(cls, values, _PREFIX)


def _toward(x: float, target: float, step: float) -> float:
    return min(target, x + step) if target > x else max(target, x - step)


class WalkLimiter:
    """Limited (v, w) from a target (v, w), one control period at a time."""

    def __init__(self, params: WalkLimitParams):
        self.p = params
        self.v = 0.0
        self.w = 0.0
        self.rejected_targets = 0  # non-finite targets, replaced by a stop

    def reset(self, v: float = 0.0, w: float = 0.0) -> None:
        self.v, self.w = float(v), float(w)

    def step(self, v_target: float, w_target: float, dt: float, speed_scale: float = 1.0,
             stop: bool = False) -> tuple:
        """Advance by ``dt``; ``stop`` (or scale 0) ramps both to zero at the decel limits."""
        if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
            raise ParamError(f"walk limiter dt={dt!r}: must be a finite number > 0")
        if not (math.isfinite(speed_scale) and 0.0 <= speed_scale <= 1.0):
            raise ParamError(f"walk limiter speed_scale={speed_scale!r}: must be within 0..1")
        p = self.p
        if not (math.isfinite(v_target) and math.isfinite(w_target)):
            self.rejected_targets += 1
            stop = True
        if stop:
            v_target = w_target = 0.0
        v_t = min(max(v_target, -speed_scale * p.v_max_backward), speed_scale * p.v_max_forward)
        w_lim = speed_scale * p.yaw_rate_max
        w_t = min(max(w_target, -w_lim), w_lim)
        if self.v * v_t < 0.0:
            v_t = 0.0  # reversing: first come to a stop
        speeding_up = abs(v_t) > abs(self.v)
        self.v = _toward(self.v, v_t, (p.accel_max if speeding_up else p.decel_max) * dt)
        self.w = _toward(self.w, w_t, p.yaw_accel_max * dt)
        return self.v, self.w
