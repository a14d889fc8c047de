"""PlantSimCore: the simulated robot at the drivers' device boundary (offline and plant_sim node).

Owns the true state of twip_sim.model (helper B's nonlinear TWIP with its motors), the seeded
sensor models (sensors.py), the actuation delay, the motor-driver voltage clamp, the user's hands
and external pushes. One control period (docs/architecture.md):

    core.set_inputs(hand_l, hand_r, push_n, push_height_m)  # forces held over the period
    dev = core.sample(k)          # DeviceReadings stamped t_k = k T_s (steps 1 of the period)
    ... drivers, intent, cascade, steering, mixer ...
    core.apply_and_advance(v_left, v_right)   # step 7: applied at t_k + delay, integrate to t_k+1

Hand forces act physically AND enter the FSR models, so a scripted scenario and teleop drive the
same path: the FSRs read the full grip force, and the share ``hand_push_fraction`` of it pushes
the body horizontally at the handrail height h_handrail (their difference twists the body about
z with lever d_handrail, Eq. 33). A walking user moves with the robot, so the net push is small;
a sustained push F at height h + r needs a lean sin(psi) = F (h + r) / (M g l) to be held at
constant speed (about 6 deg for 3 N here), beyond the 3 deg psi_ref limit of Section 4.1. The previous command holds until t_k + delay.

Balance point (centre-of-gravity offset) delta: the body's centre of mass is not on the IMU's
zero-pitch axis; the IMU reads psi_imu = psi_model + delta, where psi_model (the model's PSI) is
the angle of the axle->CoG line from the vertical. The robot therefore balances statically at
psi_imu = delta, and a controller that holds psi_imu = 0 keeps the CoG delta behind the axle and
must accelerate backwards (Fig. 4f). Initial pitches and recorded "true psi" are IMU-frame.

Every quantity may be batched (parameters of shape (N,), seeds a list, balance points an array):
the same kernel integrates all plants, which is what the sweep uses.
"""
from __future__ import annotations

import math
from typing import Any, Mapping, NamedTuple, Optional

import numpy as np

from twip_msgs_py.frames import pitch_yaw_to_quat

from . import model as M
from ._cfg import SimConfigError
from ._kernel import coefficients, kernel, uses_parallel
from ._kernel import load as load_kernel
from .sensors import EncoderModel, FsrModel, ImuModel, NoiseStream

NS = 1_000_000_000


class DeviceReadings(NamedTuple):
    """What /device/imu, /device/encoders and /device/handrail carry for sample k."""
    stamp_ns: int
    imu_orientation: tuple       # quaternion (x, y, z, w) of the quantized BNO055 Euler angles
    imu_angular_velocity: tuple  # rad/s (quantized at 1/16 dps)
    imu_linear_acceleration: tuple  # m/s^2
    encoder_counts: tuple        # (left, right) absolute counts as float64 integers
    handrail_adc: tuple          # (left, right) FSR ADC counts as float64 integers


class Truth(NamedTuple):
    t: float
    psi: Any    # IMU-frame pitch (psi_model + balance point), rad
    dpsi: Any
    phi: Any    # yaw, rad (unwrapped)
    dphi: Any
    s: Any      # path length, m (the position P)
    v: Any      # forward speed, m/s
    x: Any
    y: Any
    i_l: Any
    i_r: Any


# NamedTuple(...) runs a Python-level __new__; tuple.__new__(cls, values) builds the same object
# without it (~0.1 us less per reading on one plant, each sample)
_new = tuple.__new__

MIN_INTEGRATION_RATE_HZ = 1000.0  # issue 4: the nonlinear plant at 1 kHz or finer


