"""imu_driver node: device IMU reading (BNO055 quaternion + gyro) -> body attitude and rates.

Thin shell over twip_drivers.cores.imu.ImuConverter; the output wire format is the core's
``to_wire`` (orientation = pitch_yaw_to_quat(psi, phi), angular_velocity = the body rates
(-sin psi dphi, dpsi, cos psi dphi) in base_link).
"""
from __future__ import annotations

import sys

from twip_control.cores.config import load_control_config
from twip_drivers.backends.sim import BACKENDS, SimBackend
from twip_drivers.cores.imu import ImuConverter, to_wire
from twip_msgs_py import convert as cv
from twip_msgs_py.node_tools import ParamSpec, ShellNode, build_core, declare_tree, run_node

BACKEND = ParamSpec("backend", "sim", "where device readings come from", choices=BACKENDS)


class ImuDriver(ShellNode):
    def __init__(self):
        super().__init__("imu_driver", [BACKEND])
        cfg = load_control_config()["imu_driver"]["devices"]
        dev = declare_tree(self, {"imu": cfg["imu"]}, "devices.", "device")
        self.core = build_core(self.get_name(), ImuConverter.from_params, dev["imu"])
        self.pub = self.publisher("imu")
        self.backend = SimBackend(self, "device_imu",
                                  lambda m, **kw: cv.imu_from_msg(m, key="device_imu", **kw),
                                  self.on_reading)

    def on_reading(self, s: cv.ImuSample):
        self.mark_started()
        try:
            si = self.core.step(s.orientation, s.angular_velocity)
            q, w = to_wire(si)
            msg = cv.imu_to_msg(s.stamp_ns, q, w, s.linear_acceleration)
        except ValueError as e:  # e.g. pitch near 90 deg: yaw rate undefined
            self.reject("device_imu.rejected", str(e))
            return
        self.pub.publish(msg)
        self.tick_diagnostics(s.stamp_ns)


def main(args=None) -> int:
    return run_node(ImuDriver, args)


if __name__ == "__main__":
    sys.exit(main())
