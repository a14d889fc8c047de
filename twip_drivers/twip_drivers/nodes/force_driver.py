"""force_driver node: /device/handrail (FSR ADC counts) -> /handrail/{left,right}/wrench (N).

Thin shell over twip_drivers.cores.force.ForceConverter (the FSR divider curve inverted).
"""
from __future__ import annotations

import sys

from twip_control.cores.config import load_control_config
from twip_drivers.backends.sim import SimBackend
from twip_drivers.cores.force import ForceConverter
from twip_drivers.nodes.imu_driver import BACKEND
from twip_msgs_py import convert as cv
from twip_msgs_py.node_tools import ShellNode, build_core, declare_tree, run_node


class ForceDriver(ShellNode):
    def __init__(self):
        super().__init__("force_driver", [BACKEND])
        cfg = load_control_config()["force_driver"]["devices"]
        dev = declare_tree(self, {"fsr": cfg["fsr"]}, "devices.", "device")
        self.core = build_core(self.get_name(), ForceConverter.from_params, dev["fsr"])
        self.pub_l = self.publisher("handrail_left")
        self.pub_r = self.publisher("handrail_right")
        self.backend = SimBackend(
            self, "device_handrail",
            lambda m, **kw: cv.joints_from_msg(m, "device_handrail", require=("effort",), **kw),
            self.on_reading)

    def on_reading(self, s: cv.JointSample):
        self.mark_started()
        try:
            f_l, f_r = self.core.step(*s.effort)
            ml = cv.force_to_msg("handrail_left", s.stamp_ns, f_l)
            mr = cv.force_to_msg("handrail_right", s.stamp_ns, f_r)
        except ValueError as e:
            self.reject("device_handrail.rejected", str(e))
            return
        self.pub_l.publish(ml)
        self.pub_r.publish(mr)
        self.tick_diagnostics(s.stamp_ns)


def main(args=None) -> int:
    return run_node(ForceDriver, args)


if __name__ == "__main__":
    sys.exit(main())
