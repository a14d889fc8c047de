"""Command watchdog: no fresh command within the timeout -> zero output.

Why: a silent controller's last command must never keep being applied (Upkie issue #388: a
stale command is never safe). Used by the mixer (on the pitch/yaw voltages it combines) and by
the motor driver (on the voltages it sends to the MCU); the MCU firmware has its own copy
(docs/protocol.md). Clock-agnostic: the caller passes ``now`` in seconds from the clock it
trusts (sim time in lockstep, a monotonic clock on the hardware).
"""
from __future__ import annotations

import dataclasses
import math
from typing import Optional, Sequence

from twip_control.safety.params import ParamError, count, positive

_EPS = 1e-9  # s: a command exactly `timeout` old is still fresh despite float rounding


@dataclasses.dataclass
class WatchdogCounters:
    accepted: int = 0
    rejected_nonfinite: int = 0  # a NaN/inf value: never applied
    rejected_stale: int = 0  # the command's stamp was already older than the timeout
    rejected_out_of_order: int = 0  # stamp not newer than the last accepted one
    rejected_future: int = 0  # stamp more than the timeout ahead of the clock
    trips: int = 0  # fresh -> expired transitions (each one zeroed the output)

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


MAX_TIMEOUT_S = 0.5  # a command watchdog that holds longer no longer protects (20 periods)


class CommandWatchdog:
    """Holds the last accepted command and hands it out only while it is fresh."""

    def __init__(self, timeout: float = 0.1, channels: int = 2, name: str = "watchdog"):
        self.timeout = positive(f"{name}.", "timeout", timeout)
        if self.timeout > MAX_TIMEOUT_S:
            raise ParamError(f"{name}={timeout!r}: beyond {MAX_TIMEOUT_S} s a dead controller's "
                             "last voltage would be applied that long (issue 6: 0.1 s)")
        self.channels = count(f"{name}.", "channels", channels)
        self._zero = (0.0,) * self.channels
        self._values = self._zero
        self._fed_at: Optional[float] = None
        self._stamp: Optional[float] = None  # the newest stamp accepted (out-of-order check)
        self._cmd_stamp: Optional[float] = None  # the held command's own stamp (None: none)
        self._was_fresh = False
        self.counters = WatchdogCounters()

    def feed(self, now: float, values: Sequence[float], stamp: Optional[float] = None) -> bool:
        """Offer a command received at ``now`` (``stamp``: the sample it answers, same clock).

        Returns whether it was accepted. Non-finite values, a stamp already older than the
        timeout, one more than the timeout ahead of ``now`` and one not newer than the last
        accepted one are refused (and counted).
        """
        vals = tuple(float(v) for v in values)
        if len(vals) != self.channels:
            raise ParamError(f"watchdog command has {len(vals)} values, expected {self.channels}")
        c = self.counters
        if not all(math.isfinite(v) for v in vals):
            c.rejected_nonfinite += 1
            return False
        if stamp is not None:
            if not math.isfinite(stamp) or now - stamp > self.timeout + _EPS:
                c.rejected_stale += 1
                return False
            if stamp - now > self.timeout + _EPS:
                # as the reference of the order check it would refuse every healthy command
                # until the clock caught up (one stamped 5 s ahead: 5 s of 0 V)
                c.rejected_future += 1
                return False
            if self._stamp is not None and stamp <= self._stamp:
                c.rejected_out_of_order += 1
                return False
            self._stamp = stamp
        self._values, self._fed_at, self._cmd_stamp = vals, now, stamp
        c.accepted += 1
        return True

    def fresh(self, now: float) -> bool:
        """The held command is at most ``timeout`` old: counted from its stamp when it had one
        (a command that arrived 90 ms late has 10 ms left, as ros2_controllers count a
        command's age from its header), from its arrival otherwise or when the stamp lies
        ahead of the arrival. A clock that ran backwards past the arrival counts as expired."""
        if self._fed_at is None or now < self._fed_at:
            return False
        born = self._fed_at if self._cmd_stamp is None else min(self._cmd_stamp, self._fed_at)
        return now - born <= self.timeout + _EPS

    def output(self, now: float) -> tuple:
        """The last command if fresh, else zeros (and a trip is counted once per expiry)."""
        ok = self.fresh(now)
        if self._was_fresh and not ok:
            self.counters.trips += 1
        self._was_fresh = ok
        return self._values if ok else self._zero

    def reset(self) -> None:
        """Forget the last command and stamp (e.g. after the simulation restarted its clock)."""
        self._values, self._fed_at, self._stamp, self._was_fresh = self._zero, None, None, False
        self._cmd_stamp = None
