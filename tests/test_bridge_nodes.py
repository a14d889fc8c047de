"""The emulated-device path as real processes over real DDS and real ptys.

device_emulator (its /device/* remapped to /emu/device/*), imu_bridge and mcu_bridge run as
processes under sim time. The test stands in for plant_sim on /emu/device/* and /clock, and for
the drivers and the mixer on /device/*: per sample it publishes /clock and the plant's readings,
waits for the bridges' /device/* readings of that stamp (values exact: the readings are on the
BNO055's 1/16 deg grid), answers with a motor command and waits for it on the remapped topic
(1 mV resolution of the MCU protocol). Then: garbage and corrupted frames on the MCU line are
counted (CRC failures in /diagnostics) and the stream goes on; the MCU and the BNO055 are
unplugged and replugged and the same bridge processes reconnect; no motor command for 100 ms
of (sim) time makes the bridge send zero volts, enable clear, and a refused command never
reaches the MCU.
"""
import math
import os
import pathlib
import signal
import subprocess
import sys
import time

import pytest

from twip_bringup import launcher as L

T_NS = 25_000_000
DEG16 = math.radians(1.0 / 16.0)  # BNO055 Euler LSB (UNIT_SEL degrees)
DPS16 = math.radians(1.0 / 16.0)  # gyro LSB in rad/s (16 LSB per dps)
REMAP = ("device_imu", "device_encoders", "device_handrail", "device_motor_cmd")


def _spawn(module, *args):
    return subprocess.Popen([sys.executable, "-m", module, "--ros-args",
                             "-p", "use_sim_time:=true", "-p", "diagnostics_period:=0.05",
                             *args], env=dict(os.environ),
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)


def test_emulated_device_graph_balances_like_the_simulated_one(tmp_path):
    """plant_sim behind device_emulator, the serial bridges and the unchanged graph, lockstep:
    every sample's command arrives (no missed deadline), and the run follows the offline
    simulator (= the simulated graph) up to the MCU protocol's 1 mV command resolution."""
    import numpy as np

    from twip_drivers import emulated_graph as E
    from twip_sim import offline
    from twip_sim.nodes.plant_sim import get_scenario

    specs = list(L.GRAPH) + [L.NodeSpec(*n) for n in E.NODES]
    over = L.scenario_overrides("walk_assist", "lockstep", 0, str(tmp_path / "run"), 2.0,
                                extra_wait=E.NAMES)
    over.update(E.overrides(str(tmp_path / "dev"), "lockstep"))
    ofile = L.write_overrides(tmp_path / "params_run.yaml", over, specs)
    files = L.param_files() + [str(pathlib.Path(L.param_files()[0]).with_name(E.PARAM_FILE))]
    graph = L.Graph(specs, lambda sp: L.node_argv(sp, files + [ofile]) + E.remap_args(sp.name),
                    log=lambda line: None, log_dir=tmp_path / "logs")
    with graph:
        graph.wait_in_graph([sp.name for sp in specs], timeout=60)
        graph.wait_exit("plant_sim", timeout=90)
        codes = graph.stop()
    assert all(c == 0 for c in codes.values()), (codes, (tmp_path / "logs").iterdir())
    rec, info = L.load_record(tmp_path / "run.npz")
    off = offline.run(get_scenario("walk_assist", 2.0), seed=0).rec
    assert info["missed_deadlines"] == 0 and len(rec["t"]) == len(off["t"]) == 81
    # sample 0: the mixer's command, rounded to the MCU's 1 mV, is what the plant applied
    assert rec["v_left"][0] == pytest.approx(round(off["v_left"][0], 3), abs=1e-12)
    for key, tol in (("v_left", 0.05), ("v_right", 0.05), ("psi", math.radians(0.2)),
                     ("p", 0.005)):
        diff = float(np.max(np.abs(rec[key] - off[key])))
        assert diff <= tol, f"{key}: max abs difference {diff} from the simulated run"
    log = (tmp_path / "logs" / "mcu_bridge.log").read_text()
    # every frame read once, none corrupted (a serial error may come at shutdown: the emulator
    # closing its ptys first)
    assert "readings 81," in log and "crc_errors 0" in log, log