class PlantSimCore:
    def __init__(self, params, sim_cfg: Mapping[str, Any], devices: Mapping[str, Any],
                 dt: float, seed=0, balance_point_deg=None, psi0_deg=0.0, noise=None,
                 parallel: bool | None = None):
        """params: PlantParams (scalar or batched); sim_cfg: config/sim.yaml plant_sim section
        (twip_sim._cfg.load_sim_config); devices: control.yaml ``devices``; dt: control period."""
        self.p = params
        self.batch = params.batch_size() if np.ndim(seed) == 0 else len(seed)
        if np.ndim(seed) == 0 and self.batch is not None:
            raise SimConfigError("a batch of plants needs one seed per plant")
        self.n = 1 if self.batch is None else self.batch
        self.model = M.Model(params)
        self.C = coefficients(self.model, self.n)
        self.dt = float(dt)
        self.period_ns = round(self.dt * NS)
        rate = sim_cfg["integration_rate_hz"]
        n_sub = round(self.dt * rate)
        if n_sub < 1 or abs(n_sub / rate - self.dt) > 1e-12:
            raise SimConfigError(f"plant_sim.integration_rate_hz={rate}: the control period "
                                 f"{self.dt} s must be a whole number of substeps")
        if not rate >= MIN_INTEGRATION_RATE_HZ:
            raise SimConfigError(f"plant_sim.integration_rate_hz={rate}: below the "
                                 f"{MIN_INTEGRATION_RATE_HZ:g} Hz the nonlinear model is "
                                 "integrated at (issue 4: 1 kHz or finer)")
        self.n_sub, self.h = n_sub, self.dt / n_sub
        self.delay = sim_cfg["actuation_delay_s"]
        if self.delay > self.dt:
            raise SimConfigError(f"plant_sim.actuation_delay_s={self.delay}: longer than one "
                                 f"control period ({self.dt} s)")
        self.v_max = sim_cfg["motor_voltage_limit_v"]
        floor = sim_cfg["floor_contact_deg"]
        if not 0.0 < floor < 90.0:
            raise SimConfigError(f"plant_sim.floor_contact_deg={floor}: the body pitch at which "
                                 "the frame meets the floor must be in (0, 90) deg (at 90 deg "
                                 "the IMU's Euler yaw is undefined)")
        self.floor = math.radians(floor)
        self.push_fraction = sim_cfg["hand_push_fraction"]
        if not 0.0 <= self.push_fraction <= 1.0:
            raise SimConfigError(f"plant_sim.hand_push_fraction={self.push_fraction!r}: must be "
                                 "in [0, 1] (the share of the measured grip force that pushes "
                                 "the body; config/sim.yaml: > ~0.1 cannot be held)")
        bp = sim_cfg["balance_point_deg"] if balance_point_deg is None else balance_point_deg
        if not np.all(np.abs(np.asarray(bp, float)) < floor):  # NaN fails too
            raise SimConfigError(f"balance point {bp!r} deg: must be inside the floor contact "
                                 f"(plant_sim.floor_contact_deg={floor}), or the robot starts "
                                 "on the floor")
        self.delta = np.broadcast_to(np.radians(np.asarray(bp, float)), (self.n,)).copy()
        # the floor is met at the body's (IMU's) pitch +-floor: state pitch = body pitch - delta
        self.lim = np.ascontiguousarray(np.stack([-self.floor - self.delta,
                                                  self.floor - self.delta], axis=1))
        noise = sim_cfg["noise"] if noise is None else bool(noise)
        self.imu = ImuModel(sim_cfg["imu"], noise)
        if not self.imu.rate > 0:
            raise SimConfigError(f"plant_sim.imu.output_rate_hz={self.imu.rate}: must be > 0")
        self.imu_period_ns = round(NS / self.imu.rate)
        h_ns = round(self.h * NS)
        if self.imu_period_ns % h_ns:
            raise SimConfigError(f"plant_sim.imu.output_rate_hz={self.imu.rate}: its period "
                                 f"must be a whole number of the {h_ns * 1e-6:g} ms substeps "
                                 "(the IMU samples the state at a substep)")
        self.enc = EncoderModel(devices["encoder"]["counts_per_rev"])
        from twip_drivers.cores.force import FsrCurve
        self.fsr = FsrModel(FsrCurve.from_params(devices["fsr"]), sim_cfg["fsr"], noise)
        self.seed = seed
        self.psi0 = np.broadcast_to(np.radians(np.asarray(psi0_deg, float)), (self.n,)).copy()
        if np.any(np.abs(self.psi0) >= self.floor):
            raise SimConfigError(f"initial pitch psi0_deg={psi0_deg}: at or beyond the floor "
                                 f"(plant_sim.floor_contact_deg={floor})")
        self.parallel = uses_parallel(self.n) if parallel is None else parallel
        self._advance = kernel(self.parallel)
        self.reset()
        self._warm_up()

    def _warm_up(self) -> None:
        """Load the compiled kernel now (numba's on-disk cache, or a compile the first time):
        done at the first apply_and_advance it delayed sample 1 of a realtime run by tens of
        ms. On dummy plants (``_kernel.load``); this plant's state is untouched."""
        load_kernel(self.parallel)

    def reset(self) -> None:
        self.X = np.zeros((self.n, M.N_STATES))
        self.X[:, M.PSI] = self.psi0 - self.delta
        self.noise = NoiseStream(self.seed)
        self.snap = self.X.copy()
        self._nosnap = self.X.copy()
        # one plant: a float (the offline run's and the node's fast path), else (N,)
        self.snap_prev_v = self.snap.item(M.V) if self.batch is None else self.snap[:, M.V].copy()
        # the IMU's ticks (100 Hz) fall 20 and 30 ms apart at 40 Hz sampling: its forward
        # acceleration is the speed change over the time between the two snapshots, not dt
        self.snap_t = 0.0  # s, the time of the held snapshot (the initial state at 0)
        self.snap_interval = self.dt  # s, since the snapshot before it
        # the IMU reading of the held snapshot, read (noise, quantization) once: a control rate
        # above the IMU's output rate samples the same output again, not new noise on it
        self._imu_held = None
        self._in = np.zeros((self.n, 8))
        self._in0 = self._in[0]  # one plant: its row (inputs and command)
        self._cmd1 = (0.0, 0.0)  # one plant: the command applied last (V_l, V_r), clamped
        self._x1 = None  # the one-plant state as a list, cached for the current sample
        self.k = 0
        z = np.zeros(self.n)
        self.hands = (z, z.copy())
        if self.batch is None:  # Python-float copies for the one-plant fast path
            self._delta1 = float(self.delta[0])
            self._bias1 = self.noise.bias.tolist()
            self._off1 = self.noise.enc_offset.tolist()
            self._r1 = float(self.p.r)
            self._g1 = float(self.p.g)
            self._hw1 = float(self.p.W) / 2.0
            self._d1 = float(self.p.d_handrail)
            self._hands1 = (0.0, 0.0)

    def _vec(self, v):
        return np.broadcast_to(np.asarray(v, float), (self.n,))

    def _out(self, a):
        """A float (one plant) or a copy (batch: a column of the state is a view, and a Truth
        kept past apply_and_advance read the next sample's s, v and phi)."""
        if self.batch is None:
            return float(np.asarray(a, float).reshape(-1)[0])
        return np.array(a, float)

    # ------------------------------------------------------------------ inputs
    def set_inputs(self, hand_l=0.0, hand_r=0.0, push_n=0.0, push_height_m=0.0) -> None:
        """The user's grip forces (N, forward push positive) and an external horizontal push
        (N at a height m above the axle along the body), held until changed."""
        if self.batch is None:
            hl, hr, pf, ph = float(hand_l), float(hand_r), float(push_n), float(push_height_m)
            if not math.isfinite(hl + hr + pf + ph):
                raise SimConfigError(f"plant inputs ({hand_l!r}, {hand_r!r}, {push_n!r}, "
                                     f"{push_height_m!r}) are not all finite")
            self._hands1 = (hl, hr)
            IN = self._in0
            k = self.push_fraction
            IN[4], IN[5], IN[6], IN[7] = k * (hl + hr), k * (hr - hl) * self._d1, pf, ph
            return
        for name, v in (("hand_l", hand_l), ("hand_r", hand_r), ("push_n", push_n),
                        ("push_height_m", push_height_m)):
            if not np.all(np.isfinite(v)):
                raise SimConfigError(f"plant input {name}={v!r} is not finite")
        hl, hr = self._vec(hand_l), self._vec(hand_r)
        self.hands = (hl, hr)
        k = self.push_fraction
        self._in[:, 4] = k * (hl + hr)
        self._in[:, 5] = k * (hr - hl) * self._vec(self.p.d_handrail)
        self._in[:, 6] = self._vec(push_n)
        self._in[:, 7] = self._vec(push_height_m)

    # ------------------------------------------------------------------ sampling
    def sample(self, k: int) -> DeviceReadings:
        """Device readings of sample k (must be the current sample), stamped k * T_s."""
        if k != self.k:
            raise SimConfigError(f"sample({k}) but the plant is at sample {self.k}")
        if self.batch is None:
            return self._sample1(k)
        n = self.noise.next()
        if self._imu_held is None:  # a new IMU output since the last sample
            sn = self.snap
            psi_i = sn[:, M.PSI] + self.delta
            acc = (sn[:, M.V] - self.snap_prev_v) / self.snap_interval
            self._imu_held = self.imu.read(psi_i, sn[:, M.PHI], sn[:, M.DPSI], sn[:, M.DPHI],
                                           acc, n[:, :5], self.noise.bias, self.p.g, sn[:, M.V])
        psi_q, phi_q, gyro, accel = self._imu_held
        outs = M.outputs(self.p, self.X)
        cl, cr = self.enc.read(outs["enc_l"], outs["enc_r"], self.noise.enc_offset)
        fl, fr = self.fsr.read(self.hands[0], self.hands[1], n[:, 5:9])
        return DeviceReadings(int(k) * self.period_ns, _quat_batch(psi_q, phi_q), gyro, accel,
                              (cl, cr), (fl, fr))

    def _sample1(self, k: int) -> DeviceReadings:
        """One plant with Python floats (the fast path of the offline run and the node)."""
        n = self.noise.next()
        s_, psi_, phi_, v_, dpsi_, dphi_ = self.snap[0, :6].tolist()  # S, PSI, PHI, V, DPSI, DPHI
        x = self._x1 if self._x1 is not None else self.X[0].tolist()
        self._x1 = x
        if self._imu_held is None:  # a new IMU output since the last sample
            acc = (v_ - self.snap_prev_v) / self.snap_interval
            self._imu_held = self.imu.read1(psi_ + self._delta1, phi_, dpsi_, dphi_, acc, n,
                                            self._bias1, self._g1, v_)
        psi_q, phi_q, gyro, accel = self._imu_held
        r, hw = self._r1, self._hw1
        s, psi, phi = x[0], x[1], x[2]
        enc_l = (s - hw * phi) / r - psi
        enc_r = (s + hw * phi) / r - psi
        cl, cr = self.enc.read1(enc_l, enc_r, self._off1)
        fl, fr = self.fsr.read1(self._hands1[0], self._hands1[1], n[5:9])
        return _new(DeviceReadings, (int(k) * self.period_ns, pitch_yaw_to_quat(psi_q, phi_q),
                                     gyro, accel, (cl, cr), (fl, fr)))

    def truth(self) -> Truth:
        x = self.X
        if self.batch is None:
            v = self._x1 if self._x1 is not None else x[0].tolist()
            self._x1 = v
            return _new(Truth, (self.k * self.dt, v[M.PSI] + self._delta1, v[M.DPSI], v[M.PHI],
                                v[M.DPHI], v[M.S], v[M.V], v[M.X], v[M.Y], v[M.I_L], v[M.I_R]))
        return Truth(self.k * self.dt, *(self._out(a) for a in (
            x[:, M.PSI] + self.delta, x[:, M.DPSI], x[:, M.PHI], x[:, M.DPHI], x[:, M.S],
            x[:, M.V], x[:, M.X], x[:, M.Y], x[:, M.I_L], x[:, M.I_R])))

    # ------------------------------------------------------------------ actuation
    def apply_and_advance(self, v_left, v_right, delay_s: Optional[float] = None) -> None:
        """Apply (V_l, V_r) at t_k + actuation_delay (clamped to the driver limit) and integrate
        the model to t_k+1; the previous command acts until then.

        ``delay_s``: this sample's delay instead of actuation_delay_s, in [0, T] (plant_sim's
        realtime mode: the command's measured arrival)."""
        delay = self.delay
        if delay_s is not None:
            delay = float(delay_s)
            if not 0.0 <= delay <= self.dt:
                raise SimConfigError(f"delay_s={delay_s!r}: outside [0, {self.dt:g}] s "
                                     "(0 .. one control period)")
        IN = self._in
        vm = self.v_max
        one = self.batch is None
        if one:
            vl, vr = float(v_left), float(v_right)
            if not (math.isfinite(vl) and math.isfinite(vr)):
                raise SimConfigError(f"motor command ({v_left!r}, {v_right!r}) is not finite")
            # row 0 of IN as a 1-d view and the held command as floats: no 2-d item reads
            IN0 = self._in0
            IN0[0], IN0[1] = self._cmd1
            vl = -vm if vl < -vm else (vm if vl > vm else vl)
            vr = -vm if vr < -vm else (vm if vr > vm else vr)
            IN0[2], IN0[3] = self._cmd1 = (vl, vr)
        else:
            vl, vr = self._vec(v_left), self._vec(v_right)
            if not (np.all(np.isfinite(vl)) and np.all(np.isfinite(vr))):
                raise SimConfigError("motor command is not finite")
            IN[:, 0:2] = IN[:, 2:4]
            IN[:, 2] = np.clip(vl, -vm, vm)
            IN[:, 3] = np.clip(vr, -vm, vm)
        t0 = self.k * self.period_ns
        tick = ((t0 + self.period_ns) // self.imu_period_ns) * self.imu_period_ns
        snap_at = round((tick - t0) / (self.h * NS)) if tick > t0 else -1
        if snap_at >= 0:
            self.snap_prev_v = self.snap.item(M.V) if one else self.snap[:, M.V].copy()
            t_snap = self.k * self.dt + snap_at * self.h
            self.snap_interval, self.snap_t = t_snap - self.snap_t, t_snap
            self._imu_held = None
            snap = self.snap  # overwritten in place by the kernel
        else:
            snap = self._nosnap
        self._advance(self.X, self.C, IN, self.lim, self.h, self.n_sub, delay, snap_at, snap)
        self._x1 = None
        self.k += 1
        if one:
            if not math.isfinite(self.X.item(M.PSI)):
                raise FloatingPointError(f"plant state became non-finite at sample {self.k}")
        # a batch keeps running: a plant that diverged is reported by the caller (sweep)


def _quat_batch(psi, phi):
    from twip_drivers.cores.imu import pitch_yaw_to_quat_batch
    return pitch_yaw_to_quat_batch(psi, phi)
