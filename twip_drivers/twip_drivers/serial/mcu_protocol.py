"""Framed binary protocol between the host and the motor/IO microcontroller (Arduino Due).

Why framed and checked: the link carries motor voltages to a robot a person leans on. Every frame
has sync bytes (to find frame boundaries after garbage), a version (host and firmware must agree),
a type, a length (so a parser can skip unknown types), a sequence number (lost frames are
counted, not guessed) and a CRC-16 (a corrupted voltage is never applied). Byte layouts are in
docs/protocol.md; this module is the single source of truth for them (pure, no I/O).

Frame (all multi-byte fields little-endian, like the Due's Cortex-M3)::

    0  2  sync     0xA5 0x5A
    2  1  version  PROTOCOL_VERSION
    3  1  type     MSG_SENSORS | MSG_MOTOR_CMD
    4  1  length   payload bytes N (<= MAX_PAYLOAD)
    5  2  seq      uint16, +1 per frame of this type and direction, wraps
    7  N  payload
    7+N 2 crc      CRC-16/CCITT-FALSE over bytes 2 .. 7+N-1 (version .. payload)
"""
from __future__ import annotations

import dataclasses
import math
import numbers
import struct
from typing import Optional, Union

from twip_drivers.serial.crc16 import crc16

SYNC = b"\xA5\x5A"
PROTOCOL_VERSION = 1
MAX_PAYLOAD = 64
HEADER = struct.Struct("<2sBBBH")  # sync, version, type, length, seq
HEADER_LEN = HEADER.size  # 7
CRC_LEN = 2

MSG_SENSORS = 0x01  # MCU -> host, every control period
MSG_MOTOR_CMD = 0x02  # host -> MCU, every control period

# SENSORS payload: mcu_time_us, enc_left, enc_right, fsr_left, fsr_right, status,
# last_cmd_sample, rx_errors
SENSORS_PAYLOAD = struct.Struct("<IiiHHBIH")
# MOTOR_CMD payload: sample, v_left_mV, v_right_mV, flags
MOTOR_CMD_PAYLOAD = struct.Struct("<IhhB")

# SENSORS.status bits
STATUS_MOTORS_ENABLED = 0x01  # the H-bridges are driven
STATUS_WATCHDOG_TRIPPED = 0x02  # no valid MOTOR_CMD within the firmware watchdog: outputs zeroed
STATUS_ESTOP = 0x04  # the hardware e-stop input is asserted
# MOTOR_CMD.flags bits
FLAG_ENABLE = 0x01  # drive the motors; clear = outputs zero (coast)
FLAGS_KNOWN = FLAG_ENABLE  # the other bits are reserved: a frame with one set is dropped

MILLIVOLT = 1e-3
VOLTAGE_LIMIT = 32.767  # int16 millivolts; the real limit is the mixer's saturation
FSR_MAX = 4095  # the Due's ADC is 12 bit
ENC_LIMIT = (1 << 31) - 1  # |encoder count| a SENSORS frame's int32 fields carry


@dataclasses.dataclass(frozen=True)
class SensorFrame:
    """One sample of the MCU's inputs (MSG_SENSORS)."""

    seq: int
    mcu_time_us: int  # MCU clock (micros(), wraps at 2^32) when the sample was taken
    enc_left: int  # absolute encoder counts
    enc_right: int
    fsr_left: int  # ADC counts 0..4095
    fsr_right: int
    status: int  # STATUS_* bits
    last_cmd_sample: int  # ``sample`` of the last MOTOR_CMD the MCU applied (round-trip check)
    rx_errors: int  # MCU's count of bad frames it received (wraps at 2^16)


@dataclasses.dataclass(frozen=True)
class MotorCommand:
    """Motor terminal voltages for one control sample (MSG_MOTOR_CMD)."""

    seq: int
    sample: int  # the control sample k the voltages answer (uint32)
    v_left: float  # V, resolution 1 mV
    v_right: float
    enable: bool = True


Message = Union[SensorFrame, MotorCommand]


def _u(name: str, value, bits: int) -> int:
    if not isinstance(value, int) or isinstance(value, bool) or not 0 <= value < (1 << bits):
        raise ValueError(f"{name}={value!r} is not an unsigned {bits}-bit integer")
    return value


def _i(name: str, value, bits: int) -> int:
    lim = 1 << (bits - 1)
    if not isinstance(value, int) or isinstance(value, bool) or not -lim <= value < lim:
        raise ValueError(f"{name}={value!r} is not a signed {bits}-bit integer")
    return value


