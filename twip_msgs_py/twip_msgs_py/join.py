"""Pairing inputs of one sample by header stamp (pure Python, no ROS).

Why: DDS gives no ordering across topics, so a stage that needs several inputs of sample k must
collect them by stamp, never by arrival order. A stage fires exactly once per stamp, when the
last of its inputs for that stamp arrives; older incomplete samples are dropped and counted,
and a message for a stamp that already fired (or is older than the last fired one) is refused.

A stage that must not wait forever for an input that never comes passes the wall time with the
inputs that start a sample's clock (``add(..., now=)``, or ``touch`` for a sign of the sample that
is not one of its inputs); ``overdue`` then names the oldest sample whose clock ran past a
timeout, and ``complete`` fires it with what it has.

``skip_absent``: an input that ``ABSENT_AFTER`` (2) forced samples in a row lacked is *absent*,
and the samples after them fire as soon as their other inputs are in (the absent one as None,
counted in ``forced``), until a message of it arrives again. Two, not one: after a single lost
message the input is usually back in the next sample, a little after the others, and firing
without it then computed that sample on the bridge as well (on the emulated serial path the
pitch strayed 2.2 deg from the undisturbed run, CI 2026-12-22). Why: waiting the timeout again in every sample delays every output
by the timeout; in realtime that is beyond the control period (50-60 ms at 25 ms), every
command missed its deadline and the robot fell within 0.65 s of losing its encoders or force
sensors while walking, where the stop should have been controlled (measured 2026-12-22; the
lockstep graph, which waits for the late commands, hid it). The first message of an input
coming back may arrive after its sample fired without it: that sample is computed without it
once more (the message is counted late), the next one waits for it again.
"""
from __future__ import annotations

from typing import Iterable, Optional

ABSENT_AFTER = 2  # forced samples in a row without an input before it counts as absent