def test_robot_mode_system_time_grid_stamps_and_wall_clock_watchdog(tmp_path):
    """The bridges as on the robot: no sim time, F's emulators streaming on their own (the MCU
    every 25 ms), stamp_source clock. Readings arrive at the control rate stamped on the grid
    k * T; a motor command reaches the MCU; 100 ms without one: zero volts, enable clear."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from twip_drivers.emulators.bno055 import BodyState, Bno055Emulator
    from twip_drivers.emulators.mcu import McuEmulator, McuInputs
    from twip_msgs_py import contract
    from twip_msgs_py import convert as cv
    from twip_msgs_py.qos import qos_profile

    pitch = 40 * DEG16
    imu = Bno055Emulator(lambda: BodyState(pitch, 0.0, (0.0, 0.0, 0.0)),
                         link_dir=str(tmp_path)).start()
    mcu = McuEmulator(lambda: McuInputs(1234, 567, 89, 10), period=0.025,
                      link_dir=str(tmp_path)).start()
    env = dict(os.environ)
    procs = [subprocess.Popen([sys.executable, "-m", f"twip_drivers.nodes.{m}", "--ros-args",
                               "-p", f"serial.port:={tmp_path}/{dev}", *extra], env=env,
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                              start_new_session=True)
             for m, dev, extra in (("imu_bridge", "bno055",
                                    ["-p", "serial.response_timeout_s:=0.05"]),
                                   ("mcu_bridge", "mcu", []))]
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        node = rclpy.create_node("robot_mode_probe", context=ctx)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        got = {"device_imu": [], "device_encoders": []}
        for key in got:
            t = contract.topic(key)
            node.create_subscription(t.msg_class(), t.name, lambda m, key=key: got[key].append(
                (cv.stamp_to_ns(m.header.stamp), m)), qos_profile(t))
        t = contract.topic("device_motor_cmd")
        pub = node.create_publisher(t.msg_class(), t.name, qos_profile(t))
        t0 = time.monotonic()
        while min(len(v) for v in got.values()) < 30 or pub.get_subscription_count() == 0:
            assert time.monotonic() - t0 < 30, {k: len(v) for k, v in got.items()}
            assert all(p.poll() is None for p in procs), [p.communicate()[0] for p in procs]
            ex.spin_once(timeout_sec=0.02)
        for key, msgs in got.items():
            stamps = [s for s, _ in msgs[-25:]]
            assert all(s % T_NS == 0 for s in stamps), (key, stamps)
            assert all(b > a for a, b in zip(stamps, stamps[1:])), (key, stamps)
            # the control rate: consecutive readings are one period apart (the median, so that a
            # reading late on a loaded machine, which skips a grid cell, does not decide it)
            gaps = sorted(b - a for a, b in zip(stamps, stamps[1:]))
            assert gaps[len(gaps) // 2] == T_NS, (key, stamps)
        s = cv.imu_from_msg(got["device_imu"][-1][1], key="device_imu")
        assert cv.quat_to_pitch_yaw(s.orientation)[0] == pytest.approx(pitch, abs=1e-12)
        assert tuple(got["device_encoders"][-1][1].position) == (1234.0, 567.0)
        now = node.get_clock().now().nanoseconds
        pub.publish(cv.motor_cmd_to_msg(now - now % T_NS, 1.5, -2.25))
        t0 = time.monotonic()
        while not any(c.v_left == pytest.approx(1.5) for _, c in list(mcu.commands)):
            assert time.monotonic() - t0 < 10, "the command never reached the MCU"
            ex.spin_once(timeout_sec=0.02)
        t_cmd = [t for t, c in list(mcu.commands) if c.v_left == pytest.approx(1.5)][0]
        while not any(t > t_cmd and not c.enable for t, c in list(mcu.commands)):
            assert time.monotonic() - t0 < 10, "no zero command after the timeout"
            ex.spin_once(timeout_sec=0.02)
        t_zero = min(t for t, c in list(mcu.commands) if t > t_cmd and not c.enable)
        zero = [c for t, c in list(mcu.commands) if t == t_zero][0]
        assert (zero.v_left, zero.v_right) == (0.0, 0.0)
        # 100 ms from the command's stamp (the watchdog's age counts from it), which is up to
        # a period before the command went out; at most a period late
        assert 0.1 - 0.025 - 0.005 <= t_zero - t_cmd <= 0.3, t_zero - t_cmd
    finally:
        rclpy.shutdown(context=ctx)
        for p in procs:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGINT)
        outs = [(p.communicate(timeout=20)[0], p.returncode) for p in procs]
        imu.stop()
        mcu.stop()
    for out, rc in outs:
        assert L.clean_exit(rc) and "Traceback" not in out, out


class Plant:
    """The test's node: plays plant_sim (upstream) and the drivers/mixer (downstream)."""

    def __init__(self, rclpy, ctx):
        from rclpy.executors import SingleThreadedExecutor
        from std_srvs.srv import Trigger

        from twip_msgs_py import contract
        from twip_msgs_py import convert as cv
        from twip_msgs_py.qos import qos_profile
        self.cv, self.contract, self.Trigger = cv, contract, Trigger
        self.node = rclpy.create_node("bridge_test_plant", context=ctx)
        self.ex = SingleThreadedExecutor(context=ctx)
        self.ex.add_node(self.node)

        def pub(key, name=None):
            t = contract.topic(key)
            return self.node.create_publisher(t.msg_class(), name or t.name, qos_profile(t))

        def sub(key, cb, name=None):
            t = contract.topic(key)
            return self.node.create_subscription(t.msg_class(), name or t.name, cb,
                                                 qos_profile(t))

        emu = {k: "/emu" + contract.topic(k).name for k in REMAP}
        self.pub_clock = pub("clock")
        self.pub_imu = pub("device_imu", emu["device_imu"])
        self.pub_enc = pub("device_encoders", emu["device_encoders"])
        self.pub_hand = pub("device_handrail", emu["device_handrail"])
        self.pub_cmd = pub("device_motor_cmd")
        self.imu, self.enc, self.hand, self.cmds, self.diag = {}, {}, {}, {}, {}
        self.hw_estop = []  # /safety/hardware_estop levels, in arrival order
        self.next_k = 0  # the first sample no test has published yet (stamps only go forward)
        self.replugged = False  # the unplug test ran (it configures the IMU a second time)
        self.subs = [
            sub("device_imu", lambda m: self.imu.__setitem__(*self._imu(m))),
            sub("device_encoders", lambda m: self.enc.__setitem__(
                cv.stamp_to_ns(m.header.stamp), tuple(m.position))),
            sub("device_handrail", lambda m: self.hand.__setitem__(
                cv.stamp_to_ns(m.header.stamp), tuple(m.effort))),
            sub("device_motor_cmd", lambda m: self.cmds.setdefault(
                cv.stamp_to_ns(m.header.stamp), []).append(tuple(m.effort)),
                emu["device_motor_cmd"]),
            sub("diagnostics", lambda m: self.diag.update(cv.diagnostics_from_msg(m))),
            sub("hardware_estop", lambda m: self.hw_estop.append(bool(m.data))),
        ]

    def _imu(self, m):
        cv = self.cv
        s = cv.imu_from_msg(m, key="device_imu")
        return s.stamp_ns, (cv.quat_to_pitch_yaw(s.orientation), s.angular_velocity)

    def spin(self, t=0.02):
        self.ex.spin_once(timeout_sec=t)

    def wait(self, cond, what, timeout=15.0):
        t0 = time.monotonic()
        while not cond():
            if time.monotonic() - t0 > timeout:
                raise AssertionError(f"timed out after {timeout} s waiting for {what}; "
                                     f"diagnostics: {self.diag}")
            self.spin()

    def call(self, srv, timeout=10.0):
        cli = self.node.create_client(self.Trigger, srv)
        self.wait(lambda: cli.service_is_ready(), f"service {srv}", timeout)
        fut = cli.call_async(self.Trigger.Request())
        self.wait(fut.done, f"answer of {srv}", timeout)
        self.node.destroy_client(cli)
        assert fut.result().success, fut.result().message
        return fut.result().message

    # ------------------------------------------------------------------ one plant sample
    @staticmethod
    def reading(k):
        """Plausible readings of sample k, on the BNO055's grid (exact round trip)."""
        pitch = (k % 40 - 20) * 3 * DEG16  # about +-3.7 deg
        yaw = (k * 7 % 200 - 100) * DEG16
        rates = (0.0, (k % 11 - 5) * 4 * DPS16, (k % 5 - 2) * 8 * DPS16)
        counts = (float((100 + 13 * k) % 4096), float((4000 - 9 * k) % 4096))
        adc = (float(200 + k), float(1000 + 2 * k))
        return pitch, yaw, rates, counts, adc

    def publish_sample(self, k):
        cv = self.cv
        self.next_k = max(self.next_k, k + 1)
        stamp = k * T_NS
        pitch, yaw, rates, counts, adc = self.reading(k)
        self.pub_clock.publish(cv.clock_to_msg(stamp))
        self.pub_imu.publish(cv.imu_to_msg(stamp, cv.pitch_yaw_to_quat(pitch, yaw), rates,
                                           key="device_imu"))
        self.pub_enc.publish(cv.joints_to_msg("device_encoders", stamp, position=counts))
        self.pub_hand.publish(cv.joints_to_msg("device_handrail", stamp, effort=adc))

    def check_sample(self, k):
        stamp = k * T_NS
        pitch, yaw, rates, counts, adc = self.reading(k)
        (p, y), w = self.imu[stamp]
        assert p == pytest.approx(pitch, abs=1e-12) and y == pytest.approx(yaw, abs=1e-12)
        assert w == pytest.approx(rates, abs=1e-12)
        assert self.enc[stamp] == counts and self.hand[stamp] == adc

    def command(self, k, v_l, v_r, stamp=None):
        self.pub_cmd.publish(self.cv.motor_cmd_to_msg(k * T_NS if stamp is None else stamp,
                                                      v_l, v_r))


