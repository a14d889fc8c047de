"""Whether the controllers' output reaches the motors, read from the command the mixer sent.

Why: the mixer gates the motors (0 V while the supervisor keeps them off: idle and armed on the
robot, fallen, a stale-IMU stop), but the controllers compute every sample. Run on while their
output is not applied, they wind up as if it were: the balance controller's unstable mode runs
to +5 V, the velocity integrator to its 3 deg limit, the hold point stays where the first sample
put it, the heading reference trails up to 30 deg behind, the walk command follows the hands.
At engagement the mixer passed all of it at once: 22 deg of pitch, 2 m/s and 1.6 m of travel in
a reviewer's offline harness of a robot held still for 3 s before it was armed.

Anti-windup's rule is to feed a controller what the actuator really did; for a gate that is
0 V, so the loops hold their reset state while the motors get exactly 0 V and start from it
(bumpless) when the voltage comes back. The mixer's command is the evidence, not the
supervisor's decision: with ``auto_arm`` (simulation) the mixer passes voltage before the
supervisor engages, with ``use_supervisor: false`` it never gates; its command says what
happened either way. A command of exactly 0 V on both motors is what the mixer sends when it
gates (or its watchdog times out); balance and steering loops that drive the robot do not
compute exactly 0.0 V on both channels.
"""
from __future__ import annotations

from typing import Optional


class AppliedVoltage:
    """The newest motor command seen (by stamp); ``gated`` while it was 0 V on both motors."""

    def __init__(self):
        self.stamp_ns: Optional[int] = None
        self.gated = False  # no command seen yet: not gated (the loops run as offline)

    def observe(self, stamp_ns: int, v_left: float, v_right: float) -> None:
        """A /device/motor_cmd; an older stamp than the newest seen changes nothing."""
        if self.stamp_ns is not None and stamp_ns <= self.stamp_ns:
            return
        self.stamp_ns = int(stamp_ns)
        self.gated = v_left == 0.0 and v_right == 0.0
