"""device_emulator node: the plant simulator's device readings -> emulated BNO055 and MCU on ptys.

Why: the emulated-device graph (docs/devices.md) runs the real serial path (imu_bridge,
mcu_bridge, their backends, real ttys) against the simulated plant. This node subscribes to the
plant's /device/imu, /device/encoders and /device/handrail *remapped* (e.g. to /emu/device/*;
it refuses to start unremapped, which would feed its own bridges), hands them to F's pty
emulators (twip_drivers.emulators), and publishes every MOTOR_CMD the emulated MCU receives on
the remapped /device/motor_cmd (stamp = its sample * T; enable clear = 0 V), where plant_sim
takes it. The pty symlinks (stable across unplug/replug) are logged and in /diagnostics.

Timing: the MCU emits one SENSORS frame per plant sample, when the three readings of that stamp
are in (paired by stamp). A BNO055 sample read waits at most ``imu_hold_s`` for a plant reading
newer than the one it answered last: the physical sensor measures the state at read time, which
the emulator only knows once the plant has published it.

Fault injection (std_srvs/Trigger, under ~/fault/): mcu_garbage, mcu_corrupt, mcu_unplug,
mcu_plug, imu_garbage, imu_unplug, imu_plug, imu_reset, mcu_estop_on, mcu_estop_off (the
MCU's hardware e-stop input: status bit 2, outputs zero).
"""
from __future__ import annotations

import os
import random
import sys
import threading

from std_srvs.srv import Trigger

from twip_drivers.emulators.bno055 import BodyState, Bno055Emulator, body_state_from_device
from twip_drivers.emulators.mcu import McuEmulator, McuInputs, inputs_from_device
from twip_drivers.nodes._bridge import devices_config
from twip_drivers.serial import bno055_protocol as bp
from twip_drivers.serial import mcu_protocol as mp
from twip_msgs_py import contract
from twip_msgs_py import convert as cv
from twip_msgs_py.join import StampJoin
from twip_msgs_py.node_tools import ConfigError, ParamSpec, ShellNode, run_node

NAME = "device_emulator"
DEVICE_TOPICS = ("device_imu", "device_encoders", "device_handrail", "device_motor_cmd")
_MOTION_END = bp.EUL_HEADING_LSB + 6  # gyro and Euler registers: what a sample read is for


def _specs(cfg: dict):
    def g(k, d):
        return type(d)(cfg.get(k, d))
    return [
        ParamSpec("link_dir", g("link_dir", "/tmp/twip-devices"),
                  "folder of the emulated devices' stable symlinks (bno055, mcu)"),
        ParamSpec("firmware_watchdog_s", g("firmware_watchdog_s", 0.1),
                  "the emulated MCU zeroes its outputs without a command for this long, s",
                  lo=1e-3, hi=10.0),
        ParamSpec("imu_hold_s", g("imu_hold_s", 0.005), "a BNO055 sample read waits at most "
                  "this long for the plant's reading of the current sample, s", lo=0.0, hi=0.1),
        ParamSpec("fault_garbage_bytes", g("fault_garbage_bytes", 48),
                  "bytes one ~/fault/*_garbage call injects", lo=1, hi=4096),
        ParamSpec("fault_corrupt_frames", g("fault_corrupt_frames", 3),
                  "frames one ~/fault/mcu_corrupt call corrupts", lo=1, hi=1000),
        ParamSpec("seed", g("seed", 0), "seed of the injected garbage", lo=0, hi=2**31 - 1),
    ]


def parse_encoders(msg) -> cv.JointSample:
    """/device/encoders, refused (a ContractError: counted, logged) unless each count fits the
    SENSORS frame's int32: else encoding the frame raised inside the handler and killed the node."""
    return cv.joints_from_msg(msg, "device_encoders", require=("position",),
                              limits={"position": mp.ENC_LIMIT})