@pytest.fixture(scope="module")
def graph(tmp_path_factory):
    import rclpy
    link = str(tmp_path_factory.mktemp("dev"))
    remap = []
    for k in REMAP:
        from twip_msgs_py import contract
        name = contract.topic(k).name
        remap += ["-r", f"{name}:=/emu{name}"]
    procs = {
        "device_emulator": _spawn("twip_drivers.nodes.device_emulator", *remap,
                                  "-p", f"link_dir:={link}", "-p", "imu_hold_s:=0.03"),
        "imu_bridge": _spawn("twip_drivers.nodes.imu_bridge",
                             "-p", f"serial.port:={link}/bno055",
                             "-p", "serial.response_timeout_s:=0.06",
                             "-p", "serial.read_budget_s:=0.2",
                             "-p", "serial.reopen_interval_s:=0.05"),
        "mcu_bridge": _spawn("twip_drivers.nodes.mcu_bridge", "-p", f"serial.port:={link}/mcu",
                             "-p", "stamp_source:=mcu_time",
                             "-p", "serial.reopen_interval_s:=0.05",
                             "-p", "serial.max_silence_s:=5.0"),
    }
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    plant = Plant(rclpy, ctx)
    plant.link = link
    try:
        plant.wait(lambda: all(plant.diag.get(n, {}).get("ready") == "1" for n in procs),
                   "every node to report ready (endpoints matched, ports open)", 30.0)
        yield plant
    finally:
        rclpy.shutdown(context=ctx)
        outs = {}
        for name, p in procs.items():
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGINT)
        for name, p in procs.items():
            outs[name] = (p.communicate(timeout=20)[0], p.returncode)
        for name, (out, rc) in outs.items():
            assert L.clean_exit(rc), f"{name} exited {rc}:\n{out}"
            assert "Traceback" not in out, f"{name}:\n{out}"


