"""MCU link protocol: CRC, byte layout, and a streaming parser that survives a bad line."""
import random
import struct

import pytest

from twip_drivers.serial import mcu_protocol as mp
from twip_drivers.serial.crc16 import CHECK_VALUE, crc16, crc16_bitwise


def sensors(seq, **kw):
    base = dict(mcu_time_us=123456, enc_left=-40000, enc_right=70000, fsr_left=100,
                fsr_right=4095, status=mp.STATUS_MOTORS_ENABLED, last_cmd_sample=41,
                rx_errors=0)
    base.update(kw)
    return mp.SensorFrame(seq=seq, **base)


def test_crc_check_value_library_and_reference():
    assert crc16(b"123456789") == CHECK_VALUE == 0x29B1
    assert crc16_bitwise(b"123456789") == 0x29B1
    rng = random.Random(1)
    for _ in range(200):
        data = bytes(rng.randrange(256) for _ in range(rng.randrange(0, 80)))
        assert crc16(data) == crc16_bitwise(data)


def test_motor_cmd_byte_layout_is_the_documented_one():
    frame = mp.encode_motor_cmd(mp.MotorCommand(seq=0x0102, sample=7, v_left=1.5, v_right=-2.25))
    assert frame[:2] == b"\xA5\x5A"
    assert frame[2] == mp.PROTOCOL_VERSION and frame[3] == mp.MSG_MOTOR_CMD
    assert frame[4] == 9 and len(frame) == 7 + 9 + 2
    assert frame[5:7] == b"\x02\x01"  # seq little-endian
    assert struct.unpack("<IhhB", frame[7:16]) == (7, 1500, -2250, mp.FLAG_ENABLE)
    assert struct.unpack("<H", frame[16:])[0] == crc16(frame[2:16])


def test_round_trip_both_message_types():
    p = mp.FrameParser()
    s = sensors(5)
    c = mp.MotorCommand(seq=9, sample=2**32 - 1, v_left=-32.767, v_right=0.001, enable=False)
    out = p.feed(mp.encode_sensors(s) + mp.encode_motor_cmd(c))
    assert out == [s, c]
    assert p.counters.frames_ok == 2 and p.counters.crc_errors == 0


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), 33.0, -40.0])
def test_bad_voltage_is_refused_naming_the_value(bad):
    with pytest.raises(ValueError, match="v_right"):
        mp.encode_motor_cmd(mp.MotorCommand(seq=0, sample=0, v_left=0.0, v_right=bad))


def test_out_of_range_field_is_refused_naming_it():
    with pytest.raises(ValueError, match="fsr_left"):
        mp.encode_sensors(sensors(0, fsr_left=70000))


def test_garbage_between_frames_is_skipped_and_counted():
    p = mp.FrameParser()
    garbage = b"\x00\xA5\x13\x5A\xA5\xFF" * 3
    stream = garbage + mp.encode_sensors(sensors(0)) + garbage + mp.encode_sensors(sensors(1))
    out = p.feed(stream)
    assert [m.seq for m in out] == [0, 1]
    assert p.counters.garbage_bytes > 0 and p.counters.seq_gaps == 0


def test_byte_by_byte_feeding_gives_the_same_frames():
    frames = b"".join(mp.encode_sensors(sensors(i)) for i in range(5))
    p = mp.FrameParser()
    out = []
    for b in frames:
        out += p.feed(bytes([b]))
    assert [m.seq for m in out] == list(range(5))


def test_corrupted_frame_fails_crc_is_counted_and_next_frame_survives():
    good0, bad, good2 = (mp.encode_sensors(sensors(i)) for i in range(3))
    bad = bytearray(bad)
    bad[12] ^= 0x40  # one flipped bit inside the encoder count
    p = mp.FrameParser()
    out = p.feed(good0 + bytes(bad) + good2)
    assert [m.seq for m in out] == [0, 2]
    assert p.counters.crc_errors == 1
    assert p.counters.seq_gaps == 1 and p.counters.frames_lost == 1


def test_truncated_frame_does_not_swallow_the_next_one():
    f0, f1, f2 = (mp.encode_sensors(sensors(i)) for i in range(3))
    p = mp.FrameParser()
    out = p.feed(f0 + f1[:10] + f2)
    assert [m.seq for m in out] == [0, 2]
    assert p.counters.crc_errors >= 1


def test_impossible_length_is_a_length_error():
    fake = b"\xA5\x5A\x01\x01\xFF\x00\x00"  # length 255 > MAX_PAYLOAD
    p = mp.FrameParser()
    out = p.feed(fake + mp.encode_sensors(sensors(0)))
    assert [m.seq for m in out] == [0]
    assert p.counters.length_errors == 1


def test_wrong_payload_size_for_type_is_a_length_error():
    p = mp.FrameParser()
    assert p.feed(mp.encode_frame(mp.MSG_SENSORS, 0, b"\x00" * 5)) == []
    assert p.counters.length_errors == 1


def test_other_version_and_unknown_type_are_counted_not_decoded():
    body = bytearray(mp.encode_sensors(sensors(0)))
    body[2] = 2  # version 2
    body[-2:] = struct.pack("<H", crc16(bytes(body[2:-2])))
    p = mp.FrameParser()
    assert p.feed(bytes(body)) == []
    assert p.counters.version_errors == 1
    assert p.feed(mp.encode_frame(0x55, 0, b"")) == []
    assert p.counters.type_errors == 1


