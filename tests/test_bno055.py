"""BNO055 UART protocol core, and the serial backend against the emulator on a real pty."""
import math
import random
import time

import pytest

from twip_drivers.emulators.bno055 import Bno055Emulator, BodyState
from twip_drivers.serial import bno055_protocol as bp
from twip_drivers.serial.bno055_backend import Bno055Backend
from twip_drivers.serial.link import SerialLink

TIMEOUT = 0.1
RES = math.radians(1.0 / 16.0)  # one LSB (1/16 deg, 1/16 dps) with UNIT_SEL_VALUE, in rad


# ------------------------------------------------------------------ commands and responses
def test_command_frames_are_the_data_sheet_ones():
    assert bp.encode_read(0x14, 42) == bytes([0xAA, 0x01, 0x14, 42])
    assert bp.encode_write(0x3D, b"\x0C") == bytes([0xAA, 0x00, 0x3D, 0x01, 0x0C])
    assert bp.UNIT_SEL_SI == 0x06 and bp.UNIT_SEL_VALUE == 0x00
    assert bp.Mode.NDOF == 0x0C and bp.OPR_MODE == 0x3D
    assert bp.UNIT_SEL == 0x3B and bp.EUL_HEADING_LSB == 0x1A and bp.SAMPLE_LEN == 42


@pytest.mark.parametrize("reg,length,match", [(0x80, 1, "0x80"), (0x10, 0, "length 0"),
                                              (0x00, 129, "129"), (0x7F, 2, "runs past")])
def test_bad_command_is_refused_naming_the_value(reg, length, match):
    with pytest.raises(ValueError, match=match):
        bp.encode_read(reg, length)


def test_parser_read_and_status_answers():
    p = bp.ResponseParser()
    p.expect(3)
    assert p.feed(b"\xBB\x03\x01") is None  # incomplete
    assert p.feed(b"\x02\x03") == bp.ReadResponse(b"\x01\x02\x03")
    p.expect(3)
    assert p.feed(b"\xEE\x07") == bp.StatusResponse(bp.Status.BUS_OVER_RUN_ERROR)
    p.expect(None)
    assert p.feed(b"\xEE\x01") == bp.StatusResponse(bp.Status.WRITE_SUCCESS)
    assert p.garbage_bytes == 0


def test_parser_resynchronises_after_garbage():
    p = bp.ResponseParser()
    p.expect(2)
    # noise, a 0xBB with the wrong length, 0xEE with an unknown status, a stale write ack
    out = p.feed(b"\x00\x13\xBB\x05\xEE\x42\xEE\x01\xBB\x02\x10\x20")
    assert out == bp.ReadResponse(b"\x10\x20")
    assert p.garbage_bytes == 8
    p.expect(None)
    assert p.feed(b"\xBB\x02\x00\x00\xEE\x03") == bp.StatusResponse(bp.Status.WRITE_FAIL)


def test_retryable_statuses_are_the_transient_ones():
    assert bp.Status.BUS_OVER_RUN_ERROR in bp.RETRYABLE
    assert bp.Status.RECEIVE_CHARACTER_TIMEOUT in bp.RETRYABLE
    assert bp.Status.REGMAP_INVALID_ADDRESS not in bp.RETRYABLE
    assert bp.Status.REGMAP_WRITE_DISABLED not in bp.RETRYABLE


# ------------------------------------------------------------------ units and mounting
def test_scaling_follows_unit_sel():
    assert bp.euler_lsb_per_rad(bp.UNIT_SEL_SI) == 900.0
    assert bp.gyro_lsb_per_rad_s(bp.UNIT_SEL_SI) == 900.0
    assert bp.euler_lsb_per_rad(0x00) == pytest.approx(16.0 * 180.0 / math.pi)


