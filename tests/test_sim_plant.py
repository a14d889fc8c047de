"""PlantSimCore: compiled model twin, seeded sensors, actuation delay, balance point, hands."""
import math

import numpy as np
import pytest

from twip_control.cores import config as CC
from twip_drivers.cores.force import ForceConverter
from twip_drivers.cores.imu import ImuConverter
from twip_sim import model as M
from twip_sim._cfg import SimConfigError, load_sim_config
from twip_sim._kernel import coefficients, deriv_one
from twip_sim.params import load_plant_params
from twip_sim.plant import PlantSimCore

DT = 0.025


@pytest.fixture(scope="module")
def env():
    return load_plant_params("paper"), load_sim_config(), CC.load_control_config()


def make(env, **kw):
    p, scfg, cfg = env
    over = kw.pop("sim", {})
    s = dict(scfg, **over)
    return PlantSimCore(p, s, cfg["cascade"]["devices"], DT, **kw)


def test_compiled_model_equals_the_numpy_model(env):
    p = env[0]
    mdl = M.Model(p)
    c = coefficients(mdl, 1)[0]
    rng = np.random.default_rng(0)
    for _ in range(20):
        x = rng.standard_normal(10)
        u = rng.standard_normal(6)
        a = mdl.deriv(x, *u)
        b = deriv_one(x, c, *u)
        np.testing.assert_allclose(b, a, rtol=1e-12, atol=1e-12)


def test_seeded_and_deterministic(env):
    def readings(seed):
        pl = make(env, seed=seed, psi0_deg=1.0, balance_point_deg=1.0)
        out = []
        for k in range(20):
            pl.set_inputs(5.0, 4.0)
            out.append(pl.sample(k))
            pl.apply_and_advance(0.0, 0.0)
        return out
    a, b, c = readings(5), readings(5), readings(6)
    assert a == b
    assert a != c


def test_quantization_and_ranges(env):
    pl = make(env, psi0_deg=-9.5, balance_point_deg=0.3)
    conv = ImuConverter(0.0)
    lsb = math.radians(1 / 16)
    for k in range(10):
        d = pl.sample(k)
        s = conv.step(d.imu_orientation, d.imu_angular_velocity)
        assert abs(s.psi / lsb - round(s.psi / lsb)) < 1e-6  # 1/16 deg steps
        assert abs(d.imu_angular_velocity[1] / math.radians(1 / 16)
                   - round(d.imu_angular_velocity[1] / math.radians(1 / 16))) < 1e-6
        for c in d.encoder_counts:
            assert c == int(c) and 0 <= c < 4096
        pl.apply_and_advance(1.0, 1.0)


def test_actuation_delay(env):
    """A command is applied at t_k + delay: with delay = one period nothing acts in the first."""
    cur = {}
    for delay in (0.0, 0.003, 0.025):
        pl = make(env, psi0_deg=0.0, balance_point_deg=0.0, noise=False,
                  sim={"actuation_delay_s": delay})
        pl.sample(0)
        pl.apply_and_advance(2.0, 2.0)
        t = pl.truth()
        cur[delay] = (t.i_l, t.v / 0.1524 - t.dpsi)  # current, wheel rate relative to body
    assert cur[0.025] == (0.0, 0.0)
    assert cur[0.0][1] > cur[0.003][1] > 0.0  # 25 ms vs 22 ms of torque
    assert cur[0.003][0] > 0.0
    with pytest.raises(SimConfigError, match="actuation_delay_s"):
        make(env, sim={"actuation_delay_s": 0.03})


def test_sim_config_refuses_bools_for_numbers_mappings_for_values_and_a_floor_balance_point(env):
    # True read as 1: motor_voltage_limit_v: true was a 1 V clamp (a reviewer's finding)
    for over, words in (({"motor_voltage_limit_v": True}, "motor_voltage_limit_v=True"),
                        ({"actuation_delay_s": {"a": 1}}, "actuation_delay_s"),
                        ({"imu": 3.0}, "plant_sim.imu=3.0")):
        with pytest.raises(SimConfigError, match=words.replace(".", r"\.")):
            load_sim_config(overrides=over)
    with pytest.raises(SimConfigError, match=r"plant_sim\.imu\.output_rate_hz=True"):
        make(env, sim={"imu": dict(env[1]["imu"], output_rate_hz=True)})  # checked by the model
    for bp in (85.0, -100.0, math.nan):  # beyond the floor contact (80 deg): on the floor
        with pytest.raises(SimConfigError, match="balance point"):
            make(env, balance_point_deg=bp)
    assert make(env, balance_point_deg=29.0).delta[0] == pytest.approx(math.radians(29.0))