def _run_samples(g, ks, command=True, imu=True, mcu=True, check=True):
    """Publish samples ks one at a time (as plant_sim does: the next only after this one was
    read); wait for the expected readings (exact values) and the round-tripped command."""
    for k in ks:
        g.publish_sample(k)
        s = k * T_NS
        if imu:
            g.wait(lambda: s in g.imu, f"the IMU reading of sample {k}")
        if mcu:
            g.wait(lambda: s in g.enc and s in g.hand, f"the MCU readings of sample {k}")
        if imu and mcu:
            if check:
                g.check_sample(k)
        if not (imu or mcu):
            for _ in range(3):
                g.spin(0.01)
        if command and mcu:
            v = _command_of(k)
            g.command(k, *v)
            g.wait(lambda: _has(g.cmds.get(s, ()), v), f"motor command {v} of sample {k} "
                   "on /emu/device/motor_cmd")


def _command_of(k):
    """The motor command _run_samples sends for sample k (V, on the MCU's 1 mV grid)."""
    return round(0.001 * k - 0.2, 3), round(-0.37 + 0.002 * k, 3)


def _has(cmds, v):
    """v among the commands, at the MCU protocol's 1 mV resolution (mV * 1e-3 as float)."""
    return any(c == pytest.approx(v, abs=1e-12) for c in cmds)


