"""Fault injection at the device boundary: a program of timed faults applied to device readings.

Why here: the fault-injection tests (issue 6) must exercise the real drivers, controllers,
supervisor and watchdogs, so faults are applied where the hardware would fail, to the readings
plant_sim publishes on /device/*, before any node sees them. Pure (no rclpy): plant_sim asks the
program, per sample and topic, whether to drop, delay or alter the reading.

Kinds (``target``: ``imu``, ``encoders`` or ``handrail``; active for ``t0 <= t < t1``, sim s):

- ``dropout``: the reading is not published (a dead sensor, an unplugged cable's digital line).
- ``delay``: the reading is published ``value`` wall seconds after the other readings of the same
  sample (a slow transport; same stamp).
- ``bias`` (imu): ``value`` rad added to the pitch (a BNO055 fusion offset step).
- ``glitch`` (encoders): the counts read ``counts_per_rev + value`` (an impossible count, as a
  corrupted read gives), so the driver must reject it.
- ``unplug`` (``handrail``: both grips; ``handrail_left`` / ``handrail_right``: one): the FSR ADC
  channel reads ``value`` counts (default 0: the divider's pull-down once the sensor is
  unplugged).
- ``estop`` (mcu): the motor controller's hardware e-stop input is asserted: its H-bridges drive
  0 V whatever is commanded, and plant_sim publishes the input on /safety/hardware_estop as
  mcu_bridge does on the robot (at the first sample and at each change).
- ``pause`` (clock): plant_sim holds each sample of the window for ``value`` wall seconds before
  publishing it, logging ``fault pause: ...`` first. Sim time stands still meanwhile, so a test
  can act on the graph (SIGKILL a node) at a known sample whatever the machine's speed.

Spec: a list of dicts ``{"kind", "target", "t0", "t1", "value"}``, or JSON text of that list, or
the path of a .json/.yaml file holding it.
"""
from __future__ import annotations

import dataclasses
import json
import math
import pathlib
from typing import Iterable, Optional, Sequence

TARGETS = ("imu", "encoders", "handrail")
KINDS = {"dropout": TARGETS, "delay": TARGETS, "bias": ("imu",), "glitch": ("encoders",),
         "unplug": ("handrail", "handrail_left", "handrail_right"), "pause": ("clock",),
         "estop": ("mcu",)}
MAX_DELAY_S = 0.5  # wall s: beyond this a lockstep sample would hit plant_sim's deadline anyway
MAX_PAUSE_S = 60.0  # wall s per held sample
ADC_MAX = 4095  # an unplugged FSR channel reads a 12-bit ADC count (the Due's ADC, docs/protocol.md)


class FaultError(ValueError):
    """A fault spec that cannot be applied (names the field and value)."""


@dataclasses.dataclass(frozen=True)
class Fault:
    kind: str
    target: str
    t0: float
    t1: float
    value: float = 0.0

    def __post_init__(self):
        if self.kind not in KINDS:
            raise FaultError(f"fault kind={self.kind!r}: one of {sorted(KINDS)}")
        if self.target not in KINDS[self.kind]:
            raise FaultError(f"fault {self.kind}: target={self.target!r}: one of "
                             f"{list(KINDS[self.kind])}")
        for name in ("t0", "t1", "value"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise FaultError(f"fault {self.kind}/{self.target}: {name}={v!r}: a finite number")
        if not 0.0 <= self.t0 < self.t1:
            raise FaultError(f"fault {self.kind}/{self.target}: t0={self.t0!r}, t1={self.t1!r}:"
                             " need 0 <= t0 < t1")
        if self.kind == "delay" and not 0.0 < self.value <= MAX_DELAY_S:
            raise FaultError(f"fault delay/{self.target}: value={self.value!r}: a wall delay in "
                             f"(0, {MAX_DELAY_S}] s")
        if self.kind == "glitch" and not (self.value >= 0 and self.value == int(self.value)):
            # counts_per_rev + value must stay an impossible count (value -1 read 4095, valid)
            raise FaultError(f"fault glitch/{self.target}: value={self.value!r}: a whole number "
                             ">= 0 of counts past counts_per_rev")
        if self.kind == "unplug" and not (0 <= self.value <= ADC_MAX
                                          and self.value == int(self.value)):
            raise FaultError(f"fault unplug/{self.target}: value={self.value!r}: the ADC count "
                             f"the channel reads, a whole number in 0..{ADC_MAX}")
        if self.kind == "pause" and not 0.0 < self.value <= MAX_PAUSE_S:
            raise FaultError(f"fault pause/{self.target}: value={self.value!r}: a wall hold in "
                             f"(0, {MAX_PAUSE_S}] s")

    def active(self, t: float) -> bool:
        return self.t0 <= t < self.t1


def _quat_mul(a, b):
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz)