class StampJoin:
    """Collect one value per input key for each stamp; ``add`` returns the complete set once."""

    def __init__(self, keys: Iterable[str], max_pending: int = 8, skip_absent: bool = False,
                 may_skip=None):
        self.keys = tuple(keys)
        self.skip_absent = bool(skip_absent)
        # (key, stamp) -> bool: whether sample ``stamp`` may go without absent input ``key``
        # (None: always); a False leaves it to its timeout (``overdue``/``force``), and the
        # samples after it wait for it (they never drop it by firing first)
        self.may_skip = may_skip
        self.absent: set = set()  # inputs ABSENT_AFTER forced samples lacked (skip_absent)
        self._misses: dict = {}  # input -> forced samples in a row that lacked it
        if not self.keys or len(set(self.keys)) != len(self.keys):
            raise ValueError(f"StampJoin keys must be distinct and non-empty: {self.keys!r}")
        self.max_pending = int(max_pending)
        self._pending: dict[int, dict] = {}
        self._first: dict[int, float] = {}  # stamp -> wall time its clock started (pending only)
        self.last_fired: Optional[int] = None
        self.fired = 0
        self.dropped = 0  # samples given up incomplete (a newer sample completed first)
        self.late = 0  # messages for a stamp that already fired or was given up
        self.duplicates = 0
        self.forced = 0  # samples fired by ``complete`` with inputs missing

    def _skippable(self, key: str, stamp_ns: int) -> bool:
        if key not in self.absent:
            return False
        if self.may_skip is None:
            return True
        if any(s < stamp_ns for s in self._pending):
            return False  # an older sample waits (may_skip said no): decided in order
        return bool(self.may_skip(key, stamp_ns))

    def _is_late(self, stamp_ns: int) -> bool:
        return self.last_fired is not None and stamp_ns <= self.last_fired

    def _slot(self, stamp_ns: int, now: Optional[float]) -> dict:
        slot = self._pending.setdefault(stamp_ns, {})
        if now is not None:
            self._first.setdefault(stamp_ns, now)
        return slot

    def _drop(self, stamp_ns: int) -> dict:
        self._first.pop(stamp_ns, None)
        return self._pending.pop(stamp_ns, {})

    def _trim(self) -> None:
        while len(self._pending) > self.max_pending:
            self._drop(min(self._pending))
            self.dropped += 1

    def add(self, key: str, stamp_ns: int, value, now: Optional[float] = None) -> Optional[dict]:
        """Store ``value`` for (key, stamp); returns {key: value} when the stamp is complete.
        ``now`` (wall s): this input starts the sample's clock for ``overdue``."""
        if key not in self.keys:
            raise KeyError(f"StampJoin: unknown input {key!r}; inputs: {self.keys!r}")
        self.saw(key)
        if self._is_late(stamp_ns):
            self.late += 1
            return None
        slot = self._slot(stamp_ns, now)
        if key in slot:
            self.duplicates += 1
        slot[key] = value
        return self._fire_if_complete(stamp_ns, slot)

    def saw(self, key: str) -> None:
        """A message of ``key`` arrived (also one a stage refuses before ``add``, e.g. for a
        sample it already decided): it is back, the next samples wait for it again."""
        self.absent.discard(key)
        self._misses.pop(key, None)

    def take_ready(self) -> list:
        """[(stamp, {key: value})] of the waiting samples that an input newly absent completes
        (call after ``complete``), oldest first; each fires as ``add`` would fire it."""
        out = []
        for stamp in sorted(self._pending):
            if stamp in self._pending and all(k in self._pending[stamp] or
                                              self._skippable(k, stamp) for k in self.keys):
                got = self._fire_if_complete(stamp, self._pending[stamp])
                if got is not None:
                    out.append((stamp, got))
        return out

    def _fire_if_complete(self, stamp_ns: int, slot: dict) -> Optional[dict]:
        missing = [k for k in self.keys if k not in slot]
        if any(not self._skippable(k, stamp_ns) for k in missing):
            self._trim()
            return None
        self._drop(stamp_ns)
        self.discard_before(stamp_ns)
        self.last_fired = stamp_ns
        self.fired += 1
        if missing:  # only absent inputs missing (skip_absent)
            self.forced += 1
            slot.update({k: None for k in missing})
        return slot

    def touch(self, stamp_ns: int, now: float) -> Optional[dict]:
        """A sign that sample ``stamp_ns`` exists that is not one of its inputs (e.g. another
        stage's output of that stamp): starts its clock; ignored once the stamp has fired.
        Returns the sample (every input None) when all its inputs are absent (skip_absent)."""
        if self._is_late(stamp_ns):
            return None
        slot = self._slot(stamp_ns, now)
        if self.skip_absent and all(self._skippable(k, stamp_ns) for k in self.keys):
            return self._fire_if_complete(stamp_ns, slot)
        self._trim()
        return None

    def overdue(self, now: float, timeout: float,
                since: float = float("-inf")) -> Optional[int]:
        """The oldest pending stamp whose clock started at least ``timeout`` before ``now``.
        ``since`` (wall s): no clock starts before it -- the end of a stall of the stage itself,
        when the inputs that came during the stall are still queued behind this call."""
        if not self._first:
            return None
        stamp = min(self._first)
        return stamp if now - max(self._first[stamp], since) >= timeout else None

    def complete(self, stamp_ns: int, fill=None) -> Optional[dict]:
        """Fire ``stamp_ns`` now with ``fill`` for its missing inputs (a stage's timeout: an
        input of that sample never came); None if it already fired. Counted in ``forced``."""
        if self._is_late(stamp_ns):
            return None
        had = self._pending.get(stamp_ns)
        if self.skip_absent and had is not None:  # a sample that began (an input, or a sign
            for k in self.keys:  # of it): what it lacks was missed once more
                if k not in had:
                    self._misses[k] = self._misses.get(k, 0) + 1
                    if self._misses[k] >= ABSENT_AFTER:
                        self.absent.add(k)
        slot = {k: fill for k in self.keys}
        slot.update(self._drop(stamp_ns))
        self.discard_before(stamp_ns)
        self.last_fired = stamp_ns
        self.fired += 1
        self.forced += 1
        return slot

    def force(self, stamp_ns: int, fill=None) -> list:
        """A stage's timeout in one call: ``complete`` then ``take_ready``. Returns [(stamp,
        {key: value})] of every sample it fires: ``stamp_ns`` first (none if it had fired),
        then the waiting samples that only lacked an input it made absent, oldest first."""
        got = self.complete(stamp_ns, fill)
        return ([] if got is None else [(stamp_ns, got)]) + self.take_ready()

    def discard_before(self, stamp_ns: int) -> None:
        """Give up every incomplete sample older than ``stamp_ns`` (counted as dropped)."""
        for old in [s for s in self._pending if s < stamp_ns]:
            self._drop(old)
            self.dropped += 1

    @property
    def pending(self) -> int:
        return len(self._pending)