def volts_to_mv(name: str, volts: float) -> int:
    """Volts -> int16 millivolts; a non-finite or out-of-range voltage, or one that is not a
    number (a string, a bool), is refused, not clipped or converted."""
    if isinstance(volts, bool) or not isinstance(volts, numbers.Real):
        raise ValueError(f"{name}={volts!r}: not a number of volts")
    try:
        v = float(volts)
    except OverflowError:  # an integer beyond any float: refused below like an infinite one
        v = math.inf
    if not math.isfinite(v) or abs(v) > VOLTAGE_LIMIT:
        raise ValueError(f"{name}={volts!r} V is not finite within +-{VOLTAGE_LIMIT} V")
    return int(round(v / MILLIVOLT))


def encode_frame(msg_type: int, seq: int, payload: bytes) -> bytes:
    """A complete frame (sync .. crc) of ``payload``."""
    _u("msg_type", msg_type, 8)
    _u("seq", seq, 16)
    if len(payload) > MAX_PAYLOAD:
        raise ValueError(f"payload of {len(payload)} bytes exceeds MAX_PAYLOAD={MAX_PAYLOAD}")
    head = HEADER.pack(SYNC, PROTOCOL_VERSION, msg_type, len(payload), seq)
    body = head[2:] + bytes(payload)
    return head + bytes(payload) + struct.pack("<H", crc16(body))


def encode_sensors(f: SensorFrame) -> bytes:
    payload = SENSORS_PAYLOAD.pack(
        _u("mcu_time_us", f.mcu_time_us, 32), _i("enc_left", f.enc_left, 32),
        _i("enc_right", f.enc_right, 32), _u("fsr_left", f.fsr_left, 16),
        _u("fsr_right", f.fsr_right, 16), _u("status", f.status, 8),
        _u("last_cmd_sample", f.last_cmd_sample, 32), _u("rx_errors", f.rx_errors, 16))
    return encode_frame(MSG_SENSORS, f.seq, payload)


def encode_motor_cmd(c: MotorCommand) -> bytes:
    if not isinstance(c.enable, bool):  # "false" is truthy: it would enable the motors
        raise ValueError(f"enable={c.enable!r}: expected True or False")
    payload = MOTOR_CMD_PAYLOAD.pack(
        _u("sample", c.sample, 32), volts_to_mv("v_left", c.v_left),
        volts_to_mv("v_right", c.v_right), FLAG_ENABLE if c.enable else 0)
    return encode_frame(MSG_MOTOR_CMD, c.seq, payload)


def _decode(msg_type: int, seq: int, payload: bytes) -> Optional[Message]:
    if msg_type == MSG_SENSORS and len(payload) == SENSORS_PAYLOAD.size:
        return SensorFrame(seq, *SENSORS_PAYLOAD.unpack(payload))
    if msg_type == MSG_MOTOR_CMD and len(payload) == MOTOR_CMD_PAYLOAD.size:
        sample, vl, vr, flags = MOTOR_CMD_PAYLOAD.unpack(payload)
        return MotorCommand(seq, sample, vl * MILLIVOLT, vr * MILLIVOLT, bool(flags & FLAG_ENABLE))
    return None


_KNOWN = {MSG_SENSORS: SENSORS_PAYLOAD.size, MSG_MOTOR_CMD: MOTOR_CMD_PAYLOAD.size}


@dataclasses.dataclass
class ParserCounters:
    """What the link lost and why (reported on /diagnostics)."""

    frames_ok: int = 0
    crc_errors: int = 0  # a frame whose CRC did not match: dropped
    length_errors: int = 0  # length field beyond MAX_PAYLOAD, or wrong for the message type
    version_errors: int = 0  # intact frame of another protocol version
    type_errors: int = 0  # intact frame of an unknown type
    seq_gaps: int = 0  # times the sequence number did not advance by one
    frames_lost: int = 0  # frames missing according to the sequence numbers
    stale_frames: int = 0  # a repeat or a frame up to REORDER_WINDOW behind the last: dropped
    range_errors: int = 0  # intact frame with a field outside its documented range: dropped
    garbage_bytes: int = 0  # bytes skipped while looking for a sync

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


REORDER_WINDOW = 16  # a frame this many or fewer behind the last one is stale, not a restart
STATUS_KNOWN = STATUS_MOTORS_ENABLED | STATUS_WATCHDOG_TRIPPED | STATUS_ESTOP