def test_default_mounting_maps_sensor_axes_to_rep103():
    m = bp.AxisMap()
    # sensor Y forward, X right, Z up: base roll rate = gy, pitch rate = -gx, yaw rate = gz
    assert m.body_rates((1.0, 2.0, 3.0)) == (2.0, -1.0, 3.0)
    psi, phi = m.pitch_yaw(heading=math.radians(90), roll=0.0, pitch=math.radians(-10))
    assert psi == pytest.approx(math.radians(10))  # nose down = leaning forward = +psi
    assert phi == pytest.approx(math.radians(-90))  # heading grows clockwise = turning right


def test_axis_map_round_trip_and_validation():
    rng = random.Random(3)
    for m in (bp.AxisMap(), bp.AxisMap(("-x", "+z", "-y"), "roll", 1, 1)):
        for _ in range(50):
            psi, phi = rng.uniform(-1.5, 1.5), rng.uniform(-3.1, 3.1)
            assert m.pitch_yaw(*m.euler(psi, phi)) == pytest.approx((psi, phi))
            w = tuple(rng.uniform(-5, 5) for _ in range(3))
            assert m.body_rates(m.sensor_rates(w)) == pytest.approx(w)
    with pytest.raises(ValueError, match="gyro_axes"):
        bp.AxisMap(("+x", "+x", "+z"))
    with pytest.raises(ValueError, match="pitch_sign"):
        bp.AxisMap(pitch_sign=2)


def test_wrap_pi():
    assert bp.wrap_pi(math.pi) == pytest.approx(math.pi)
    assert bp.wrap_pi(-math.pi) == pytest.approx(math.pi)
    assert bp.wrap_pi(3 * math.pi / 2) == pytest.approx(-math.pi / 2)


def test_implausible_values_are_named():
    assert bp.RawSample((0, 0, 0), 100, 0, 0).plausible(bp.UNIT_SEL_SI) is None
    assert bp.RawSample((0, 0, 0), 5760, -1440, 2880).plausible(bp.UNIT_SEL_VALUE) is None
    assert "pitch" in bp.RawSample((0, 0, 0), 0, 0, 2890).plausible(bp.UNIT_SEL_VALUE)
    assert "heading" in bp.RawSample((0, 0, 0), 6000, 0, 0).plausible(bp.UNIT_SEL_SI)
    assert "roll" in bp.RawSample((0, 0, 0), 0, 1500, 0).plausible(bp.UNIT_SEL_SI)
    assert "gyro" in bp.RawSample((32000, 0, 0), 0, 0, 0).plausible(bp.UNIT_SEL_SI)


# ------------------------------------------------------------------ backend on a pty
class Body:
    def __init__(self):
        self.state = BodyState(pitch=0.2, yaw=-2.5, rates=(0.05, -0.4, 1.2))

    def __call__(self):
        return self.state


@pytest.fixture
def rig():
    body = Body()
    emu = Bno055Emulator(body).start()
    link = SerialLink(emu.path, bp.UART_BAUD, reopen_interval=0.05)
    # generous timeout: the answers take well under 1 ms here, but the machine may be loaded
    backend = Bno055Backend(link, response_timeout=TIMEOUT, retries=2, read_budget=None,
                            sleep=lambda s: None)
    yield body, emu, backend
    backend.close()
    emu.stop()
    assert emu.errors == []


def read_until(backend, deadline_s=2.0):
    end = time.monotonic() + deadline_s
    while time.monotonic() < end:
        r = backend.read()
        if r is not None:
            return r
        time.sleep(0.005)
    raise AssertionError(f"no IMU reading within {deadline_s} s: {backend.counters()} "
                         f"{backend.last_error}")


def assert_matches(reading, state):
    assert reading.pitch == pytest.approx(state.pitch, abs=RES)
    assert reading.yaw == pytest.approx(state.yaw, abs=RES)
    assert reading.rates == pytest.approx(state.rates, abs=RES)