class HoldingBno055(Bno055Emulator):
    """A BNO055 emulator whose sample reads wait (bounded) for a plant reading not answered yet."""

    def __init__(self, hold_s: float, **kw):
        self.hold_s = hold_s
        self._cond = threading.Condition()
        self._state = BodyState()
        self._stamp = -1
        self._answered = -1
        self.holds_expired = 0
        super().__init__(state_source=self._current, **kw)

    def update(self, stamp_ns: int, state: BodyState) -> None:
        with self._cond:
            if stamp_ns > self._stamp:
                self._stamp, self._state = stamp_ns, state
                self._cond.notify_all()

    def _current(self) -> BodyState:
        return self._state

    def _read(self, reg: int, length: int) -> None:
        if (self.mode != bp.Mode.CONFIGMODE and reg < _MOTION_END
                and reg + length > bp.GYR_DATA_X_LSB):
            with self._cond:
                if not self._cond.wait_for(lambda: self._stamp > self._answered, self.hold_s):
                    self.holds_expired += 1
                self._answered = self._stamp
        super()._read(reg, length)


class SimClockMcu(McuEmulator):
    """An MCU emulator whose micros() is the simulation clock: booted at sim time 0, it stamps
    each SENSORS frame's ``mcu_time_us`` with the sample time t_k of the inputs it sampled, so
    mcu_bridge (``stamp_source: mcu_time``) stamps the reading t_k exactly, whatever the
    transport delays. (A real reboot restarts micros() at 0; this one keeps sim time.)"""

    def __init__(self, **kw):
        self.sim_time_s = 0.0
        super().__init__(clock=lambda: self.sim_time_s, **kw)

    def on_plug(self) -> None:
        super().on_plug()
        self._boot = 0.0


