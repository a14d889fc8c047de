"""Seeded sensor models: what the devices hand the drivers (/device/* messages).

- IMU (Bosch BNO055): fused pitch and yaw output at ``output_rate_hz`` (the latest output
  before the control sample is what the sample sees: the plant core captures the state at the
  IMU tick), white angle noise, gyro noise from the datasheet density over the filter bandwidth,
  a constant gyro bias per run, quantization 1/16 deg and 1/16 dps, packed as the device message
  carries it: quaternion of the quantized Euler angles, gyro in rad/s, accelerometer (gravity,
  the forward acceleration between the IMU outputs the last two control samples saw, 20 or
  30 ms apart at 40 Hz, and the centripetal v dphi, in
  imu_link) in m/s^2, clipped at the fusion modes' +-4 g.
- Absolute wheel encoders: wheel angle relative to the body, ``counts_per_rev`` counts per turn,
  a random zero offset per wheel (absolute encoders read an arbitrary angle at start), floor.
- Handrail FSRs: the grip force through the FSR curve (twip_drivers.cores.force.FsrCurve, the
  driver inverts the same curve), force-proportional and ADC noise, rounding, 0..full scale. With
  no hand the FSR is open (0 V) and the ADC's noise alone is read: the driver's ``min_counts``
  floor (8 counts, 4 sigma) turns it into 0 N, bar a few mN once in a few thousand readings.

Noise comes from a per-run ``numpy.random.Generator`` (PCG64, seeded), drawn in fixed-size blocks
in a fixed order, so a run with seed s gives the same numbers alone or as member of a batch.
"""
from __future__ import annotations

import math
from typing import Any, Mapping, NamedTuple

import numpy as np

from twip_drivers.cores.force import FsrCurve

IMU_KEYS = ("output_rate_hz", "angle_lsb_deg", "gyro_lsb_dps", "accel_lsb_mps2",
            "angle_noise_deg", "gyro_noise_density_dps_rthz", "gyro_bandwidth_hz",
            "gyro_bias_dps")
FSR_KEYS = ("noise_counts", "force_noise_rel")

# BNO055 datasheet 3.5.2: in the fusion modes (NDOF) the accelerometer range is fixed at +-4 g
ACCEL_RANGE_MPS2 = 4.0 * 9.80665

# channels of one control sample's noise draw
N_IMU, N_FSR = 5, 4
N_CHANNELS = N_IMU + N_FSR


class NoiseStream:
    """Standard normal draws, ``next()`` -> (N_CHANNELS,) or (batch, N_CHANNELS), per-run seeded."""

    def __init__(self, seeds, block: int = 256):
        self.batch = None if np.ndim(seeds) == 0 else len(seeds)
        seeds = [int(seeds)] if self.batch is None else [int(s) for s in seeds]
        self.gens = [np.random.Generator(np.random.PCG64(s)) for s in seeds]
        self.block = int(block)
        # per-run constants first: gyro biases (3) and encoder zero offsets (2, uniform)
        init = [(g.standard_normal(3), g.random(2)) for g in self.gens]
        self.bias = np.array([b for b, _ in init])
        self.enc_offset = np.array([o for _, o in init])
        if self.batch is None:
            self.bias, self.enc_offset = self.bias[0], self.enc_offset[0]
        self._buf = None
        self._i = self.block

    def next(self) -> np.ndarray:
        if self._i >= self.block:
            if self.batch is None:  # rows as Python lists: the one-plant fast path
                self._buf = self.gens[0].standard_normal((self.block, N_CHANNELS)).tolist()
            else:
                self._buf = np.stack([g.standard_normal((self.block, N_CHANNELS))
                                      for g in self.gens], axis=1)
            self._i = 0
        out = self._buf[self._i]
        self._i += 1
        return out


def _quant(x, lsb):
    return np.round(np.asarray(x) / lsb) * lsb


