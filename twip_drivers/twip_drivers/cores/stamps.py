"""Sample stamps on the control grid k * T for readings that arrive on a clock (the bridges).

Why pure: the stamping rule decides which reading the graph pairs with which sample, so it is
tested here without a port or a clock.

``ClockStamper`` (mcu_bridge, ``stamp_source: clock``): a reading is stamped with the period it
arrives in, never a later one. A second reading in a period that already has a stamp (transport
jitter near a period boundary, or an MCU crystal slightly fast) is *held* and published when the
next period begins, stamped with that period; a third one in the same period replaces the held
one (latest wins; the older is dropped and counted). So no stamp is ever ahead of the clock and
a reading is at most one period old when published. (It used to take ``last + T`` at once: with
a fast crystal that lead grew without limit.)
"""
from __future__ import annotations

from typing import Any, List, Optional, Tuple

WRAP_US = 1 << 32  # mcu_time_us is a uint32 of microseconds


def grid_ns(now_ns: int, period_ns: int) -> int:
    """The stamp k * T of the control period that contains ``now_ns``."""
    return (int(now_ns) // int(period_ns)) * int(period_ns)


def mcu_time_stamp(mcu_time_us: int, now_ns: int, period_ns: int) -> int:
    """``stamp_source: mcu_time``: the frame's uint32 microseconds unwrapped to the value nearest
    ``now_ns``, rounded to the nearest grid stamp."""
    now_us = int(now_ns) // 1000
    us = mcu_time_us + ((now_us - mcu_time_us + WRAP_US // 2) // WRAP_US) * WRAP_US
    return round(us * 1000 / period_ns) * period_ns


class ClockStamper:
    """Stamps readings by arrival period; at most one reading held for the next period."""

    def __init__(self, period_ns: int):
        if int(period_ns) <= 0:
            raise ValueError(f"period_ns={period_ns!r} must be > 0")
        self.period_ns = int(period_ns)
        self.last_stamp = -1
        self.held: Optional[Any] = None
        self.counts = {"stamp_held": 0, "stamp_merged": 0}

    def tick(self, now_ns: int) -> List[Tuple[int, Any]]:
        """[(stamp, reading)] of a held reading once a new period has begun (else [])."""
        stamp = grid_ns(now_ns, self.period_ns)
        if self.held is None or stamp <= self.last_stamp:
            return []
        r, self.held = self.held, None
        self.last_stamp = stamp
        return [(stamp, r)]

    def arrive(self, now_ns: int, reading: Any) -> List[Tuple[int, Any]]:
        """[(stamp, reading)] to publish now: a held reading whose period has come first, then
        this one if its period has no stamp yet; otherwise this one is held (counted)."""
        out = self.tick(now_ns)
        stamp = grid_ns(now_ns, self.period_ns)
        if stamp > self.last_stamp:
            self.last_stamp = stamp
            out.append((stamp, reading))
            return out
        if self.held is not None:
            self.counts["stamp_merged"] += 1
        else:
            self.counts["stamp_held"] += 1
        self.held = reading
        return out
