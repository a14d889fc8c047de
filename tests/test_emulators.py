"""The device emulators behave like the devices, checked with raw bytes over a real pty."""
import math
import os
import struct
import time

import pytest
import serial

from twip_drivers.emulators.bno055 import (
    Bno055Emulator, BodyState, body_state_from_device, state_from_fn)
from twip_drivers.emulators.mcu import McuEmulator, McuInputs, inputs_from_device
from twip_drivers.serial import bno055_protocol as bp
from twip_drivers.serial import mcu_protocol as mp


def transact(port, cmd, n, timeout=0.5):
    port.reset_input_buffer()
    port.write(cmd)
    out = b""
    end = time.monotonic() + timeout
    while len(out) < n and time.monotonic() < end:
        out += port.read(n - len(out))
    return out


@pytest.fixture
def bno():
    emu = Bno055Emulator(lambda: BodyState(pitch=0.25, yaw=1.0, rates=(0.0, 0.5, -0.25))).start()
    port = serial.Serial(emu.path, 115200, timeout=0.01)
    yield emu, port
    port.close()
    emu.stop()
    assert emu.errors == []


def status(code):
    return bytes([0xEE, code])


def test_power_on_config_mode_chip_id_and_zero_data(bno):
    emu, port = bno
    assert transact(port, bp.encode_read(bp.CHIP_ID, 1), 3) == b"\xBB\x01\xA0"
    assert transact(port, bp.encode_read(bp.OPR_MODE, 1), 3) == b"\xBB\x01\x00"
    data = transact(port, bp.encode_read(bp.SAMPLE_REG, 12), 14)
    assert data == b"\xBB\x0C" + bytes(12)  # section 3.3.1: output reset to zero


def test_error_statuses_of_section_4_7(bno):
    emu, port = bno
    assert transact(port, bp.encode_write(bp.CHIP_ID, b"\x00"), 2) == status(0x05)
    assert transact(port, bytes([0xAA, 0x01, 0x7F, 0x02]), 2) == status(0x04)
    assert transact(port, bytes([0xAA, 0x01, 0x10, 0x00]), 2) == status(0x09)
    assert transact(port, b"\x55", 2) == status(0x06)
    assert transact(port, bytes([0xAA, 0x00, 0x3D]), 2, timeout=0.5) == status(0x0A)
    emu.inject_bus_overrun(1)
    assert transact(port, bp.encode_read(bp.CHIP_ID, 1), 2) == status(0x07)


def test_unit_sel_only_in_config_mode_and_scaling_follows_it(bno):
    emu, port = bno
    assert transact(port, bp.encode_write(bp.OPR_MODE, b"\x0C"), 2) == status(0x01)
    assert transact(port, bp.encode_write(bp.UNIT_SEL, b"\x06"), 2) == status(0x03)
    data = transact(port, bp.encode_read(bp.SAMPLE_REG, 12), 14)[2:]
    gx, gy, gz, h, r, p = struct.unpack("<6h", data)
    assert p == round(-0.25 * 16 * 180 / math.pi)  # default units: 1/16 degree
    transact(port, bp.encode_write(bp.OPR_MODE, b"\x00"), 2)
    assert transact(port, bp.encode_write(bp.UNIT_SEL, b"\x06"), 2) == status(0x01)
    transact(port, bp.encode_write(bp.OPR_MODE, b"\x0C"), 2)
    gx, gy, gz, h, r, p = struct.unpack("<6h", transact(port, bp.encode_read(0x14, 12), 14)[2:])
    assert (p, h, gx, gz) == (-225, round((2 * math.pi - 1.0) * 900), -450, -225)


def test_unplug_fails_the_open_port_and_replug_is_a_power_cycle(bno):
    emu, port = bno
    transact(port, bp.encode_write(bp.OPR_MODE, b"\x0C"), 2)
    emu.unplug()
    assert not os.path.lexists(emu.path)
    with pytest.raises(serial.SerialException):
        for _ in range(3):
            port.write(b"\xAA\x01\x00\x01")
            port.read(3)
    emu.plug()
    with serial.Serial(emu.path, 115200, timeout=0.01) as p2:
        assert transact(p2, bp.encode_read(bp.OPR_MODE, 1), 3) == b"\xBB\x01\x00"
    assert emu.plugs == 2