def _diag(g, node, key, pred, what):
    g.wait(lambda: key in g.diag.get(node, {}) and pred(int(g.diag[node][key])),
           f"{node} /diagnostics {key} {what}")


def test_readings_and_commands_round_trip_exactly(graph):
    g = graph
    k0 = g.next_k  # 0 in the module's order
    _run_samples(g, range(k0, k0 + 30))
    assert set(range(k0 * T_NS, (k0 + 30) * T_NS, T_NS)) <= set(g.imu) & set(g.enc) & set(g.hand)
    # values at the MCU's 1 mV resolution, exact
    assert g.cmds[(k0 + 29) * T_NS][-1] == pytest.approx(_command_of(k0 + 29), abs=1e-12)
    if not g.replugged:  # configured once (the unplug test's replug configures it again)
        _diag(g, "imu_bridge", "serial.configures", lambda v: v == 1, "== 1")
    _diag(g, "mcu_bridge", "watchdog.accepted", lambda v: v >= 25, ">= 25")


def test_garbage_and_corrupted_frames_are_counted_and_the_stream_goes_on(graph):
    g = graph
    g.call("/device_emulator/fault/mcu_garbage")
    g.call("/device_emulator/fault/mcu_corrupt")  # the next 3 frames fail their CRC
    g.call("/device_emulator/fault/imu_garbage")
    k0 = g.next_k  # 30 in the module's order
    _run_samples(g, range(k0, k0 + 3), mcu=False)  # corrupted MCU frames: never published
    assert not {k * T_NS for k in range(k0, k0 + 3)} & set(g.enc), "a corrupted frame was used"
    _run_samples(g, range(k0 + 3, k0 + 15))
    _diag(g, "mcu_bridge", "serial.crc_errors", lambda v: v >= 3, ">= 3")
    _diag(g, "mcu_bridge", "serial.garbage_bytes", lambda v: v >= 48, ">= 48")
    _diag(g, "imu_bridge", "serial.garbage_bytes", lambda v: v > 0, "> 0")


def test_hardware_estop_input_zeroes_the_outputs_and_is_reported(graph):
    """... on /diagnostics and on /safety/hardware_estop, for the supervisor (latched: the
    first frame's level, then each change)."""
    g = graph
    if not g.hw_estop:  # run alone (-k): no MCU frame yet, and the level comes with the first
        _run_samples(g, [g.next_k])
    k0 = g.next_k  # 45 in the module's order
    g.wait(lambda: g.hw_estop[-1:] == [False], "the released input on /safety/hardware_estop")
    seen = len(g.hw_estop)
    g.call("/device_emulator/fault/mcu_estop_on")
    # three samples: mcu_bridge's /diagnostics go out every other sample (0.05 s here), on
    # either parity, so a report after the first e-stopped frame is read needs samples k0..k0+2
    # (with two only, a report due at the third left the test waiting for sim time that never
    # came: seen once in a full run, the last report showing the frame before k0)
    for k in (k0, k0 + 1, k0 + 2):
        g.publish_sample(k)
        g.wait(lambda: k * T_NS in g.enc and k * T_NS in g.imu, f"the readings of sample {k}")
        g.command(k, 0.5, -0.5)
        g.wait(lambda: k * T_NS in g.cmds, "the command of the e-stopped MCU")
        assert g.cmds[k * T_NS] == [(0.0, 0.0)]  # the H-bridges drive nothing
    _diag(g, "mcu_bridge", "mcu.estop", lambda v: v == 1, "== 1 (status bit 2)")
    g.wait(lambda: g.hw_estop[seen:] == [True], "the asserted input on /safety/hardware_estop")
    g.call("/device_emulator/fault/mcu_estop_off")
    _run_samples(g, range(k0 + 3, k0 + 6))
    _diag(g, "mcu_bridge", "mcu.estop", lambda v: v == 0, "== 0")
    g.wait(lambda: g.hw_estop[seen:] == [True, False], "the release on /safety/hardware_estop")