def test_a_per_sample_delay_acts_like_that_actuation_delay(env):
    """apply_and_advance(..., delay_s=d) (plant_sim's realtime arrival) integrates exactly as a
    plant configured with actuation_delay_s = d; outside [0, T] it is refused, naming it."""
    fixed = make(env, psi0_deg=-3.0, noise=False, sim={"actuation_delay_s": 0.0071})
    per_sample = make(env, psi0_deg=-3.0, noise=False)
    assert per_sample.delay != 0.0071
    for k, v in enumerate((2.0, -1.5, 3.0, 0.5)):
        fixed.sample(k)
        per_sample.sample(k)
        fixed.apply_and_advance(v, v)
        per_sample.apply_and_advance(v, v, delay_s=0.0071)
        assert fixed.truth() == per_sample.truth()
    for bad in (-1e-4, 0.0251):
        with pytest.raises(SimConfigError, match=f"delay_s={bad!r}"):
            per_sample.apply_and_advance(0.0, 0.0, delay_s=bad)


def test_balance_point_is_the_static_equilibrium(env):
    """psi_imu = psi_model + delta: at psi_imu = delta with no voltage the robot stays upright;
    at psi_imu = 0 its centre of mass is behind the axle and it falls backwards."""
    for psi0, falls in ((1.0, False), (0.0, True)):
        pl = make(env, psi0_deg=psi0, balance_point_deg=1.0, noise=False)
        for k in range(40):
            pl.sample(k)
            pl.apply_and_advance(0.0, 0.0)
        psi = math.degrees(pl.truth().psi)
        if falls:
            assert psi < -1.0
        else:
            assert psi == pytest.approx(1.0, abs=1e-9)


def test_hands_enter_the_fsr_and_push_the_body(env):
    p, scfg, cfg = env
    fc = ForceConverter.from_params(cfg["force_driver"]["devices"]["fsr"])
    pl = make(env, psi0_deg=1.0, balance_point_deg=1.0, noise=False)
    pl.set_inputs(7.5, 3.0)
    d = pl.sample(0)
    f_l, f_r = fc.step(*d.handrail_adc)
    assert f_l == pytest.approx(7.5, rel=0.01) and f_r == pytest.approx(3.0, rel=0.01)
    for k in range(20):
        pl.apply_and_advance(0.0, 0.0)
        pl.sample(k + 1)
    t = pl.truth()
    assert t.v > 0.0  # pushed forward (no controller)
    assert t.dphi < 0.0  # F_l > F_r twists it clockwise (Eq. 33 sign)
    with pytest.raises(SimConfigError, match="not all finite"):
        pl.set_inputs(float("nan"), 0.0)


@pytest.mark.parametrize("psi0_deg,bp_deg", [(20.0, 0.0), (-20.0, 1.0), (30.0, -2.0)])
def test_a_fallen_body_rests_on_the_floor(env, psi0_deg, bp_deg):
    """Motors off (0 V) from a tilt: the body falls and lies at +-floor_contact_deg (body pitch,
    with the balance point offset) instead of swinging through the floor, and the robot comes
    to rest there: gravity, held by the floor, no longer drives the wheels."""
    floor = 70.0
    pl = make(env, sim={"floor_contact_deg": floor}, psi0_deg=psi0_deg,
              balance_point_deg=bp_deg, noise=False)
    side = math.copysign(1.0, psi0_deg)
    seen = []
    for _ in range(120):  # 3 s: it falls within ~1 s
        pl.apply_and_advance(0.0, 0.0)
        seen.append(math.degrees(pl.truth().psi))
    assert side * max(seen, key=lambda a: side * a) == pytest.approx(floor, abs=1e-9)
    assert all(abs(a) <= floor + 1e-9 for a in seen)
    assert math.degrees(pl.truth().psi) == pytest.approx(side * floor, abs=1e-9)
    assert pl.truth().dpsi == 0.0
    s3 = pl.truth().s
    for _ in range(80):  # 2 s more on the floor: still (was 0.06 m/s for ever, with a bare clamp)
        pl.apply_and_advance(0.0, 0.0)
    assert abs(pl.truth().v) < 1e-5 and abs(pl.truth().s - s3) < 1e-4, (pl.truth().v,
                                                                         pl.truth().s - s3)