def test_configures_ndof_with_si_units_and_reads_the_state(rig):
    body, emu, backend = rig
    r = read_until(backend)
    assert emu.mode == bp.Mode.NDOF and emu.regs[bp.UNIT_SEL] == bp.UNIT_SEL_VALUE
    assert_matches(r, body.state)
    body.state = BodyState(pitch=-0.35, yaw=3.0, rates=(0.0, 2.0, -0.1))
    assert_matches(backend.read(), body.state)
    c = backend.counters()
    assert c["configures"] == 1 and c["samples"] == 2 and c["serial_errors"] == 0


def test_bus_over_run_is_retried(rig):
    body, emu, backend = rig
    read_until(backend)
    emu.inject_bus_overrun(2)
    assert_matches(backend.read(), body.state)  # 2 retries are enough
    c = backend.counters()
    assert c["bus_over_run"] == 2 and c["retries"] == 2
    emu.inject_bus_overrun(3)
    assert backend.read() is None  # beyond the retries: no sample this period
    assert "BUS_OVER_RUN_ERROR" in backend.last_error
    assert_matches(read_until(backend), body.state)


def test_garbage_before_the_answer_is_skipped(rig):
    body, emu, backend = rig
    read_until(backend)
    emu.inject_garbage(b"\x00\xFF\xBB\x07\xEE\x99\x13")
    assert_matches(backend.read(), body.state)
    assert backend.counters()["garbage_bytes"] == 7


def test_a_fake_answer_in_garbage_is_caught_by_the_range_check(rig):
    body, emu, backend = rig
    read_until(backend)
    fake = bytearray(bp.SAMPLE_LEN)
    fake[6:8] = (30000).to_bytes(2, "little")  # heading far beyond 360 deg
    fake[bp.OPR_MODE - bp.SAMPLE_REG] = bp.Mode.NDOF  # otherwise well-formed
    fake[bp.UNIT_SEL - bp.SAMPLE_REG] = bp.UNIT_SEL_VALUE
    emu.inject_garbage(bytes([bp.RESP_READ, bp.SAMPLE_LEN]) + fake)
    assert backend.read() is None
    assert backend.counters()["implausible"] == 1
    assert_matches(read_until(backend), body.state)


def test_no_answer_is_retried_then_the_port_is_reopened(rig):
    body, emu, backend = rig
    read_until(backend)
    emu.inject_silence(1)
    assert_matches(backend.read(), body.state)
    assert backend.counters()["timeouts"] == 1
    emu.inject_silence(9)  # three periods of three attempts each
    assert [backend.read() for _ in range(3)] == [None, None, None]
    assert backend.counters()["serial_errors"] == 1  # dropped after max_timeouts periods
    assert_matches(read_until(backend), body.state)
    assert backend.counters()["reconnects"] == 1


def test_sensor_reset_is_detected_from_the_sample_and_reconfigured(rig):
    body, emu, backend = rig
    read_until(backend)
    emu.reset_sensor()  # back in CONFIGMODE: the data registers read zero
    assert backend.read() is None  # the zeros are never handed out as an attitude
    assert backend.counters()["mode_lost"] == 1
    assert_matches(read_until(backend), body.state)
    assert backend.counters()["configures"] == 2


def test_a_sensor_left_on_register_page_1_is_configured(rig):
    # another host (a calibration tool) left page 1 selected: OPR_MODE is not writable there,
    # and the configuration was refused on every attempt until PAGE_ID went first
    body, emu, backend = rig
    emu.select_page(1)
    assert_matches(read_until(backend), body.state)
    assert emu.page == 0 and backend.counters()["configures"] == 1


def test_unplug_and_replug_reconnects_without_restart(rig):
    body, emu, backend = rig
    read_until(backend)
    emu.unplug()
    assert backend.read() is None
    assert backend.counters()["serial_errors"] == 1
    end = time.monotonic() + 0.15
    while time.monotonic() < end:
        assert backend.read() is None  # nothing there: open attempts fail, rate-limited
        time.sleep(0.005)
    assert 1 <= backend.counters()["open_failures"] <= 4  # every 50 ms, not every call
    old = emu.slave_name
    emu.plug()
    body.state = BodyState(pitch=0.01, yaw=0.5, rates=(0.0, 0.0, 0.0))
    assert_matches(read_until(backend), body.state)
    c = backend.counters()
    assert c["reconnects"] == 1 and c["configures"] == 2 and c["open_failures"] >= 1
    assert emu.slave_name is not None and emu.path and old is not None