def test_unplug_and_replug_reconnect_without_restarting(graph):
    g = graph
    g.replugged = True
    g.call("/device_emulator/fault/mcu_unplug")
    g.call("/device_emulator/fault/imu_unplug")
    k0 = g.next_k  # 51 in the module's order
    _run_samples(g, range(k0, k0 + 4), command=False, imu=False, mcu=False)
    _diag(g, "mcu_bridge", "port_open", lambda v: v == 0, "== 0 (unplugged)")
    g.call("/device_emulator/fault/mcu_plug")
    g.call("/device_emulator/fault/imu_plug")
    k = k0 + 4
    t0 = time.monotonic()
    while not (k - 1) * T_NS in g.enc or not (k - 1) * T_NS in g.imu:  # until both are back
        assert time.monotonic() - t0 < 15, f"no reconnect: {g.diag}"
        g.publish_sample(k)
        for _ in range(5):
            g.spin(0.01)
        k += 1
    # the first readings after the replug may still come from the resynchronizing read (the
    # state of the sample before, seen once in a CI run): 3 samples to settle, then exact
    _run_samples(g, range(k, k + 3), check=False)
    k += 3
    _run_samples(g, range(k, k + 10))
    _diag(g, "mcu_bridge", "serial.reconnects", lambda v: v >= 1, ">= 1")
    _diag(g, "imu_bridge", "serial.reconnects", lambda v: v >= 1, ">= 1")
    _diag(g, "imu_bridge", "serial.configures", lambda v: v >= 2, ">= 2 (reconfigured)")


def test_watchdog_sends_zero_volts_without_fresh_commands(graph):
    g = graph
    k0 = max(g.next_k, 8)  # the stale command below is stamped k0 - 8 (>= 0)
    _run_samples(g, [k0])  # a command for k0
    v0 = g.cmds[k0 * T_NS][-1]
    assert v0 != (0.0, 0.0)
    # a stale command (stamp older than the 100 ms watchdog timeout) is refused, never sent
    g.command(0, 1.0, 1.0, stamp=(k0 - 8) * T_NS)
    ks = list(range(k0 + 1, k0 + 8))
    for k in ks:  # no command for 7 periods (175 ms of sim time)
        g.publish_sample(k)
        g.wait(lambda: k * T_NS in g.enc, f"the readings of sample {k}")
    g.wait(lambda: any((0.0, 0.0) in g.cmds.get(k * T_NS, ()) for k in ks),
           "the watchdog's zero command")
    zeros = [k for k in ks if (0.0, 0.0) in g.cmds.get(k * T_NS, ())]
    # fresh up to 100 ms: nothing before k0 + 4; expired at k0 + 5 (125 ms)
    assert zeros[0] in (k0 + 5, k0 + 6), (zeros, k0)
    assert all(c == (0.0, 0.0) for k in ks for c in g.cmds.get(k * T_NS, ()))
    assert (1.0, 1.0) not in [c for cs in g.cmds.values() for c in cs]
    _diag(g, "mcu_bridge", "device_motor_cmd.rejected", lambda v: v >= 1, ">= 1 (stale)")
    _diag(g, "mcu_bridge", "watchdog.trips", lambda v: v >= 1, ">= 1")