def test_floor_contact_angle_is_checked(env):
    for bad in (0.0, 90.0):  # 90: the IMU's Euler yaw is undefined there
        with pytest.raises(SimConfigError, match=f"floor_contact_deg={bad}"):
            make(env, sim={"floor_contact_deg": bad})
    with pytest.raises(SimConfigError, match="psi0_deg=85.0"):
        make(env, psi0_deg=85.0)  # a start beyond the floor (default 80 deg)


def test_a_body_exactly_on_the_floor_moving_into_it_is_stopped(env):
    """The edge a substep can end on: pitch exactly at the floor, rate into it (review finding:
    it used to keep its rate for ever while the floor froze the pitch)."""
    pl = make(env, sim={"floor_contact_deg": 70.0}, balance_point_deg=1.0, noise=False)
    pl.X[0, M.PSI] = math.radians(70.0) - pl.delta[0]
    pl.X[0, M.DPSI] = 1.0
    pl._x1 = None
    for _ in range(40):
        pl.apply_and_advance(0.0, 0.0)
    tr = pl.truth()
    assert math.degrees(tr.psi) == pytest.approx(70.0, abs=1e-9) and tr.dpsi == 0.0
    assert abs(tr.v) < 1e-3, tr.v


def test_the_forward_acceleration_is_over_the_time_between_imu_ticks(env):
    """At 40 Hz sampling the IMU's 100 Hz ticks are 20 and 30 ms apart: the accelerometer's
    forward component is the speed change over that interval (dividing by the 25 ms period read
    0.8x and 1.2x the true value in turn). Checked against the same motion (constant 2 V from
    sample 0, so the control period does not change it) sampled every 10 ms."""
    def run(dt, n):
        p, scfg, cfg = env
        pl = PlantSimCore(p, dict(scfg, noise=False), cfg["cascade"]["devices"], dt,
                          psi0_deg=0.0, balance_point_deg=0.0)
        out = []
        for k in range(n):
            out.append((pl.sample(k), pl.truth()))
            pl.apply_and_advance(2.0, 2.0, delay_s=0.0)
        return out
    ref = {round(tr.t * 1000): tr.v for _, tr in run(0.01, 31)}  # ms -> true v
    # the snapshots the plant holds: the last 10 ms IMU tick of each 25 ms period (0: the start)
    ticks = [0, 20, 50, 70, 100, 120, 150, 170, 200]
    conv = ImuConverter(0.0)
    for k, (d, _) in enumerate(run(DT, 9)):
        if k == 0:
            continue
        t_ms = 25 * k
        new = [t for t in ticks if t <= t_ms][-1]  # the snapshot held at sample k
        prev = ticks[ticks.index(new) - 1]
        psi = conv.step(d.imu_orientation, d.imu_angular_velocity).psi
        ax, _, az = d.imu_linear_acceleration
        a_fwd = math.cos(psi) * ax + math.sin(psi) * az
        want = (ref[new] - ref[prev]) / ((new - prev) / 1000.0)
        assert a_fwd == pytest.approx(want, abs=0.02), (k, new, prev, a_fwd, want)


@pytest.mark.parametrize("over, words", [
    ({"integration_rate_hz": 40.0}, "integration_rate_hz=40.0: below the 1000 Hz"),
    ({"imu": {"output_rate_hz": 0.0}}, "output_rate_hz=0.0: must be > 0"),
    ({"imu": {"output_rate_hz": 300.0}}, "output_rate_hz=300.0: its period must be a whole"),
    ({"imu": {"gyro_lsb_dps": 0.0}}, "imu.gyro_lsb_dps=0.0: must be > 0 (a quantization step"),
    ({"imu": {"angle_lsb_deg": 0.0}}, "imu.angle_lsb_deg=0.0: must be > 0"),
])
def test_integration_and_imu_rates_are_checked(env, over, words):
    scfg = env[1]
    if "imu" in over:
        over = {"imu": dict(scfg["imu"], **over["imu"])}
    with pytest.raises(SimConfigError, match=words.replace("(", r"\(")):
        make(env, sim=over)