class DeviceEmulator(ShellNode):
    def __init__(self):
        cfg = devices_config(NAME)
        known = {s.name for s in _specs({})}
        unknown = sorted(set(cfg) - known)
        if unknown:
            raise ConfigError(f"{NAME}: config/devices.yaml key {unknown[0]!r}: unknown; "
                              f"known: {sorted(known)}")
        super().__init__(NAME, _specs(cfg))
        same = [contract.topic(k).name for k in DEVICE_TOPICS
                if self.resolve_topic_name(contract.topic(k).name) == contract.topic(k).name]
        if same:
            raise ConfigError(
                f"{NAME}: topic {same[0]} is not remapped: the emulator would talk to its own "
                "bridges; run it with --ros-args " + " ".join(
                    f"-r {contract.topic(k).name}:={contract.EMULATION_NAMESPACE}"
                    f"{contract.topic(k).name}"
                    for k in DEVICE_TOPICS))
        p = self.p
        self._rng = random.Random(p["seed"])
        link_dir = p["link_dir"]
        try:
            os.makedirs(link_dir, exist_ok=True)
        except OSError as e:
            raise ConfigError(f"{NAME}: parameter 'link_dir' {link_dir!r}: {e}") from None
        self.join = StampJoin(("imu", "encoders", "handrail"))
        self.mcu_inputs = McuInputs()
        self.estop_input = False  # the MCU's hardware e-stop input (~/fault/mcu_estop_on/off)
        self.pub_cmd = self.publisher("device_motor_cmd")
        self.count("device_motor_cmd.published", 0)
        self.count("device_motor_cmd.rejected", 0)
        self.count("mcu.frames_emitted", 0)
        self.imu = HoldingBno055(p["imu_hold_s"], link_dir=link_dir, name="bno055")
        self.mcu = SimClockMcu(state_source=lambda: self.mcu_inputs, period=None,
                               watchdog_timeout=p["firmware_watchdog_s"],
                               on_command=self._on_mcu_command, link_dir=link_dir, name="mcu")
        self.imu.start()
        self.mcu.start()
        self.subscribe("device_imu", lambda m: cv.imu_from_msg(m, key="device_imu"),
                       self._on_imu, check_age=False)
        self.subscribe("device_encoders", parse_encoders, self._on_enc, check_age=False)
        self.subscribe("device_handrail", lambda m: cv.joints_from_msg(
            m, "device_handrail", require=("effort",)), self._on_hand, check_age=False)
        faults = {
            "mcu_garbage": lambda: self.mcu.inject_garbage(self._garbage()),
            "mcu_corrupt": lambda: self.mcu.corrupt_next(p["fault_corrupt_frames"]),
            "mcu_unplug": self.mcu.unplug, "mcu_plug": self.mcu.plug,
            "imu_garbage": lambda: self.imu.inject_garbage(self._garbage()),
            "imu_unplug": self.imu.unplug, "imu_plug": self.imu.plug,
            "imu_reset": self.imu.reset_sensor,
            "mcu_estop_on": lambda: setattr(self, "estop_input", True),
            "mcu_estop_off": lambda: setattr(self, "estop_input", False),
        }
        self.faults_injected: dict = {}
        self._srvs = [self.create_service(Trigger, f"~/fault/{name}",
                                          lambda req, resp, n=name, f=fn: self._fault(n, f,
                                                                                      resp))
                      for name, fn in faults.items()]
        msg = (f"emulated devices: BNO055 {self.imu.path} -> {self.imu.slave_name}, "
               f"MCU {self.mcu.path} -> {self.mcu.slave_name}")
        print(f"{NAME}: {msg}", flush=True)
        self.get_logger().info(msg)

    def _garbage(self) -> bytes:
        return bytes(self._rng.getrandbits(8) for _ in range(self.p["fault_garbage_bytes"]))

    def _fault(self, name, fn, resp):
        fn()
        self.faults_injected[name] = self.faults_injected.get(name, 0) + 1
        resp.success, resp.message = True, f"{name} injected"
        self.get_logger().warning(f"fault injected: {name}")
        return resp

    # ------------------------------------------------------------------ plant -> devices
    def _on_imu(self, s: cv.ImuSample) -> None:
        self.mark_started()
        self.imu.update(s.stamp_ns, body_state_from_device(s.orientation, s.angular_velocity))
        self._joined("imu", s.stamp_ns, None)

    def _on_enc(self, s: cv.JointSample) -> None:
        self._joined("encoders", s.stamp_ns, s.position)

    def _on_hand(self, s: cv.JointSample) -> None:
        self._joined("handrail", s.stamp_ns, s.effort)

    def _joined(self, key, stamp_ns, value) -> None:
        got = self.join.add(key, stamp_ns, value)
        if got is None:
            return
        self.mcu_inputs = inputs_from_device(got["encoders"], got["handrail"], self.estop_input)
        self.mcu.sim_time_s = stamp_ns * 1e-9
        if self.mcu.emit():
            self.count("mcu.frames_emitted")
        self.tick_diagnostics(stamp_ns)

    # ------------------------------------------------------------------ devices -> plant
    def _on_mcu_command(self, cmd, t) -> None:
        """On the emulator's thread: one received MOTOR_CMD -> the plant's motor command: what
        the H-bridges drive (0 V with the enable flag clear or the e-stop input asserted; the
        firmware watchdog is fresh by definition when a command arrives)."""
        v = (cmd.v_left, cmd.v_right) if cmd.enable and not self.estop_input else (0.0, 0.0)
        try:
            msg = cv.motor_cmd_to_msg(cv.sample_stamp_ns(cmd.sample, self.period_ns), *v)
        except cv.ContractError as e:
            self.reject("device_motor_cmd.rejected", str(e))
            return
        self.pub_cmd.publish(msg)
        self.count("device_motor_cmd.published")

    def diagnostics_values(self) -> dict:
        return {"imu_port": self.imu.path, "imu_pty": self.imu.slave_name or "",
                "mcu_port": self.mcu.path, "mcu_pty": self.mcu.slave_name or "",
                "imu_plugged": int(self.imu.plugged), "mcu_plugged": int(self.mcu.plugged),
                "mcu.estop_input": int(self.estop_input),
                "imu.reads": self.imu.reads, "imu.holds_expired": self.imu.holds_expired,
                "mcu.commands_received": len(self.mcu.commands),
                "mcu.frames_sent": self.mcu.frames_sent,
                "mcu.rx_crc_errors": self.mcu.parser.counters.crc_errors,
                "join.dropped": self.join.dropped, "join.late": self.join.late,
                "emulator_errors": len(self.imu.errors) + len(self.mcu.errors),
                **{f"fault.{k}": v for k, v in self.faults_injected.items()}}

    def on_shutdown(self) -> None:
        v = self.diagnostics_values()
        self.get_logger().info("summary: " + ", ".join(
            f"{k} {v[k]}" for k in ("imu.reads", "imu.holds_expired", "mcu.frames_sent",
                                    "mcu.commands_received", "mcu.rx_crc_errors",
                                    "join.dropped", "emulator_errors")))
        for dev in (self.imu, self.mcu):
            dev.stop()


def main(args=None) -> int:
    return run_node(DeviceEmulator, args)


if __name__ == "__main__":
    sys.exit(main())
