"""BNO055 IMU backend over its UART interface: configure NDOF fusion, then one burst read of
gyro rates and Euler angles per control period; reconfigure after a reconnect or a reset.

Why every step is bounded: the IMU driver runs in the control path; a transaction waits at most
``response_timeout`` per attempt and ``retries`` attempts, so a dead sensor costs one bounded
read per period (the supervisor's stale-IMU rule takes over), never a hung node.
"""
from __future__ import annotations

import dataclasses
import math
import time
from typing import Callable, Optional

from twip_drivers.serial import bno055_protocol as bp
from twip_drivers.serial.interface import ImuReading
from twip_drivers.serial.link import LinkDown, SerialLink


class Bno055Error(IOError):
    """The sensor answered with a failure status (or not at all), after the retries."""

    def __init__(self, message: str, status: Optional[bp.Status] = None, timeout: bool = False):
        super().__init__(message)
        self.status = status
        self.timeout = timeout  # no answer at all (the sensor may be gone)


@dataclasses.dataclass
class Bno055Counters:
    samples: int = 0
    configures: int = 0  # completed configurations (the first one and after resets/replugs)
    configure_attempts: int = 0  # started ones (a failure waits configure_retry_interval)
    retries: int = 0  # transactions repeated after a transient status or a timeout
    bus_over_run: int = 0  # BUS_OVER_RUN_ERROR answers (sensor busy)
    error_status: int = 0  # other failure statuses
    timeouts: int = 0  # attempts that got no valid answer in time
    implausible: int = 0  # samples outside the documented ranges (dropped)
    mode_lost: int = 0  # a sample showed the sensor out of the fusion mode (it had reset)
    system_errors: int = 0  # SYS_STATUS reported a system error
    garbage_bytes: int = 0

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


class Bno055Client:
    """Register transactions with retries; raises LinkDown (port) or Bno055Error (sensor)."""

    def __init__(self, link: SerialLink, response_timeout: float = 0.01, retries: int = 2,
                 clock: Callable[[], float] = time.monotonic,
                 counters: Optional[Bno055Counters] = None):
        self.link = link
        self.response_timeout = response_timeout
        self.retries = retries
        self._clock = clock
        self._parser = bp.ResponseParser()
        self.counters = counters or Bno055Counters()

    def _once(self, cmd: bytes, read_len: Optional[int], end: float):
        self.link.flush_input()  # a late answer to an earlier command must not match this one
        self._parser.expect(read_len)
        self.link.write(cmd)
        deadline = min(self._clock() + self.response_timeout, end)
        try:
            while True:
                resp = self._parser.feed(self.link.read_available())
                if resp is not None:
                    return resp
                if self._clock() >= deadline:
                    return None
        finally:
            self.counters.garbage_bytes = self._parser.garbage_bytes

    def _transact(self, cmd: bytes, read_len: Optional[int], what: str,
                  budget: Optional[float] = None):
        last = "no answer"
        status = None
        end = math.inf if budget is None else self._clock() + budget
        for attempt in range(self.retries + 1):
            if attempt:
                if self._clock() >= end:
                    last += f" (read budget {budget * 1e3:.0f} ms spent)"
                    break
                self.counters.retries += 1
            resp = self._once(cmd, read_len, end)
            if resp is None:
                self.counters.timeouts += 1
                last, status = f"no answer within {self.response_timeout * 1e3:.0f} ms", None
                continue
            if isinstance(resp, bp.ReadResponse):
                return resp.data
            status = resp.status
            if status is bp.Status.WRITE_SUCCESS:
                return b""
            if status is bp.Status.BUS_OVER_RUN_ERROR:
                self.counters.bus_over_run += 1
            else:
                self.counters.error_status += 1
            last = status.name
            if status not in bp.RETRYABLE:
                break
        raise Bno055Error(f"BNO055 {what}: {last}", status, timeout=status is None)

    def read(self, reg: int, length: int, budget: Optional[float] = None) -> bytes:
        """``budget``: total time for all attempts (s); None: only the per-attempt timeout."""
        return self._transact(bp.encode_read(reg, length), length,
                              f"read 0x{reg:02X}+{length}", budget)

    def write(self, reg: int, data: bytes) -> None:
        self._transact(bp.encode_write(reg, data), None, f"write 0x{reg:02X}")