def test_above_the_imu_rate_a_held_output_is_read_again_not_re_noised(env):
    """At 200 Hz sampling the 100 Hz IMU output is new every other sample: the samples between
    repeat it exactly (it used to get fresh noise on the old snapshot); encoders stay fresh."""
    p, scfg, cfg = env
    pl = PlantSimCore(p, scfg, cfg["cascade"]["devices"], 0.005, seed=3, psi0_deg=2.0)
    rd = []
    for k in range(8):
        rd.append(pl.sample(k))
        pl.apply_and_advance(1.0, 1.0)
    imu = [(d.imu_orientation, d.imu_angular_velocity, d.imu_linear_acceleration) for d in rd]
    # the snapshots: the initial state (samples 0, 1), then 10, 20, 30 ms (2-3, 4-5, 6-7)
    assert imu[0] == imu[1] and imu[2] == imu[3] and imu[4] == imu[5] and imu[6] == imu[7]
    assert len({repr(x) for x in imu[::2]}) == 4
    enc = [d.encoder_counts for d in rd]
    assert enc[2] != enc[3] or enc[4] != enc[5]  # the MCU samples every period


def test_the_accelerometer_has_the_centripetal_term_and_clips_at_the_fusion_range(env):
    from twip_sim.sensors import ACCEL_RANGE_MPS2, ImuModel
    imu = ImuModel(env[1]["imu"], noise=False)
    z5, z3 = [0.0] * 5, [0.0] * 3
    one = imu.read1(0.0, 0.0, 0.0, 0.5, 0.0, z5, z3, 9.81, v=0.4)[3]
    assert one == pytest.approx((0.0, 0.2, 9.81), abs=1e-12)  # v dphi to the left, +y
    hard = imu.read1(0.0, 0.0, 0.0, 0.0, 100.0, z5, z3, 9.81, v=0.0)[3]
    assert hard[0] == ACCEL_RANGE_MPS2 == pytest.approx(39.2266)  # +-4 g in NDOF
    many = imu.read(np.zeros(2), np.zeros(2), np.zeros(2), np.array([0.5, 0.0]),
                    np.array([0.0, 100.0]), np.zeros((2, 5)), np.zeros((2, 3)), 9.81,
                    np.array([0.4, 0.0]))[3]
    assert [float(a[0]) for a in many] == pytest.approx(list(one), abs=1e-12)
    assert [float(a[1]) for a in many] == pytest.approx(list(hard), abs=1e-12)


def test_an_open_fsr_reads_adc_noise_which_the_driver_floors_to_zero(env):
    """No hand: the FSR is open (0 V), but the ADC's noise is there (it read exactly 0 counts,
    so the driver's min_counts floor was never exercised in simulation)."""
    from twip_drivers.cores.force import FsrCurve
    from twip_sim.sensors import FsrModel
    p, scfg, cfg = env
    fsr_cfg = cfg["force_driver"]["devices"]["fsr"]
    model = FsrModel(FsrCurve.from_params(fsr_cfg), scfg["fsr"], noise=True)
    fc = ForceConverter.from_params(fsr_cfg)
    n = np.random.default_rng(7).standard_normal((2000, 4))
    one = [model.read1(0.0, 0.0, row) for row in n.tolist()]
    counts = np.array(one)
    assert 0.2 < np.mean(counts > 0) < 0.6  # rounding of N(0, 2 counts), clipped at 0
    # the 8-count floor is 4 sigma: almost every reading is 0 N, the rest a few mN (no walk:
    # Eq. 32 needs 2 N on both grips, a turn 0.3 N)
    forces = np.array([fc.step(*c) for c in one])
    below = counts < fc.curve.min_counts
    assert np.all(forces[below] == 0.0) and np.mean(~below) < 1e-3
    assert np.all(forces[~below] < 0.01)
    batch = model.read(np.zeros(2000), np.zeros(2000), n)  # the batch path, same numbers
    assert np.array_equal(np.stack(batch, axis=1), counts)


@pytest.mark.parametrize("fraction", [-0.1, 1.5, 5.0])
def test_a_hand_push_fraction_outside_0_1_is_refused_naming_it(env, fraction):
    with pytest.raises(SimConfigError, match=rf"plant_sim.hand_push_fraction={fraction}: must "
                                             r"be in \[0, 1\]"):
        make(env, sim={"hand_push_fraction": fraction})
    make(env, sim={"hand_push_fraction": 1.0})  # the bound itself is accepted


