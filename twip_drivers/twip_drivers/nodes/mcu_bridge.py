"""mcu_bridge node: the motor/IO microcontroller on a serial port <-> the /device/* topics.

Up: each SENSORS frame (docs/protocol.md section 2) -> /device/encoders (absolute counts) and
/device/handrail (FSR ADC codes), exactly as plant_sim publishes them, stamped with the control
period's grid stamp k * T (cores/stamps.py; ``stamp_source: clock``: the period the frame arrives
in, never a later one; a frame in a period already stamped is held and published when the next
period begins, a further one replaces it: counted ``stamp_held`` / ``stamp_merged``). The
MCU's hardware e-stop input (status bit 2) -> /safety/hardware_estop (latched std_msgs/Bool,
published at the first frame and whenever it changes): the supervisor stops with the motors off
instead of running its loops on voltage the H-bridges do not apply.

Down: /device/motor_cmd -> MOTOR_CMD frames through a CommandWatchdog (docs/safety.md): a command
is sent when it arrives (sample = its stamp / T); each control period without a fresh command
(none within ``watchdog_timeout_s``) sends zero volts with the enable flag clear. The MCU firmware
has its own 100 ms watchdog behind this one. The port is polled without blocking on a wall timer;
the backend reopens it by path after an unplug or a firmware reboot, so the node never restarts.
"""
from __future__ import annotations

import sys

from rclpy.clock import Clock, ClockType
from std_msgs.msg import Bool

from twip_control.safety.watchdog import CommandWatchdog
from twip_drivers.cores.stamps import ClockStamper, grid_ns, mcu_time_stamp
from twip_drivers.nodes._bridge import (GRID_POLL_S, BridgeNode, build_backend, declare_serial,
                                        devices_config)
from twip_drivers.serial.factory import MCU_DEFAULTS, mcu_backend_from_params
from twip_msgs_py import convert as cv
from twip_msgs_py.node_tools import ConfigError, ParamSpec, run_node

NAME = "mcu_bridge"
NS = 1e-9
STAMP_SOURCES = ("clock", "mcu_time")


def _specs(cfg: dict):
    return [
        ParamSpec("watchdog_timeout_s", float(cfg.get("watchdog_timeout_s", 0.1)),
                  "no fresh motor command within this: zero voltage, s (issue 6)",
                  lo=1e-3, hi=0.5),
        ParamSpec("stamp_source", str(cfg.get("stamp_source", "clock")),
                  "clock: the period of the node's clock when the frame arrives; mcu_time: the "
                  "frame's mcu_time_us on the control grid (the MCU's clock is the node's clock: "
                  "the device emulator under sim time)", choices=STAMP_SOURCES),
        ParamSpec("poll_period_s", float(cfg.get("poll_period_s", 0.002)),
                  "wall time between non-blocking reads of the port, s", lo=1e-4, hi=0.1),
    ]