def _out_of_range(msg, payload: bytes) -> Optional[str]:
    """What is outside the documented range of an intact frame (docs/protocol.md), else None.
    ``payload`` is the frame's payload, for the fields the decoded message does not keep."""
    if isinstance(msg, SensorFrame):  # encoder counts: any int32 (cores/encoder.py checks)
        for name in ("fsr_left", "fsr_right"):
            if getattr(msg, name) > FSR_MAX:
                return f"{name}={getattr(msg, name)} > {FSR_MAX}"
        if msg.status & ~STATUS_KNOWN:
            return f"status=0x{msg.status:02x}: reserved bits set"
    elif isinstance(msg, MotorCommand):
        for name in ("v_left", "v_right"):
            if abs(getattr(msg, name)) > VOLTAGE_LIMIT + 1e-9:
                return f"{name}={getattr(msg, name):g} V beyond +-{VOLTAGE_LIMIT} V"
        flags = payload[MOTOR_CMD_PAYLOAD.size - 1]
        if flags & ~FLAGS_KNOWN:  # a newer host's meaning this firmware would not honour
            return f"flags=0x{flags:02x}: reserved bits set"
    return None


class FrameParser:
    """Streaming parser: feed it any chunks of bytes, get back the intact messages.

    Survives garbage (scans for the sync), truncated frames and corrupted bytes (a failed CRC
    or an impossible length drops one byte and rescans, so a good frame hidden behind a false
    sync is still found; a length that is wrong for a known type of this version is refused
    before waiting for that many bytes, so it costs one frame, not the next one too). Sequence
    numbers are checked per message type: a repeat, or a frame up to REORDER_WINDOW behind the
    last one, is stale and dropped (the newest frame is the one with the newest number, not
    the last to arrive); further behind is taken as the peer's restart. An intact frame with a
    field outside its documented range is dropped (``range_errors``), never passed on.
    """

    def __init__(self):
        self._buf = bytearray()
        self._last_seq: dict[int, int] = {}
        self.counters = ParserCounters()

    def reset_sequence(self) -> None:
        """Forget the sequence numbers (after a reconnect the peer may have restarted)."""
        self._last_seq.clear()
        self._buf.clear()

    def feed(self, data: bytes) -> list:
        self._buf += data
        out = []
        c = self.counters
        buf = self._buf
        while True:
            i = buf.find(SYNC)
            if i < 0:
                keep = 1 if buf[-1:] == SYNC[:1] else 0
                c.garbage_bytes += len(buf) - keep
                del buf[:len(buf) - keep]
                break
            if i:
                c.garbage_bytes += i
                del buf[:i]
            if len(buf) < HEADER_LEN:
                break
            _, version, msg_type, length, seq = HEADER.unpack_from(buf)
            if length > MAX_PAYLOAD or (version == PROTOCOL_VERSION and msg_type in _KNOWN
                                        and length != _KNOWN[msg_type]):
                c.length_errors += 1
                c.garbage_bytes += 1
                del buf[:1]
                continue
            total = HEADER_LEN + length + CRC_LEN
            if len(buf) < total:
                break
            (crc_rx,) = struct.unpack_from("<H", buf, HEADER_LEN + length)
            if crc16(bytes(buf[2:HEADER_LEN + length])) != crc_rx:
                c.crc_errors += 1
                c.garbage_bytes += 1
                del buf[:1]
                continue
            payload = bytes(buf[HEADER_LEN:HEADER_LEN + length])
            del buf[:total]
            if version != PROTOCOL_VERSION:
                c.version_errors += 1
                continue
            if msg_type not in _KNOWN:
                c.type_errors += 1
                continue
            msg = _decode(msg_type, seq, payload)
            if msg is None:
                c.length_errors += 1
                continue
            if _out_of_range(msg, payload) is not None:
                c.range_errors += 1
                continue
            last = self._last_seq.get(msg_type)
            if last is not None and seq != (last + 1) & 0xFFFF:
                behind = (last - seq) & 0xFFFF
                if behind <= REORDER_WINDOW:  # a repeat or a late frame: not the newest
                    c.stale_frames += 1
                    continue
                c.seq_gaps += 1
                ahead = (seq - last - 1) & 0xFFFF
                if ahead < 0x8000:
                    c.frames_lost += ahead
            self._last_seq[msg_type] = seq
            c.frames_ok += 1
            out.append(msg)
        return out