def test_sequence_gap_counts_lost_frames_and_wraps():
    p = mp.FrameParser()
    p.feed(mp.encode_sensors(sensors(0xFFFE)) + mp.encode_sensors(sensors(0xFFFF)))
    p.feed(mp.encode_sensors(sensors(0)))  # wrap is no gap
    assert p.counters.seq_gaps == 0
    p.feed(mp.encode_sensors(sensors(4)))
    assert p.counters.seq_gaps == 1 and p.counters.frames_lost == 3
    p.reset_sequence()
    p.feed(mp.encode_sensors(sensors(100)))
    assert p.counters.seq_gaps == 1


def test_random_noise_never_yields_a_frame_and_never_raises():
    rng = random.Random(7)
    p = mp.FrameParser()
    noise = bytes(rng.randrange(256) for _ in range(20000))
    assert p.feed(noise) == []
    out = p.feed(mp.encode_sensors(sensors(3)))
    assert [m.seq for m in out] == [3]


def _frame_with(seq, **fields):
    """A SENSORS frame with any field values (the encoder refuses out-of-range ones): packed by
    hand with a valid CRC, as a misbehaving MCU would send it."""
    f = sensors(seq, **fields)
    payload = mp.SENSORS_PAYLOAD.pack(f.mcu_time_us, f.enc_left, f.enc_right, f.fsr_left,
                                      f.fsr_right, f.status, f.last_cmd_sample, f.rx_errors)
    return mp.encode_frame(mp.MSG_SENSORS, seq, payload)


def test_a_repeated_or_late_frame_is_stale_not_the_newest():
    # the reviewer's case: [12, 11] in one read after 10, 11 gave 11 (an older e-stop bit and
    # older counts, published with a fresh stamp) as "the newest"
    p = mp.FrameParser()
    assert [m.seq for m in p.feed(b"".join(mp.encode_sensors(sensors(i)) for i in (10, 11)))] \
        == [10, 11]
    assert [m.seq for m in p.feed(mp.encode_sensors(sensors(12)) +
                                  mp.encode_sensors(sensors(11)))] == [12]
    assert p.counters.stale_frames == 1 and p.counters.seq_gaps == 0
    out = p.feed(b"".join(mp.encode_sensors(sensors(i)) for i in (13, 15, 14, 16, 16)))
    assert [m.seq for m in out] == [13, 15, 16]  # 14 came late, 16 twice
    assert p.counters.stale_frames == 3 and p.counters.frames_lost == 1
    # further behind than REORDER_WINDOW is the MCU's restart (its numbers start at 0 again)
    assert [m.seq for m in p.feed(mp.encode_sensors(sensors(16 + mp.REORDER_WINDOW)))] == [32]
    assert [m.seq for m in p.feed(mp.encode_sensors(sensors(0)))] == [0]
    assert p.counters.seq_gaps == 3


def test_an_intact_frame_with_a_field_out_of_its_range_is_dropped():
    p = mp.FrameParser()
    bad = (_frame_with(0, fsr_left=65535) + _frame_with(1, fsr_right=4096) +
           _frame_with(2, status=0xF8))  # 75 538 N through the FSR curve; reserved bits
    assert p.feed(bad + mp.encode_sensors(sensors(3))) != []
    assert p.counters.range_errors == 3 and p.counters.crc_errors == 0
    assert [m.seq for m in mp.FrameParser().feed(bad)] == []


def test_a_motor_command_with_reserved_flag_bits_is_dropped():
    # docs/protocol.md: MOTOR_CMD flags bits 1-7 are reserved; a frame with one set means
    # something this firmware does not know, so it is not applied (the watchdog then acts)
    def cmd(seq, flags):
        return mp.encode_frame(mp.MSG_MOTOR_CMD, seq,
                               mp.MOTOR_CMD_PAYLOAD.pack(seq, 1000, -1000, flags))
    p = mp.FrameParser()
    out = p.feed(cmd(0, 0x03) + cmd(1, 0x80) + cmd(2, 0x01) + cmd(3, 0x00))
    assert [(m.seq, m.enable) for m in out] == [(2, True), (3, False)]
    assert p.counters.range_errors == 2 and p.counters.crc_errors == 0


def test_a_corrupted_length_byte_costs_only_its_own_frame():
    f7 = bytearray(mp.encode_sensors(sensors(7)))
    f7[4] = 0x40  # the length field: 64 (<= MAX_PAYLOAD) instead of 23
    p = mp.FrameParser()
    assert p.feed(bytes(f7)) == []
    assert [m.seq for m in p.feed(mp.encode_sensors(sensors(8)))] == [8]  # not held back
    assert p.counters.length_errors >= 1


def test_every_skipped_byte_counts_as_garbage():
    bad = bytearray(mp.encode_sensors(sensors(0)))
    bad[12] ^= 0x40
    p = mp.FrameParser()
    assert [m.seq for m in p.feed(bytes(bad) + mp.encode_sensors(sensors(1)))] == [1]
    assert p.counters.crc_errors == 1 and p.counters.garbage_bytes == len(bad)


@pytest.mark.parametrize("kw, words", [
    ({"enable": "false"}, "enable='false': expected True or False"),  # truthy: enabled
    ({"enable": 1}, "enable=1: expected True or False"),
    ({"v_left": "1.5"}, "v_left='1.5': not a number of volts"),
    ({"v_left": True}, "v_left=True: not a number of volts"),
    ({"v_right": 10**400}, "v_right=1000"),  # an OverflowError before: not a refused command
])
def test_a_motor_command_of_the_wrong_type_is_refused_naming_it(kw, words):
    c = mp.MotorCommand(**{"seq": 0, "sample": 1, "v_left": 1.0, "v_right": 1.0, **kw})
    with pytest.raises(ValueError) as e:
        mp.encode_motor_cmd(c)
    assert str(e.value).startswith(words), e.value