class FaultProgram:
    """The faults of one run; ``counts[kind/target]`` counts the readings each one touched."""

    def __init__(self, faults: Iterable[Fault] = ()):
        self.faults = tuple(faults)
        for f in self.faults:
            if not isinstance(f, Fault):
                raise FaultError(f"fault {f!r}: expected a Fault")
        self.counts = {f"{f.kind}/{f.target}": 0 for f in self.faults}
        for i, a in enumerate(self.faults):  # only the first of two overlapping ones would act
            for b in self.faults[i + 1:]:
                if (a.kind, a.target) == (b.kind, b.target) and a.t0 < b.t1 and b.t0 < a.t1:
                    raise FaultError(f"faults {a.kind}/{a.target} over [{a.t0:g}, {a.t1:g}) and "
                                     f"[{b.t0:g}, {b.t1:g}) overlap: one fault of a kind and "
                                     "target at a time (merge them or split the windows)")

    @classmethod
    def from_spec(cls, spec) -> "FaultProgram":
        """From a list of dicts, JSON text of one, or a .json/.yaml file path ('' = none)."""
        if isinstance(spec, str):
            text = spec.strip()
            if not text:
                return cls()
            if not text.startswith("["):
                path = pathlib.Path(text)
                if not path.is_file():
                    raise FaultError(f"faults={spec!r}: neither a JSON list nor a file")
                try:
                    text = path.read_text(encoding="utf-8")
                except (OSError, UnicodeDecodeError) as e:
                    raise FaultError(f"faults file {str(path)!r}: cannot be read as UTF-8 text "
                                     f"({e})") from None
                import yaml
                try:
                    spec = (yaml.safe_load(text) if path.suffix in (".yaml", ".yml")
                            else json.loads(text))
                except (yaml.YAMLError, json.JSONDecodeError) as e:
                    first = str(e).splitlines()[0] if str(e) else type(e).__name__
                    raise FaultError(f"faults file {str(path)!r}: not valid "
                                     f"{'YAML' if path.suffix in ('.yaml', '.yml') else 'JSON'}"
                                     f" ({first})") from None
            else:
                try:
                    spec = json.loads(text)
                except json.JSONDecodeError as e:
                    raise FaultError(f"faults: not valid JSON ({e})") from None
        if not isinstance(spec, (list, tuple)):
            raise FaultError(f"faults={spec!r}: expected a list of faults")
        out = []
        for i, d in enumerate(spec):
            if not isinstance(d, dict):
                raise FaultError(f"faults[{i}]={d!r}: expected a mapping")
            unknown = sorted(set(d) - {"kind", "target", "t0", "t1", "value"})
            if unknown:
                raise FaultError(f"faults[{i}]: unknown key {unknown[0]!r}")
            try:
                out.append(Fault(d["kind"], d["target"], d["t0"], d["t1"], d.get("value", 0.0)))
            except KeyError as e:
                raise FaultError(f"faults[{i}]: missing key {e.args[0]!r}") from None
        return cls(out)

    def __bool__(self) -> bool:
        return bool(self.faults)

    def has(self, kind: str) -> bool:
        """Whether the program holds a fault of ``kind``."""
        return any(f.kind == kind for f in self.faults)

    def _active(self, kind: str, target: str, t: float) -> Optional[Fault]:
        for f in self.faults:
            if f.kind == kind and f.target == target and f.active(t):
                self.counts[f"{kind}/{target}"] += 1
                return f
        return None

    def dropped(self, target: str, t: float) -> bool:
        """Whether the reading of ``target`` at sample time t is lost."""
        return self._active("dropout", target, t) is not None

    def delay(self, target: str, t: float) -> float:
        """Wall seconds to hold back the reading of ``target`` at t (0: none)."""
        f = self._active("delay", target, t)
        return f.value if f else 0.0

    def pause(self, t: float) -> float:
        """Wall seconds to hold the sample at t before it is published (0: none)."""
        f = self._active("pause", "clock", t)
        return f.value if f else 0.0

    def estop(self, t: float) -> bool:
        """Whether the MCU's hardware e-stop input is asserted at sample time t."""
        return self._active("estop", "mcu", t) is not None

    def imu(self, t: float, orientation: Sequence[float]) -> tuple:
        """The quaternion (x, y, z, w) with the pitch bias of an active ``bias`` fault."""
        f = self._active("bias", "imu", t)
        if f is None:
            return tuple(orientation)
        h = 0.5 * f.value  # q * q_y(bias): yaw about z, then pitch + bias about y
        return _quat_mul(tuple(orientation), (0.0, math.sin(h), 0.0, math.cos(h)))

    def encoders(self, t: float, counts: Sequence[float], counts_per_rev: int) -> tuple:
        f = self._active("glitch", "encoders", t)
        if f is None:
            return tuple(counts)
        bad = float(int(counts_per_rev) + int(f.value))
        return (bad, bad)

    def handrail(self, t: float, adc: Sequence[float]) -> tuple:
        left, right = (float(a) for a in adc)
        for side in ("handrail", "handrail_left", "handrail_right"):
            f = self._active("unplug", side, t)
            if f is not None:
                left = float(f.value) if side != "handrail_right" else left
                right = float(f.value) if side != "handrail_left" else right
        return left, right
