"""Driver conversion cores: encoder unwrap/rate, IMU quaternion conversion, FSR inverse curve."""
import math

import numpy as np
import pytest

from twip_drivers.cores._params import DeviceParamError
from twip_drivers.cores.encoder import EncoderConverter
from twip_drivers.cores.force import FsrCurve
from twip_drivers.cores.imu import ImuConverter, from_wire, to_wire
from twip_msgs_py.convert import pitch_yaw_to_quat


def test_encoder_wraps_and_differentiates():
    e = EncoderConverter(4096, 0.025)
    s = e.step(4090.0, 10.0)
    assert s.rate_l == 0.0 and s.angle_l == pytest.approx(4090 * 2 * math.pi / 4096)
    s = e.step(6.0, 4.0)  # left wrapped forward by 12 counts, right back by 6
    scale = 2 * math.pi / 4096
    assert s.rate_l == pytest.approx(12 * scale / 0.025)
    assert s.rate_r == pytest.approx(-6 * scale / 0.025)
    assert s.angle_l == pytest.approx((4090 + 12) * scale)
    with pytest.raises(DeviceParamError, match="count 4096"):
        e.step(4096.0, 0.0)
    with pytest.raises(DeviceParamError, match="counts_per_rev"):
        EncoderConverter(0.5, 0.025)


def test_encoder_rate_spans_the_periods_since_the_last_accepted_reading():
    """A lost reading (2 periods) or the two rejected ones of a glitch (3) give the true rate,
    not 2x or 3x; beyond max_gap_periods the reading re-anchors without a rate."""
    scale, dt = 2 * math.pi / 4096, 0.025
    e = EncoderConverter(4096, dt)
    e.step(100.0, 200.0)
    s = e.step(130.0, 180.0, 2)  # 15 counts/period; one reading lost in between
    assert s.rate_l == pytest.approx(15 * scale / dt)
    assert s.rate_r == pytest.approx(-10 * scale / dt)
    for _ in range(2):  # a glitch: two impossible counts, rejected without a state change
        with pytest.raises(DeviceParamError):
            e.step(4096.0 + 3, 4096.0 + 3)
    s = e.step(175.0, 150.0, 3)
    assert s.rate_l == pytest.approx(15 * scale / dt)
    assert s.rate_r == pytest.approx(-10 * scale / dt)
    assert s.angle_l == pytest.approx(175 * scale)
    with pytest.raises(DeviceParamError, match="elapsed periods"):
        e.step(176.0, 150.0, 0)
    assert e.step(190.0, 140.0).rate_l == pytest.approx(15 * scale / dt)  # nothing was lost
    # 5 periods > 4: the unwrap may alias, so no rate; the angle goes on by the nearest difference
    assert e.step(4000.0, 100.0, 5) is None
    s = e.step(4010.0, 98.0)
    assert s.rate_l == pytest.approx(10 * scale / dt) and s.rate_r == pytest.approx(-2 * scale / dt)
    assert s.angle_l == pytest.approx((190 - 286 + 10) * scale)
    assert EncoderConverter(4096, dt).step(5.0, 5.0, 9).rate_l == 0.0  # a first reading: rate 0


def test_encoder_default_step_is_the_one_period_difference_bit_for_bit():
    """The offline simulator calls step(l, r): its rates stay exactly d * (scale / dt)."""
    a, b = EncoderConverter(4096, 1 / 40), EncoderConverter(4096, 1 / 40)
    rate = (2 * math.pi / 4096) / (1 / 40)
    for cl, cr in ((7.0, 4000.0), (29.0, 3990.0), (4090.0, 5.0)):
        s, t = a.step(cl, cr), b.step(cl, cr, 1.0)
        assert s == t
    assert s.rate_l == (4090 - 29 - 4096) * rate and s.rate_r == (5 + 4096 - 3990) * rate
    bat = EncoderConverter(4096, 1 / 40)
    bat.step(np.array([1.0, 2.0]), np.array([3.0, 4.0]))
    assert bat.step(np.array([5.0, 2.0]), np.array([3.0, 9.0]), 2).rate_l[0] == 4 * rate / 2


def test_encoder_batch_matches_scalar():
    rng = np.random.default_rng(1)
    counts = np.cumsum(rng.integers(-300, 300, (50, 2, 3)), axis=0) % 4096
    one = [EncoderConverter(4096, 0.025) for _ in range(3)]
    bat = EncoderConverter(4096, 0.025)
    for c in counts.astype(float):
        b = bat.step(c[0], c[1])
        for i, e in enumerate(one):
            s = e.step(float(c[0, i]), float(c[1, i]))
            assert (b.angle_l[i], b.rate_r[i]) == (s.angle_l, s.rate_r)


def test_imu_conversion_and_wire_round_trip():
    conv = ImuConverter(0.0)
    psi, phi, dpsi, dphi = 0.1, -2.5, 0.3, 0.7
    gyro = (-math.sin(psi) * dphi, dpsi, math.cos(psi) * dphi)
    s = conv.step(pitch_yaw_to_quat(psi, phi), gyro)
    assert s.psi == pytest.approx(psi) and s.phi == pytest.approx(phi)
    assert s.dpsi == dpsi and s.dphi == pytest.approx(dphi)
    assert to_wire(s)[1] == pytest.approx(gyro, abs=1e-15)  # body rates on /imu/data (REP 145)
    r = from_wire(*to_wire(s))
    assert r.psi == pytest.approx(s.psi, abs=1e-15) and r.dphi == s.dphi
    assert ImuConverter(2.0).step(pitch_yaw_to_quat(psi, phi), gyro).psi == pytest.approx(
        psi - math.radians(2.0))


def test_fsr_driver_inverts_the_sensor_curve():
    c = FsrCurve()
    for f in (2.0, 7.5, 15.0, 40.0):
        assert c.force(float(c.counts(f))) == pytest.approx(f, rel=1e-9)
    # the 12-bit rounding costs little at grip forces
    assert c.force(round(float(c.counts(15.0)))) == pytest.approx(15.0, rel=0.01)
    assert c.force(0.0) == 0.0 and c.force(c.min_counts - 1) == 0.0
    assert c.counts(-3.0) == 0.0  # a pull is not sensed
    with pytest.raises(ValueError, match="not finite"):
        c.force(float("nan"))
    b = c.force(np.array([0.0, float(c.counts(15.0))]))
    assert b[0] == 0.0 and b[1] == pytest.approx(15.0)
    # no ADC code below 0 or above full scale: refused, scalar and batch alike (-50 read 0 N,
    # and the batch clipped +inf to full scale while the scalar path raised)
    for bad in (-50.0, 4096.0, math.inf):
        with pytest.raises(ValueError, match="outside 0..4095"):
            c.force(bad)
        with pytest.raises(ValueError, match="outside 0..4095"):
            c.force(np.array([100.0, bad]))
    # min_counts 0 (allowed): 0 counts is 0 N, not a division by zero
    z = FsrCurve(min_counts=0.0)
    assert z.force(0.0) == 0.0 and z.force(np.array([0.0, 1.0]))[0] == 0.0
    assert z.force(1.0) > 0.0