@pytest.mark.parametrize("stop", ["end_of_run", "sigint_mid_run"])
def test_plant_sim_stamps_every_diagnostics_report_on_sim_time(tmp_path, stop):
    """plant_sim runs on the wall clock (it owns sim time, use_sim_time false): its last
    /diagnostics (after on_shutdown, published without a stamp) must still be stamped with sim
    time, t_k of its current sample, or every recorded bag holds one wall-clock stamp and
    `twip replay --timing stamp` refuses it ("2 time bases"). A real plant_sim process over
    real DDS; this test answers each sample's device readings with a motor command."""
    import os
    import signal
    import subprocess
    import sys
    import time

    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from twip_msgs_py import contract
    from twip_msgs_py import convert as cv
    from twip_msgs_py.qos import qos_profile

    n_run = 8 if stop == "end_of_run" else 400  # samples of 25 ms
    pf = tmp_path / "plant_sim.yaml"
    pf.write_text("plant_sim:\n  ros__parameters:\n    wait_for: ''\n    scenario: balance\n"
                  f"    duration_s: {n_run * DT}\n")
    proc = subprocess.Popen([sys.executable, "-m", "twip_sim.nodes.plant_sim", "--ros-args",
                             "--params-file", str(pf)], env=dict(os.environ),
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    stamps, samples = [], []
    try:
        node = rclpy.create_node("plant_sim_stamp_probe", context=ctx)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        tc = contract.topic("device_motor_cmd")
        cmd = node.create_publisher(tc.msg_class(), tc.name, qos_profile(tc))

        def on_imu(m):
            k_stamp = cv.stamp_to_ns(m.header.stamp)
            samples.append(k_stamp)
            cmd.publish(cv.motor_cmd_to_msg(k_stamp, 0.0, 0.0))
        for key in ("device_imu", "device_encoders", "device_handrail"):
            t = contract.topic(key)
            node.create_subscription(t.msg_class(), t.name,
                                     on_imu if key == "device_imu" else (lambda m: None),
                                     qos_profile(t))
        td = contract.topic("diagnostics")

        def on_diag(m):
            if any(st.name == "plant_sim" for st in m.status):
                stamps.append(cv.stamp_to_ns(m.header.stamp))
        node.create_subscription(td.msg_class(), td.name, on_diag, qos_profile(td))
        deadline = time.monotonic() + 60.0
        while proc.poll() is None:
            assert time.monotonic() < deadline, "plant_sim did not finish"
            ex.spin_once(timeout_sec=0.02)
            if stop == "sigint_mid_run" and len(samples) >= 20:
                os.killpg(proc.pid, signal.SIGINT)
                stop = "sent"
        for _ in range(20):  # the last report may still be in flight
            ex.spin_once(timeout_sec=0.02)
        out = proc.stdout.read()
        assert proc.returncode == 0, out
    finally:
        rclpy.shutdown(context=ctx)
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    period = cv.period_to_ns(DT)
    assert samples and stamps, out
    assert 0 < max(stamps) <= max(samples) + period, (stamps, samples)  # no wall-clock stamp
    # the final report: the sample plant_sim stood at (t_n after a complete run)
    assert stamps[-1] >= samples[-1], (stamps, samples)
    if stop == "end_of_run":
        assert stamps[-1] == len(set(samples)) * period, (stamps, samples)


def test_the_kernel_cache_check_tells_a_loaded_kernel_from_a_stale_one(monkeypatch):
    """plant_sim, make setup and `twip sweep` announce a compile only when numba's cache lacks
    the kernel (``_kernel.is_cached``, reading numba's cache index through a private attribute).
    After a load the cache holds it: True, not None (None would mean numba changed and the
    announcement went silent); with the source's stamp changed (an edited _kernel.py) the index
    no longer matches: False."""
    from twip_sim import _kernel
    _kernel.load(parallel=False)
    assert _kernel.is_cached(parallel=False) is True
    monkeypatch.setattr(_kernel.advance._cache._cache_file, "_source_stamp", b"edited")
    assert _kernel.is_cached(parallel=False) is False


def test_the_kernel_load_compiles_the_version_the_plant_calls():
    """``_kernel.load`` warms the kernel up on dummy arrays: their types must be those of
    PlantSimCore's own call, or the first step would compile a second version (1-3 s) in the
    middle of a run."""
    from twip_sim import _kernel, offline
    sc, st, _ = offline.build("position_hold")
    st.plant.apply_and_advance(0.0, 0.0)
    assert len(_kernel.advance.signatures) == 1, _kernel.advance.signatures
