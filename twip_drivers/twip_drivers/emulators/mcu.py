"""Motor/IO microcontroller emulator: the firmware side of docs/protocol.md on a pseudo-terminal.

It streams SENSORS frames (encoders and FSRs from a state source callback) either every
``period`` seconds on its own thread or one per :meth:`emit` call (deterministic tests, or a
lockstep plant simulator that emits when it has sampled), parses MOTOR_CMD frames and applies
them through the firmware watchdog: no valid command within ``watchdog_timeout`` -> zero
voltage, reported in the status bits. ``on_command`` lets the plant simulator take the voltages.

Fault injection: garbage bytes, frames with a corrupted byte (CRC fails), dropped frames
(sequence gap), unplug/replug (a reboot: sequence numbers restart).
"""
from __future__ import annotations

import collections
import dataclasses
import threading
import time
from typing import Callable, Optional

from twip_drivers.emulators.pty_device import PtyDevice
from twip_drivers.serial import mcu_protocol as mp


@dataclasses.dataclass(frozen=True)
class McuInputs:
    """What the MCU's inputs read at one instant."""

    enc_left: int = 0  # absolute encoder counts
    enc_right: int = 0
    fsr_left: int = 0  # ADC counts 0..4095
    fsr_right: int = 0
    estop: bool = False  # hardware e-stop input


def inputs_from_device(counts, adc, estop: bool = False) -> McuInputs:
    """Adapter: the plant simulator's /device/encoders counts and /device/handrail ADC codes
    (floats, left then right) -> McuInputs (integers, ADC clipped to the 12-bit range)."""
    def code(x):
        return min(max(int(round(x)), 0), mp.FSR_MAX)
    return McuInputs(int(round(counts[0])), int(round(counts[1])), code(adc[0]), code(adc[1]),
                     bool(estop))


class McuEmulator(PtyDevice):
    def __init__(self, state_source: Callable[[], McuInputs] = McuInputs,
                 period: Optional[float] = None, watchdog_timeout: float = 0.1,
                 on_command: Optional[Callable[[mp.MotorCommand, float], None]] = None,
                 clock: Callable[[], float] = time.monotonic, link_dir: Optional[str] = None,
                 name: str = "mcu"):
        if period is not None and not period > 0:
            raise ValueError(f"period={period!r} must be > 0 (or None for emit() only)")
        self.state_source = state_source
        self.period = period
        self.watchdog_timeout = watchdog_timeout
        self.on_command = on_command
        self._clock = clock
        self._faults = threading.Lock()
        self._garbage = b""
        self._corrupt = 0
        self._drop = 0
        self.commands = collections.deque(maxlen=100_000)  # (t, MotorCommand) as received
        self.frames_sent = 0
        super().__init__(name, link_dir)

    # ------------------------------------------------------------------ faults
    def inject_garbage(self, data: bytes) -> None:
        with self._faults:
            self._garbage += bytes(data)

    def corrupt_next(self, frames: int = 1) -> None:
        """Flip one payload bit in each of the next frames after the CRC was computed."""
        with self._faults:
            self._corrupt += frames

    def drop_next(self, frames: int = 1) -> None:
        """Skip sending the next frames (their sequence numbers are used up: a gap)."""
        with self._faults:
            self._drop += frames

    # ------------------------------------------------------------------ firmware
    def on_plug(self) -> None:
        self.parser = mp.FrameParser()
        self._seq = 0
        self._boot = self._clock()
        self._next_emit = self._boot
        self.last_command: Optional[mp.MotorCommand] = None
        self._cmd_t: Optional[float] = None

    def on_bytes(self, data: bytes) -> None:
        now = self._clock()
        for m in self.parser.feed(data):
            if isinstance(m, mp.MotorCommand):
                with self._lock:
                    self.last_command, self._cmd_t = m, now
                self.commands.append((now, m))
                if self.on_command is not None:
                    self.on_command(m, now)

    def watchdog_ok(self, now: Optional[float] = None) -> bool:
        now = self._clock() if now is None else now
        return self._cmd_t is not None and 0.0 <= now - self._cmd_t <= self.watchdog_timeout

    def applied_voltages(self, now: Optional[float] = None) -> tuple:
        """What the H-bridges drive now: the last command if fresh, enabled and no e-stop."""
        with self._lock:
            c = self.last_command
            ok = self.watchdog_ok(now) and c is not None and c.enable
        if not ok or self.state_source().estop:
            return (0.0, 0.0)
        return (c.v_left, c.v_right)

    def emit(self) -> bool:
        """Sample the inputs and send one SENSORS frame; False if unplugged or dropped."""
        now = self._clock()
        s = self.state_source()
        with self._lock:
            if not self.plugged:
                return False
            c = self.last_command
            wd = self.watchdog_ok(now)
            enabled = wd and c is not None and c.enable and not s.estop
            status = ((mp.STATUS_MOTORS_ENABLED if enabled else 0)
                      | (0 if wd else mp.STATUS_WATCHDOG_TRIPPED)
                      | (mp.STATUS_ESTOP if s.estop else 0))
            pc = self.parser.counters
            rx_err = (pc.crc_errors + pc.length_errors + pc.version_errors + pc.type_errors
                      + pc.range_errors) & 0xFFFF
            frame = mp.encode_sensors(mp.SensorFrame(
                seq=self._seq, mcu_time_us=int((now - self._boot) * 1e6) & 0xFFFFFFFF,
                enc_left=s.enc_left, enc_right=s.enc_right, fsr_left=s.fsr_left,
                fsr_right=s.fsr_right, status=status,
                last_cmd_sample=c.sample if c is not None else 0, rx_errors=rx_err))
            self._seq = (self._seq + 1) & 0xFFFF
        with self._faults:
            if self._drop:
                self._drop -= 1
                return False
            if self._corrupt:
                self._corrupt -= 1
                frame = bytearray(frame)
                frame[mp.HEADER_LEN + 2] ^= 0x10
                frame = bytes(frame)
            garbage, self._garbage = self._garbage, b""
        self.send(garbage + frame)
        self.frames_sent += 1
        return True

    def on_tick(self, now: float) -> None:
        if self.period is not None and self.plugged and self._clock() >= self._next_emit:
            self._next_emit += self.period
            if self._next_emit < self._clock():  # fell behind (a stall): do not burst
                self._next_emit = self._clock() + self.period
            self.emit()
