"""BNO055 emulator: the UART register protocol of data sheet section 4.7 on a pseudo-terminal.

Why this fidelity: the backend must be tested against what the sensor really does: power-on in
CONFIGMODE with zero data registers, UNIT_SEL writable only in CONFIGMODE, the 0xEE status
answers (invalid address, write disabled, wrong start byte, length errors, character timeout),
and data scaled by whatever units the host selected. The attitude comes from a state source
callback (REP 103 body values), so the plant simulator can sit behind the emulated sensor.

Fault injection: garbage bytes before the next answers, BUS_OVER_RUN_ERROR for the next reads,
silence (no answer), a sensor reset (back to CONFIGMODE), unplug/replug (a power cycle), the
register map left on page 1 (``select_page``: another host, a calibration tool; on page 1 only
PAGE_ID is writable here, and the page-0 registers read 0).

Emulator choices where the data sheet is silent (docs/protocol.md): a write to a config-only
register outside CONFIGMODE answers WRITE_FAIL; a partial command idle for 30 ms answers
RECEIVE_CHARACTER_TIMEOUT; bytes before a start byte answer one WRONG_START_BYTE.
"""
from __future__ import annotations

import dataclasses
import threading
import time
from typing import Callable, Optional

from twip_drivers.emulators.pty_device import PtyDevice
from twip_drivers.serial import bno055_protocol as bp


@dataclasses.dataclass(frozen=True)
class BodyState:
    """What the emulated IMU measures, REP 103 body axes (base_link)."""

    pitch: float = 0.0  # rad
    yaw: float = 0.0  # rad
    rates: tuple = (0.0, 0.0, 0.0)  # rad/s about base_link x, y, z


CONFIG_ONLY = frozenset({bp.UNIT_SEL, bp.AXIS_MAP_CONFIG, bp.AXIS_MAP_SIGN, 0x40,
                         *range(0x55, 0x6B)})  # TEMP_SOURCE, offsets and radii
WRITABLE = CONFIG_ONLY | {bp.PAGE_ID, bp.OPR_MODE, bp.PWR_MODE, bp.SYS_TRIGGER}
CHAR_TIMEOUT_S = 0.03