def test_encoder_counts_beyond_the_frames_int32_are_refused_and_the_emulator_goes_on(graph):
    """A plant reading the SENSORS frame cannot carry (int32 counts) is a rejected message of
    device_emulator (counted, logged), not an exception in its handler; the next samples flow."""
    g = graph
    k = g.next_k
    stamp = k * T_NS
    cv = g.cv
    pitch, yaw, rates, counts, adc = g.reading(k)
    g.pub_clock.publish(cv.clock_to_msg(stamp))
    g.pub_imu.publish(cv.imu_to_msg(stamp, cv.pitch_yaw_to_quat(pitch, yaw), rates,
                                    key="device_imu"))
    g.pub_enc.publish(cv.joints_to_msg("device_encoders", stamp, position=(3e9, counts[1])))
    g.pub_hand.publish(cv.joints_to_msg("device_handrail", stamp, effort=adc))
    g.wait(lambda: stamp in g.imu, f"the IMU reading of sample {k}")
    _run_samples(g, range(k + 1, k + 6))
    assert stamp not in g.enc
    _diag(g, "device_emulator", "device_encoders.rejected", lambda v: v == 1, "== 1")
    emu = g.diag["device_emulator"]
    assert "outside [-2147483647" in emu["last_error"], emu
    assert not [key for key in emu if key.endswith("handler_errors")], emu


def test_twip_devices_emulate_and_probe(tmp_path):
    """`twip devices emulate` serves both devices on ptys; `twip devices probe` reads them
    through the serial backends (the bench check, no ROS)."""
    import json
    cli = [sys.executable, "-m", "twip_bringup.cli", "devices"]
    emu = subprocess.Popen(cli + ["emulate", "--dir", str(tmp_path), "--pitch-deg", "3",
                                  "--duration", "60"], stdout=subprocess.PIPE,
                           stderr=subprocess.STDOUT, text=True, start_new_session=True)
    try:
        lines = [emu.stdout.readline() for _ in range(2)]  # the two path lines, then it serves
        assert lines[0].startswith("BNO055 ") and lines[1].startswith("MCU "), lines
        out = subprocess.run(cli + ["probe", "--imu", str(tmp_path / "bno055"), "--mcu",
                                    str(tmp_path / "mcu"), "--samples", "12", "--json"],
                             capture_output=True, text=True, timeout=60)
        assert out.returncode == 0, out.stderr
        rep = json.loads(out.stdout.strip().splitlines()[-1])
        # (a read may miss its 10 ms response timeout on this loaded machine)
        assert rep["samples"]["imu"] >= 9 and rep["samples"]["mcu"] >= 6, rep
        assert abs(rep["last"]["imu"]["pitch_deg"]) <= 3.0 + 1 / 16
        assert rep["mcu_counters"]["crc_errors"] == 0 and rep["imu_counters"]["configures"] == 1
        bad = subprocess.run(cli + ["probe", "--samples", "1"], capture_output=True, text=True)
        assert bad.returncode == 2 and "--imu PORT" in bad.stderr
    finally:
        os.killpg(emu.pid, signal.SIGINT)
        rest = emu.communicate(timeout=20)[0]
    assert emu.returncode == 0 and "MCU frames sent" in rest, rest


@pytest.mark.parametrize("module,arg,names", [
    ("imu_bridge", "serial.mode:=FAST", "imu_bridge.serial.mode='FAST'"),
    ("imu_bridge", "serial.pitch_sign:=2", "'serial.pitch_sign': 2 is outside [-1, 1]"),
    ("imu_bridge", "serial.pitch_sign:=0", "'serial.pitch_sign': 0 is not one of [-1, 1]"),
    ("mcu_bridge", "stamp_source:=gps", "'stamp_source': 'gps' is not one of"),
    ("mcu_bridge", "watchdog_timeout_s:=0.0",
     "parameter 'watchdog_timeout_s': 0.0 is outside [0.001, 0.5]"),
])
def test_a_bad_bridge_parameter_stops_start_up_naming_the_key(module, arg, names):
    out = subprocess.run([sys.executable, "-m", f"twip_drivers.nodes.{module}", "--ros-args",
                          "-p", arg], capture_output=True, text=True, timeout=60)
    assert out.returncode == 2, out.stdout + out.stderr
    assert names in out.stderr, out.stderr
