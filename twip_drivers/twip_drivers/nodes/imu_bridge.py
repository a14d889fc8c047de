"""imu_bridge node: a BNO055 on a serial port -> /device/imu, exactly as plant_sim publishes it.

Why a bridge at the device boundary: the imu_driver (conversion core, calibration) and everything
after it run unchanged whether /device/imu comes from the simulator or from this node; only the
source of the reading differs. The node owns one port through the serial backend
(twip_drivers.serial, docs/protocol.md), which reconnects by path after an unplug or a sensor
reset, so the node never needs a restart.

One read per control period: under use_sim_time each new sample on /clock triggers it (one read
per simulated sample, lockstep or realtime); on the robot (system time) a 2 ms timer starts the
read as soon as a new period k * T of the clock has begun. The reading is stamped k * T, the
period's grid stamp (nodes/_bridge.py).
Not read from the sensor: linear acceleration (published as zeros; no controller uses it).
"""
from __future__ import annotations

import sys

from twip_drivers.cores.stamps import grid_ns
from twip_drivers.nodes._bridge import (GRID_POLL_S, BridgeNode, build_backend, declare_serial,
                                        devices_config)
from twip_drivers.serial.factory import (IMU_DEFAULTS, imu_backend_from_params,
                                         imu_reading_to_device)
from twip_msgs_py import convert as cv
from twip_msgs_py.node_tools import run_node

NAME = "imu_bridge"


class ImuBridge(BridgeNode):
    def __init__(self):
        super().__init__(NAME)
        cfg = devices_config(NAME)
        params = declare_serial(self, IMU_DEFAULTS, cfg.get("serial", {}))
        self.backend = build_backend(self, imu_backend_from_params, params)
        self.pub = self.publisher("device_imu")
        self.last_stamp = -1
        self.count("device_imu.published", 0)
        self.count("imu.no_sample", 0)
        self.count("device_imu.rejected", 0)
        if self.get_parameter("use_sim_time").value:
            self.subscribe("clock", lambda m: cv.clock_from_msg(m), self._on_clock,
                           check_age=False, required=False)
        else:
            # a timer of period T drifts against the grid (it starts at creation): check often
            # and read when a new period k * T has begun
            self.create_timer(GRID_POLL_S, lambda: self._period(grid_ns(self.now_ns(),
                                                                        self.period_ns)))
        self.start_preparing()
        trigger = "/clock" if self.get_parameter("use_sim_time").value else "timer"
        self.get_logger().info(f"BNO055 on {self.backend.link.path}; one read per sample "
                               f"({trigger})")

    def prepare(self) -> None:
        if not self.backend.configured:
            self.guarded(self.backend.read)  # opens and configures; not published

    def ready(self) -> bool:
        return super().ready() and self.backend.configured

    def _on_clock(self, ns: int) -> None:
        self._period(grid_ns(ns, self.period_ns))

    def _period(self, stamp: int) -> None:
        if stamp <= self.last_stamp:
            return  # this sample was read already (a /clock repeat)
        self.last_stamp = stamp
        r = self.guarded(self.backend.read)  # bounded: read_budget_s, never a hung period
        if r is None:
            self.count("imu.no_sample")
            self.last_error = self.backend.last_error or self.backend.link.last_error
        else:
            try:
                q, w = imu_reading_to_device(r)
                msg = cv.imu_to_msg(stamp, q, w, (0.0, 0.0, 0.0), key="device_imu")
            except (cv.ContractError, ValueError) as e:
                self.reject("device_imu.rejected", str(e))
            else:
                self.pub.publish(msg)
                self.count("device_imu.published")
                self.mark_started()
        self.tick_diagnostics(stamp)

    def bridge_values(self) -> dict:
        return {"last_stamp_ns": self.last_stamp}


def main(args=None) -> int:
    return run_node(ImuBridge, args)


if __name__ == "__main__":
    sys.exit(main())