class Bno055Backend:
    """``read() -> ImuReading | None`` per control period; see module docstring."""

    def __init__(self, link: SerialLink, axis_map: bp.AxisMap = bp.AxisMap(),
                 response_timeout: float = 0.01, retries: int = 2, mode: bp.Mode = bp.Mode.NDOF,
                 max_timeouts: int = 3, configure_retry_interval: float = 0.5,
                 read_budget: Optional[float] = 0.015,
                 clock: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep):
        if mode not in (bp.Mode.NDOF, bp.Mode.IMU, bp.Mode.NDOF_FMC_OFF):
            raise ValueError(f"mode={mode!r}: a fusion mode is needed for Euler angles")
        if max_timeouts < 1:
            raise ValueError(f"max_timeouts={max_timeouts!r} must be >= 1")
        if read_budget is not None and not read_budget > 0:
            raise ValueError(f"read_budget={read_budget!r} must be > 0 (or None)")
        self.read_budget = read_budget  # a sample read never blocks the period longer
        self.link = link
        self.axis_map = axis_map
        self.mode = bp.Mode(mode)
        self.max_timeouts = max_timeouts
        self.counters_ = Bno055Counters()
        self.client = Bno055Client(link, response_timeout, retries, clock, self.counters_)
        self._clock = clock
        self._sleep = sleep
        self._configured = False
        self._timeouts_in_row = 0
        self.configure_retry_interval = configure_retry_interval
        self._configure_after = -float("inf")
        self.last_error = ""
        self.calib_stat = 0

    @property
    def configured(self) -> bool:
        return self._configured

    def configure(self) -> None:
        """Page 0, CONFIG mode, check the chip, units, then the fusion mode (section 3.3).
        PAGE_ID first: it is on both pages, and with page 1 left selected the OPR_MODE write
        was refused (REGMAP_WRITE_DISABLED) on every attempt, for good."""
        c = self.client
        c.write(bp.PAGE_ID, b"\x00")
        c.write(bp.OPR_MODE, bytes([bp.Mode.CONFIGMODE]))
        self._sleep(bp.TO_CONFIG_S)
        chip = c.read(bp.CHIP_ID, 1)[0]
        if chip != bp.CHIP_ID_VALUE:
            raise Bno055Error(f"CHIP_ID 0x{chip:02X} is not a BNO055 (0x{bp.CHIP_ID_VALUE:02X})")
        c.write(bp.UNIT_SEL, bytes([bp.UNIT_SEL_VALUE]))
        unit = c.read(bp.UNIT_SEL, 1)[0]
        if unit & bp.UNIT_SEL_MASK != bp.UNIT_SEL_VALUE:
            raise Bno055Error(f"UNIT_SEL reads 0x{unit:02X} after writing "
                              f"0x{bp.UNIT_SEL_VALUE:02X}")
        c.write(bp.OPR_MODE, bytes([self.mode]))
        self._sleep(bp.FROM_CONFIG_S)
        mode = c.read(bp.OPR_MODE, 1)[0] & 0x0F
        if mode != self.mode:
            raise Bno055Error(f"OPR_MODE reads 0x{mode:02X} after writing 0x{self.mode:02X}")
        self._configured = True
        self.counters_.configures += 1

    def read(self) -> Optional[ImuReading]:
        if not self.link.ensure_open():
            self._configured = False
            return None
        try:
            if not self._configured:
                if self._clock() < self._configure_after:
                    return None  # a failed configuration blocks ~30 ms: not every period
                self._configure_after = self._clock() + self.configure_retry_interval
                self.counters_.configure_attempts += 1
                self.configure()
                self._configure_after = -float("inf")
            data = self.client.read(bp.SAMPLE_REG, bp.SAMPLE_LEN, self.read_budget)
        except LinkDown as e:
            self._configured = False
            self.last_error = str(e)
            return None
        except Bno055Error as e:
            self.last_error = str(e)
            # no reconfiguration for a transient error: configuring takes ~30 ms (mode switch
            # times), longer than a control period; a real reset shows in the next sample.
            if e.timeout:
                self._timeouts_in_row += 1
                if self._timeouts_in_row >= self.max_timeouts:
                    self.link.drop(f"no answer {self._timeouts_in_row} periods in a row")
                    self._timeouts_in_row = 0
            return None
        self._timeouts_in_row = 0
        raw = bp.RawSample.decode(data)
        if (raw.opr_mode & 0x0F != self.mode
                or raw.unit_sel & bp.UNIT_SEL_MASK != bp.UNIT_SEL_VALUE):
            self.counters_.mode_lost += 1
            self._configured = False  # it reset: reconfigure next period, never use the zeros
            self.last_error = (f"sensor reset: OPR_MODE 0x{raw.opr_mode:02X}, UNIT_SEL "
                               f"0x{raw.unit_sel:02X}")
            return None
        if raw.sys_status == bp.SYS_STATUS_ERROR:
            self.counters_.system_errors += 1
            self.last_error = f"SYS_STATUS system error, SYS_ERR 0x{raw.sys_err:02X}"
            return None
        why = raw.plausible(bp.UNIT_SEL_VALUE)
        if why is not None:
            self.counters_.implausible += 1
            self.last_error = f"implausible sample dropped: {why}"
            return None
        e = bp.euler_lsb_per_rad(bp.UNIT_SEL_VALUE)
        g = bp.gyro_lsb_per_rad_s(bp.UNIT_SEL_VALUE)
        psi, phi = self.axis_map.pitch_yaw(raw.heading / e, raw.roll / e, raw.pitch / e)
        rates = self.axis_map.body_rates(tuple(x / g for x in raw.gyro))
        self.counters_.samples += 1
        self.calib_stat = raw.calib_stat  # sys/gyr/acc/mag calibration, 2 bits each (0x35)
        return ImuReading(self._clock(), psi, phi, rates,
                          (*raw.gyro, raw.heading, raw.roll, raw.pitch))

    def counters(self) -> dict:
        return {**self.link.counters.as_dict(), **self.counters_.as_dict(),
                "configured": int(self._configured), "calib_stat": self.calib_stat}

    def close(self) -> None:
        self.link.close()
        self._configured = False