def test_a_read_is_bounded_in_time_when_the_sensor_is_silent(rig):
    body, emu, backend = rig
    read_until(backend)
    emu.inject_silence(3)
    t0 = time.monotonic()
    assert backend.read() is None
    elapsed = time.monotonic() - t0
    assert 3 * TIMEOUT <= elapsed < 3 * TIMEOUT + 0.2  # (1 + retries) x timeout, plus slack


def test_wrong_chip_is_refused_and_configuration_retries_are_rate_limited(rig):
    body, emu, backend = rig
    backend.configure_retry_interval = 0.2
    emu.regs[bp.CHIP_ID] = 0x42  # something else answers on this port
    assert backend.read() is None and "CHIP_ID 0x42" in backend.last_error
    reads = emu.reads
    for _ in range(10):
        assert backend.read() is None  # no new attempt before the retry interval
    assert emu.reads == reads and backend.counters()["configure_attempts"] == 1
    emu.regs[bp.CHIP_ID] = bp.CHIP_ID_VALUE
    assert_matches(read_until(backend), body.state)
    assert backend.counters()["configure_attempts"] == 2


# ------------------------------------------------------------------ construction from parameters
def test_backends_from_params_validate_and_name_the_key():
    from twip_drivers.cores._params import DeviceParamError
    from twip_drivers.serial.factory import imu_backend_from_params, mcu_backend_from_params
    b = imu_backend_from_params({"port": "/dev/null-imu", "retries": 1})
    assert b.client.retries == 1 and b.axis_map == bp.AxisMap()
    assert mcu_backend_from_params({"port": "/dev/ttyACM0"}).max_silence == 0.25
    assert imu_backend_from_params({"port": "x", "mode": "IMU"}).mode == bp.Mode.IMU
    for params, key in [({"port": "x", "retrys": 1}, "retrys"), ({}, "port"),
                        ({"port": "x", "response_timeout_s": float("nan")}, "response_timeout_s"),
                        ({"port": "x", "retries": 1.5}, "retries"),
                        ({"port": "x", "pitch_sign": 0}, "pitch_sign"),
                        ({"port": "x", "mode": "AMG"}, "mode"),
                        ({"port": "x", "gyro_axes": ["+x", "+y"]}, "gyro_axes")]:
        with pytest.raises(DeviceParamError, match=key):
            imu_backend_from_params(params)


def test_reading_feeds_the_driver_conversion_core(rig):
    from twip_drivers.cores.imu import ImuConverter
    from twip_drivers.serial.factory import imu_reading_to_device
    body, emu, backend = rig
    body.state = BodyState(pitch=0.1, yaw=-0.7, rates=(0.0, 0.3, 0.2))
    si = ImuConverter().step(*imu_reading_to_device(read_until(backend)))
    assert si.psi == pytest.approx(0.1, abs=RES) and si.phi == pytest.approx(-0.7, abs=RES)
    assert si.dpsi == pytest.approx(0.3, abs=RES)
    assert si.dphi == pytest.approx(0.2 / math.cos(0.1), abs=2 * RES)


def test_a_sample_read_stays_within_its_budget(rig):
    body, emu, backend = rig
    read_until(backend)
    backend.read_budget = 0.15  # 1.5 attempts of TIMEOUT
    emu.inject_silence(3)
    t0 = time.monotonic()
    assert backend.read() is None
    elapsed = time.monotonic() - t0
    # bounded by the budget, well short of the 3 x TIMEOUT the retries alone would take
    assert 0.15 <= elapsed < 0.15 + 0.1 and "budget" in backend.last_error
    assert backend.counters()["retries"] == 1