class McuBridge(BridgeNode):
    def __init__(self):
        cfg = devices_config(NAME)
        unknown = sorted(set(cfg) - {"serial", "watchdog_timeout_s", "poll_period_s",
                                   "stamp_source"})
        if unknown:
            raise ConfigError(f"{NAME}: config/devices.yaml key {unknown[0]!r}: unknown")
        super().__init__(NAME, _specs(cfg))
        params = declare_serial(self, MCU_DEFAULTS, cfg.get("serial", {}))
        self.backend = build_backend(self, mcu_backend_from_params, params)
        self.backend.link.read_timeout = 0.0  # non-blocking: the executor never waits on it
        self.watchdog = build_watchdog(self)
        self.pub_enc = self.publisher("device_encoders")
        self.pub_hand = self.publisher("device_handrail")
        self.pub_hw_estop = self.publisher("hardware_estop", required=False)
        self.hw_estop = None  # the level last published (None: no frame yet)
        self.subscribe("device_motor_cmd", cv.motor_cmd_from_msg, self._on_cmd)
        self.last_stamp = -1
        self.last_reading = None
        self.stamper = ClockStamper(self.period_ns)
        self._t_first = None
        for k in ("device_encoders.published", "stamp_out_of_order",
                  "watchdog.zero_sent", "motor_cmd.sent", "motor_cmd.rejected",
                  "motor_cmd.not_sent"):
            self.count(k, 0)
        # under sim time the plant streams only once it runs: read only after the first /clock
        # (else the silent MCU would be dropped for silence before the run starts)
        self.sim_time = bool(self.get_parameter("use_sim_time").value)
        self.clock_seen = not self.sim_time
        if self.sim_time:
            self.subscribe("clock", lambda m: cv.clock_from_msg(m), self._on_clock,
                           check_age=False, required=False)
        self.start_preparing()
        wall = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(self.p["poll_period_s"], self._poll, clock=wall)
        if not self.sim_time:  # under sim time each /clock message is a period (_on_clock)
            self.create_timer(GRID_POLL_S, lambda: self._period(self.now_ns()))
        self.get_logger().info(f"MCU on {self.backend.link.path}; watchdog "
                               f"{self.p['watchdog_timeout_s'] * 1e3:.0f} ms")

    # ------------------------------------------------------------------ up: sensor frames
    def _on_clock(self, ns: int) -> None:
        self.clock_seen = True
        self._period(ns)

    def _poll(self) -> None:
        if not self.clock_seen:
            return
        r = self.guarded(self.backend.read)
        if r is not None:
            self._hardware_estop(bool(r.estop))
        now = self.now_ns()
        if self.p["stamp_source"] == "mcu_time":
            if r is not None:
                stamp = mcu_time_stamp(r.mcu_time_us, now, self.period_ns)
                if stamp <= self.last_stamp:  # a repeated or older sample: never published twice
                    self.count("stamp_out_of_order")
                    self.get_logger().warning(
                        f"MCU frame of mcu_time {r.mcu_time_us} us maps to the stamp "
                        f"{stamp / 1e9:.3f} s, not after the last published "
                        f"{self.last_stamp / 1e9:.3f} s: dropped", throttle_duration_sec=1.0)
                else:
                    self._publish(stamp, r)
            return
        merged = self.stamper.counts["stamp_merged"]
        for stamp, reading in (self.stamper.tick(now) if r is None
                               else self.stamper.arrive(now, r)):
            self._publish(stamp, reading)
        if self.stamper.counts["stamp_merged"] > merged:
            self.get_logger().warning(
                "two MCU frames in one control period (stamp_source clock: the MCU's clock "
                "runs fast, or the link bunches frames): the older one is dropped, and the "
                "next wheel rate spans both", throttle_duration_sec=1.0)

    def _hardware_estop(self, asserted: bool) -> None:
        """Publish the MCU's e-stop input when it changes (latched: a late supervisor gets it)."""
        if asserted == self.hw_estop:
            return
        first, self.hw_estop = self.hw_estop is None, asserted
        self.pub_hw_estop.publish(Bool(data=asserted))
        if asserted:
            self.get_logger().warning("MCU hardware e-stop input asserted: motors cut")
        elif not first:
            self.get_logger().info("MCU hardware e-stop input released")

    def _publish(self, stamp: int, r) -> None:
        self.last_stamp = stamp
        self.last_reading = r
        try:
            enc = cv.joints_to_msg("device_encoders", stamp,
                                   position=(float(r.enc_left), float(r.enc_right)))
            hand = cv.joints_to_msg("device_handrail", stamp,
                                    effort=(float(r.fsr_left), float(r.fsr_right)))
        except cv.ContractError as e:
            self.reject("device_encoders.rejected", str(e))
            return
        self.pub_enc.publish(enc)
        self.pub_hand.publish(hand)
        self.count("device_encoders.published")
        self.mark_started()

    # ------------------------------------------------------------------ down: motor commands
    def _on_cmd(self, c) -> None:
        stamp_ns, v_l, v_r = c
        now = self.now_ns() * NS
        if not self.watchdog.feed(now, (v_l, v_r), stamp_ns * NS):
            self.reject("motor_cmd.rejected",
                        f"motor command stamped {stamp_ns * NS:.6f} s refused by the watchdog "
                        f"at {now:.6f} s (stale, stamped ahead, out of order or non-finite)")
            return
        self._send(*self.watchdog.output(now), stamp_ns // self.period_ns, True)

    def _send(self, v_l: float, v_r: float, sample: int, enable: bool) -> bool:
        try:
            ok = self.guarded(self.backend.send_voltages, v_l, v_r,
                              sample=int(sample) & 0xFFFFFFFF, enable=enable,
                              passthrough=(ValueError,))
        except ValueError as e:  # beyond the protocol's +-32.767 V: refused, never clipped
            self.reject("motor_cmd.rejected", str(e))
            return False
        self.count("motor_cmd.sent" if ok else "motor_cmd.not_sent")
        return ok

    def _period(self, now_ns: int) -> None:
        """Each control period: a sensor frame held for it goes out (``stamp_source: clock``);
        zero volts (enable clear) unless a fresh command is held."""
        if self.p["stamp_source"] == "clock":
            for stamp, reading in self.stamper.tick(now_ns):
                self._publish(stamp, reading)
        stamp = grid_ns(now_ns, self.period_ns)
        if stamp <= getattr(self, "_last_period", -1):
            return  # a /clock within a period already handled
        self._last_period = stamp
        now = now_ns * NS
        if self._t_first is None:
            self._t_first = now
        self.watchdog.output(now)  # counts the trip once per expiry
        # zero volts once no command came for the timeout (counted from the first period too:
        # a zero stamped like the first sample must not overtake that sample's real command)
        if not self.watchdog.fresh(now) and now - self._t_first > self.watchdog.timeout:
            if self._send(0.0, 0.0, stamp // self.period_ns, False):
                self.count("watchdog.zero_sent")
        self.tick_diagnostics(stamp)

    def fault_values(self) -> dict:
        return {"stamp_merged": self.stamper.counts["stamp_merged"],
                "stamp_out_of_order": self.counts.get("stamp_out_of_order", 0)}

    def bridge_values(self) -> dict:
        out = {f"watchdog.{k}": v for k, v in self.watchdog.counters.as_dict().items()}
        r = self.last_reading
        if r is not None:
            out.update({"mcu.motors_enabled": int(r.motors_enabled),
                        "mcu.watchdog_tripped": int(r.watchdog_tripped),
                        "mcu.estop": int(r.estop), "mcu.last_cmd_sample": r.last_cmd_sample,
                        "mcu.rx_errors": r.mcu_rx_errors})
        out["hardware_estop"] = -1 if self.hw_estop is None else int(self.hw_estop)
        out["last_stamp_ns"] = self.last_stamp
        out.update(self.stamper.counts)
        return out


def build_watchdog(node) -> CommandWatchdog:
    try:
        return CommandWatchdog(node.p["watchdog_timeout_s"], 2, name=f"{NAME}.watchdog")
    except ValueError as e:
        raise ConfigError(str(e)) from None


def main(args=None) -> int:
    return run_node(McuBridge, args)


if __name__ == "__main__":
    sys.exit(main())