def test_state_source_adapters():
    from twip_msgs_py.convert import pitch_yaw_to_quat
    src = state_from_fn(lambda: (0.1, 0.2, 0.3, 0.4))
    assert src() == BodyState(0.1, 0.2, (0.0, 0.3, 0.4))
    b = body_state_from_device(pitch_yaw_to_quat(-0.2, 2.0), (0.0, 0.5, 0.1))
    assert (b.pitch, b.yaw) == pytest.approx((-0.2, 2.0)) and b.rates == (0.0, 0.5, 0.1)
    assert inputs_from_device((4095.0, 7.0), (-3.0, 5000.2), True) == McuInputs(
        4095, 7, 0, 4095, True)


# ------------------------------------------------------------------ MCU emulator
def test_mcu_callback_estop_and_rx_error_count():
    got = []
    inputs = {"v": McuInputs(enc_left=5)}
    emu = McuEmulator(lambda: inputs["v"], on_command=lambda c, t: got.append(c)).start()
    port = serial.Serial(emu.path, 115200, timeout=0.01)
    parser = mp.FrameParser()
    try:
        cmd = mp.encode_motor_cmd(mp.MotorCommand(seq=0, sample=3, v_left=1.0, v_right=2.0))
        bad = bytearray(mp.encode_motor_cmd(mp.MotorCommand(1, 4, 9.0, 9.0)))
        bad[9] ^= 0xFF
        reserved = mp.encode_frame(mp.MSG_MOTOR_CMD, 2,  # a reserved flag bit: not applied
                                   mp.MOTOR_CMD_PAYLOAD.pack(5, 9000, 9000, 0x81))
        port.write(cmd + bytes(bad) + reserved)
        end = time.monotonic() + 1.0
        while not got and time.monotonic() < end:
            time.sleep(0.002)
        assert [c.sample for c in got] == [3]  # the corrupted one was not applied
        while (emu.parser.counters.crc_errors < 1 or emu.parser.counters.range_errors < 1) \
                and time.monotonic() < end:
            time.sleep(0.002)
        assert emu.applied_voltages() == (1.0, 2.0)
        inputs["v"] = McuInputs(enc_left=5, estop=True)
        assert emu.applied_voltages() == (0.0, 0.0)
        emu.emit()
        frames = []
        while not frames and time.monotonic() < end:
            frames = parser.feed(port.read(64))
        f = frames[0]
        assert f.status & mp.STATUS_ESTOP and not f.status & mp.STATUS_MOTORS_ENABLED
        assert f.rx_errors == 2 and f.last_cmd_sample == 3 and f.enc_left == 5
    finally:
        port.close()
        emu.stop()


def test_mcu_emit_while_unplugged_sends_nothing():
    emu = McuEmulator().start()
    try:
        emu.unplug()
        assert emu.emit() is False
    finally:
        emu.stop()


def test_device_emulator_refuses_encoder_counts_beyond_int32_when_parsing():
    """Refused as a bad message (ContractError: counted, logged), before the SENSORS encoder's
    int32 check could raise in the handler."""
    from twip_drivers.nodes.device_emulator import parse_encoders
    from twip_msgs_py import convert as cv
    lim = float(2 ** 31 - 1)
    assert parse_encoders(cv.joints_to_msg("device_encoders", 0, position=(lim, -lim))
                          ).position == (lim, -lim)
    mp.encode_sensors(mp.SensorFrame(0, 0, int(lim), int(-lim), 0, 0, 0, 0, 0))  # it fits
    for bad in (lim + 1, -lim - 1, 3e9):
        with pytest.raises(cv.ContractError, match="position"):
            parse_encoders(cv.joints_to_msg("device_encoders", 0, position=(bad, 0.0)))