class Bno055Emulator(PtyDevice):
    def __init__(self, state_source: Callable[[], BodyState] = BodyState,
                 axis_map: bp.AxisMap = bp.AxisMap(), link_dir: Optional[str] = None,
                 name: str = "bno055"):
        self.state_source = state_source
        self.axis_map = axis_map
        self._faults = threading.Lock()
        self._garbage = b""
        self._overrun_reads = 0
        self._silent = 0
        self.reads = 0
        self.writes = 0
        self.statuses_sent: dict = {}
        super().__init__(name, link_dir)

    # ------------------------------------------------------------------ faults
    def inject_garbage(self, data: bytes) -> None:
        """Send these bytes right before the next answer."""
        with self._faults:
            self._garbage += bytes(data)

    def inject_bus_overrun(self, reads: int = 1) -> None:
        """Answer the next ``reads`` read commands with 0xEE BUS_OVER_RUN_ERROR."""
        with self._faults:
            self._overrun_reads += reads

    def inject_silence(self, commands: int = 1) -> None:
        """Ignore the next ``commands`` commands (the host times out)."""
        with self._faults:
            self._silent += commands

    def select_page(self, page: int) -> None:
        """The register map page another host left selected (PAGE_ID, 0 or 1)."""
        with self._lock:
            self.page = int(page) & 1
            self.regs[bp.PAGE_ID] = self.page

    def reset_sensor(self) -> None:
        """Power-on reset (brown-out, SYS_TRIGGER RST_SYS): back to CONFIGMODE."""
        with self._lock:
            self._power_on()

    # ------------------------------------------------------------------ device
    def on_plug(self) -> None:
        self._power_on()

    def _power_on(self) -> None:
        regs = bytearray(bp.REGISTER_COUNT)
        regs[bp.CHIP_ID] = bp.CHIP_ID_VALUE
        regs[0x01], regs[0x02], regs[0x03] = 0xFB, 0x32, 0x0F  # ACC, MAG, GYR ids
        regs[0x04], regs[0x05] = 0x11, 0x03  # SW revision
        regs[bp.UNIT_SEL] = 0x80  # the register map's reset value (Table 4-2)
        regs[bp.OPR_MODE] = bp.Mode.CONFIGMODE
        self.regs = regs
        self.page = 0
        self._rx = bytearray()
        self._rx_t = 0.0

    @property
    def mode(self) -> int:
        return self.regs[bp.OPR_MODE] & 0x0F

    def _answer(self, data: bytes) -> None:
        with self._faults:
            garbage, self._garbage = self._garbage, b""
        self.send(garbage + data)

    def _status(self, st: bp.Status) -> None:
        self.statuses_sent[st.name] = self.statuses_sent.get(st.name, 0) + 1
        self._answer(bytes([bp.RESP_STATUS, st]))

    def _fill_data(self) -> None:
        """Data registers from the state source, in the units UNIT_SEL selects (section 3.6)."""
        r = self.regs
        if self.mode == bp.Mode.CONFIGMODE:  # section 3.3.1: output data reset to zero
            r[0x08:0x34] = bytes(0x34 - 0x08)
            r[bp.SYS_STATUS] = 0x00  # idle
            return
        r[bp.SYS_STATUS] = bp.SYS_STATUS_FUSION
        s = self.state_source()
        unit = r[bp.UNIT_SEL]
        ke, kg = bp.euler_lsb_per_rad(unit), bp.gyro_lsb_per_rad_s(unit)
        heading, roll, pitch = self.axis_map.euler(s.pitch, s.yaw)
        gyro = self.axis_map.sensor_rates(s.rates)

        def q(x, k):
            return max(-32768, min(32767, int(round(x * k))))

        raw = bp.RawSample(tuple(q(g, kg) for g in gyro), q(heading, ke), q(roll, ke),
                           q(pitch, ke))
        r[bp.SAMPLE_REG:bp.SAMPLE_REG + bp.MOTION.size] = raw.encode_motion()

    def on_tick(self, now: float) -> None:
        if self._rx and now - self._rx_t > CHAR_TIMEOUT_S:
            self._rx.clear()
            self._status(bp.Status.RECEIVE_CHARACTER_TIMEOUT)

    def on_bytes(self, data: bytes) -> None:
        self._rx += data
        self._rx_t = time.monotonic()
        rx = self._rx
        while rx:
            if rx[0] != bp.START:
                i = rx.find(bytes([bp.START]))
                del rx[:len(rx) if i < 0 else i]
                self._status(bp.Status.WRONG_START_BYTE)
                continue
            if len(rx) < 4:
                return
            cmd, reg, length = rx[1], rx[2], rx[3]
            if cmd not in (bp.CMD_WRITE, bp.CMD_READ):
                del rx[:1]
                self._status(bp.Status.WRONG_START_BYTE)
                continue
            if cmd == bp.CMD_WRITE and length and len(rx) < 4 + length:
                return
            payload = bytes(rx[4:4 + length]) if cmd == bp.CMD_WRITE else b""
            del rx[:4 + len(payload)]
            with self._faults:
                silent = self._silent > 0
                if silent:
                    self._silent -= 1
            if silent:
                continue
            if cmd == bp.CMD_READ:
                self._read(reg, length)
            else:
                self._write(reg, payload)

    def _read(self, reg: int, length: int) -> None:
        self.reads += 1
        with self._faults:
            overrun = self._overrun_reads > 0
            if overrun:
                self._overrun_reads -= 1
        if overrun:
            return self._status(bp.Status.BUS_OVER_RUN_ERROR)
        if length == 0:
            return self._status(bp.Status.MIN_LENGTH_ERROR)
        if length > bp.MAX_LENGTH:
            return self._status(bp.Status.MAX_LENGTH_ERROR)
        if reg + length > bp.REGISTER_COUNT:
            return self._status(bp.Status.REGMAP_INVALID_ADDRESS)
        if self.page:  # page 1's registers are not modelled: 0, but PAGE_ID itself
            data = bytes(self.page if a == bp.PAGE_ID else 0 for a in range(reg, reg + length))
            return self._answer(bytes([bp.RESP_READ, length]) + data)
        self._fill_data()
        self._answer(bytes([bp.RESP_READ, length]) + bytes(self.regs[reg:reg + length]))

    def _write(self, reg: int, data: bytes) -> None:
        self.writes += 1
        if not data:
            return self._status(bp.Status.MIN_LENGTH_ERROR)
        if len(data) > bp.MAX_LENGTH:
            return self._status(bp.Status.MAX_LENGTH_ERROR)
        if reg + len(data) > bp.REGISTER_COUNT:
            return self._status(bp.Status.REGMAP_INVALID_ADDRESS)
        addrs = range(reg, reg + len(data))
        if self.page and any(a != bp.PAGE_ID for a in addrs):
            return self._status(bp.Status.REGMAP_WRITE_DISABLED)
        if any(a not in WRITABLE for a in addrs):
            return self._status(bp.Status.REGMAP_WRITE_DISABLED)
        if self.mode != bp.Mode.CONFIGMODE and any(a in CONFIG_ONLY for a in addrs):
            return self._status(bp.Status.WRITE_FAIL)
        for a, v in zip(addrs, data):
            if a == bp.SYS_TRIGGER and v & 0x20:  # RST_SYS
                self._power_on()
                return self._status(bp.Status.WRITE_SUCCESS)
            self.regs[a] = v
            if a == bp.PAGE_ID:
                self.page = v & 1
        self._status(bp.Status.WRITE_SUCCESS)


def state_from_fn(fn: Callable[[], tuple]) -> Callable[[], BodyState]:
    """Adapter: a callback returning (pitch, yaw, pitch_rate, yaw_rate) -> BodyState."""
    def source() -> BodyState:
        pitch, yaw, q, r = fn()
        return BodyState(pitch, yaw, (0.0, q, r))
    return source


def body_state_from_device(orientation, angular_velocity) -> BodyState:
    """Adapter: the plant simulator's /device/imu reading (quaternion x, y, z, w of pitch and
    yaw; gyro in base_link axes) -> BodyState, so the plant can sit behind the emulator."""
    from twip_msgs_py.convert import quat_to_pitch_yaw  # the contract's own convention
    pitch, yaw = quat_to_pitch_yaw(orientation)
    return BodyState(pitch, yaw, tuple(float(w) for w in angular_velocity))