class ImuModel:
    def __init__(self, params: Mapping[str, Any], noise: bool):
        from ._cfg import check_section
        p = check_section(params, IMU_KEYS, "plant_sim.imu")
        for k in ("angle_lsb_deg", "gyro_lsb_dps", "accel_lsb_mps2"):  # quantization steps
            if not p[k] > 0.0:
                from ._cfg import SimConfigError
                raise SimConfigError(f"plant_sim.imu.{k}={p[k]!r}: must be > 0 (a quantization "
                                     "step; the readings are divided by it)")
        self.rate = p["output_rate_hz"]
        self.angle_lsb = math.radians(p["angle_lsb_deg"])
        self.gyro_lsb = math.radians(p["gyro_lsb_dps"])
        self.acc_lsb = p["accel_lsb_mps2"]
        k = 1.0 if noise else 0.0
        self.angle_sd = k * math.radians(p["angle_noise_deg"])
        self.gyro_sd = k * math.radians(p["gyro_noise_density_dps_rthz"]) * math.sqrt(
            p["gyro_bandwidth_hz"])
        self.bias_sd = k * math.radians(p["gyro_bias_dps"])

    def read(self, psi, phi, dpsi, dphi, acc_fwd, n, bias, g=9.81, v=0.0):
        """Quantized device outputs for the true IMU-frame state; n: (.., 5) standard normals.
        ``acc_fwd``: the forward acceleration, ``v`` the forward speed (the lateral component is
        the centripetal v dphi); ``g`` the plant's gravity. The accelerometer clips at
        ``ACCEL_RANGE_MPS2``.

        Returns (psi_q, phi_q, gyro (x, y, z), accel (x, y, z)), arrays or floats.
        """
        psi_m = psi + self.angle_sd * n[..., 0]
        phi_m = phi + self.angle_sd * n[..., 1]
        sp, cp = np.sin(psi), np.cos(psi)
        wx = -sp * dphi + self.gyro_sd * n[..., 2] + self.bias_sd * bias[..., 0]
        wy = dpsi + self.gyro_sd * n[..., 3] + self.bias_sd * bias[..., 1]
        wz = cp * dphi + self.gyro_sd * n[..., 4] + self.bias_sd * bias[..., 2]
        # BNO055 heading wraps once per turn; report in (-pi, pi] like the quaternion would
        phi_w = (phi_m + math.pi) % (2 * math.pi) - math.pi
        q = self.angle_lsb
        gq = self.gyro_lsb
        ax = cp * acc_fwd - g * sp
        ay = np.asarray(v) * dphi
        az = sp * acc_fwd + g * cp
        r = ACCEL_RANGE_MPS2
        return (_quant(psi_m, q), _quant(phi_w, q),
                (_quant(wx, gq), _quant(wy, gq), _quant(wz, gq)),
                tuple(np.clip(_quant(a, self.acc_lsb), -r, r) for a in (ax, ay, az)))


    def read1(self, psi, phi, dpsi, dphi, acc_fwd, n, bias, g=9.81, v=0.0):
        """``read`` for one plant with Python floats (n, bias: sequences); same arithmetic."""
        a, gs, bs = self.angle_sd, self.gyro_sd, self.bias_sd
        psi_m = psi + a * n[0]
        phi_m = phi + a * n[1]
        sp, cp = math.sin(psi), math.cos(psi)
        wx = -sp * dphi + gs * n[2] + bs * bias[0]
        wy = dpsi + gs * n[3] + bs * bias[1]
        wz = cp * dphi + gs * n[4] + bs * bias[2]
        phi_w = (phi_m + math.pi) % (2 * math.pi) - math.pi
        q, gq, aq = self.angle_lsb, self.gyro_lsb, self.acc_lsb
        ax = cp * acc_fwd - g * sp
        ay = v * dphi
        az = sp * acc_fwd + g * cp
        r = ACCEL_RANGE_MPS2
        ax, ay, az = round(ax / aq) * aq, round(ay / aq) * aq, round(az / aq) * aq
        return (round(psi_m / q) * q, round(phi_w / q) * q,
                (round(wx / gq) * gq, round(wy / gq) * gq, round(wz / gq) * gq),
                (-r if ax < -r else (r if ax > r else ax), -r if ay < -r else (r if ay > r else ay),
                 -r if az < -r else (r if az > r else az)))


class EncoderModel:
    def __init__(self, counts_per_rev: int):
        self.n = int(counts_per_rev)

    def read(self, enc_l, enc_r, offset):
        """Counts 0..n-1 of the wheel angles relative to the body (rad) plus the zero offsets."""
        k = self.n / (2.0 * math.pi)
        cl = np.floor(enc_l * k + offset[..., 0] * self.n) % self.n
        cr = np.floor(enc_r * k + offset[..., 1] * self.n) % self.n
        return cl, cr


    def read1(self, enc_l, enc_r, offset):
        k = self.n / (2.0 * math.pi)
        return (float(math.floor(enc_l * k + offset[0] * self.n) % self.n),
                float(math.floor(enc_r * k + offset[1] * self.n) % self.n))


class FsrModel:
    def __init__(self, curve: FsrCurve, params: Mapping[str, Any], noise: bool):
        from ._cfg import check_section
        p = check_section(params, FSR_KEYS, "plant_sim.fsr")
        self.curve = curve
        k = 1.0 if noise else 0.0
        self.sd_counts = k * p["noise_counts"]
        self.sd_rel = k * p["force_noise_rel"]

    def read(self, f_l, f_r, n):
        """ADC counts (float64 integers) of the two grips; n: (.., 4) standard normals."""
        out = []
        for f, a, b in ((f_l, n[..., 0], n[..., 1]), (f_r, n[..., 2], n[..., 3])):
            c = self.curve.counts(np.asarray(f) * (1.0 + self.sd_rel * a))
            c = c + self.sd_counts * b  # the ADC's noise also with no hand (an open FSR: 0 V)
            out.append(np.clip(np.round(c), 0.0, self.curve.n))
        return out[0], out[1]


    def read1(self, f_l, f_r, n):
        out = []
        top = self.curve.n
        for f, a, b in ((f_l, n[0], n[1]), (f_r, n[2], n[3])):
            # an FSR senses pressure only (open circuit, 0 V, at no force); the ADC's noise is
            # there either way, and the driver's min_counts floor reads it as 0 N
            c = self.curve.counts1(f * (1.0 + self.sd_rel * a)) if f > 0.0 else 0.0
            c = float(round(c + self.sd_counts * b))
            out.append(0.0 if c < 0.0 else (top if c > top else c))
        return out[0], out[1]


class ImuReading(NamedTuple):
    orientation: tuple       # quaternion (x, y, z, w)
    angular_velocity: tuple  # rad/s
    linear_acceleration: tuple  # m/s^2
