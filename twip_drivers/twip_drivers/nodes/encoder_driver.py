"""encoder_driver node: absolute encoder counts -> wheel angles (rad) and rates (rad/s).

Thin shell over twip_drivers.cores.encoder.EncoderConverter (unwrapping, backward-difference rate).
The rate spans the readings this node refused since the last accepted one (the ``glitch``
fault's two impossible counts: 3 periods, not 3x the rate; a message the contract's check
refuses counts too). It does not come from the stamps:
with mcu_bridge's ``stamp_source: clock`` a stamp is the period a frame arrived in, so a slow MCU
crystal or transport jitter leaves a period without a frame while the counts moved one MCU
period (a rate from the stamps' distance read 0.5x). A reading lost on the way (DDS) is not
seen: the next rate is 2x for that sample. With mcu_bridge's ``stamp_source: mcu_time`` the
stamps are the MCU's own sample times, and ``rate_from_stamps: true`` takes the stamps' distance
instead: a frame lost on the serial link (N of them: N+1 times the rate) is then counted. A stamp not newer than the last accepted one is
refused (counted, nothing else changes); after a stamp gap beyond the core's
``max_gap_periods`` the reading only re-anchors the unwrap and is not published (the wheel may
have turned half a turn: no trustworthy rate), the next one is.
"""
from __future__ import annotations

import sys

from diagnostic_msgs.msg import DiagnosticStatus

from twip_control.cores.config import load_control_config
from twip_drivers.backends.sim import SimBackend
from twip_drivers.cores.encoder import EncoderConverter
from twip_drivers.nodes.imu_driver import BACKEND
from twip_msgs_py import convert as cv
from twip_msgs_py.node_tools import ParamSpec, ShellNode, build_core, declare_tree, run_node


class EncoderDriver(ShellNode):
    def __init__(self):
        super().__init__("encoder_driver", [BACKEND, ParamSpec(
            "rate_from_stamps", False, "the wheel rate spans the stamps' distance (true: for "
            "mcu_bridge's stamp_source mcu_time, whose stamps are the MCU's own sample times, so "
            "a frame lost on the link is counted; false: one period plus the readings refused, "
            "right for stamp_source clock, whose stamps can skip a period)")])
        cfg = load_control_config()["encoder_driver"]["devices"]
        dev = declare_tree(self, {"encoder": cfg["encoder"]}, "devices.", "device")
        self.core = build_core(self.get_name(), EncoderConverter.from_params, dev["encoder"],
                               self.dt)
        self.pub = self.publisher("joint_states")
        self.backend = SimBackend(self, "device_encoders", self._parse, self.on_reading)
        self.last_stamp = None  # of the last reading the core accepted
        self.refused_since = 0  # readings the core refused since then
        self.count("device_encoders.stamp_not_newer", 0)
        self.count("encoder.reanchored", 0)

    def _parse(self, m, **kw):
        """The contract's check; a reading it refuses (NaN counts, a bad stamp) is a sample the
        next rate spans too, as one the core refuses (it read 2x the rate after a NaN)."""
        try:
            return cv.joints_from_msg(m, "device_encoders", require=("position",), **kw)
        except Exception:
            self.refused_since += 1
            raise

    def on_reading(self, s: cv.JointSample):
        self.mark_started()
        last = self.last_stamp
        if last is not None and s.stamp_ns <= last:  # a repeat or reordered message
            self.count("device_encoders.stamp_not_newer")
            self.reject("device_encoders.rejected",
                        f"/device/encoders stamp {s.stamp_ns * 1e-9:.6f} s is not newer than the "
                        f"last accepted {last * 1e-9:.6f} s: refused")
            return
        gap = 1.0 if last is None else (s.stamp_ns - last) / self.period_ns
        if gap > self.core.max_gap_periods or self.p["rate_from_stamps"]:
            periods = gap
        else:
            periods = 1 + self.refused_since
        try:
            w = self.core.step(*s.position, periods)
        except ValueError as e:  # counts outside the encoder's range: the core is unchanged
            self.refused_since += 1
            self.reject("device_encoders.rejected", str(e))
            return
        self.last_stamp, self.refused_since = s.stamp_ns, 0
        if w is None:  # a gap too long to trust the unwrap: re-anchored, nothing published
            self.count("encoder.reanchored")
            self.last_error = (f"/device/encoders: {gap:g} periods since the last reading "
                               f"(> {self.core.max_gap_periods:g}): re-anchored, no rate")
            self.get_logger().warning(self.last_error, throttle_duration_sec=1.0)
            return
        try:
            msg = cv.joints_to_msg("joint_states", s.stamp_ns, position=(w.angle_l, w.angle_r),
                                   velocity=(w.rate_l, w.rate_r))
        except ValueError as e:
            self.reject("device_encoders.rejected", str(e))
            return
        self.pub.publish(msg)
        self.tick_diagnostics(s.stamp_ns)


    def diagnostics_level(self) -> tuple:
        """The shared rules, and WARN once a reading had to re-anchor (a gap: lost samples),
        as a rejected one does."""
        level, message = super().diagnostics_level()
        if level == DiagnosticStatus.OK and self.counts.get("encoder.reanchored"):
            return DiagnosticStatus.WARN, self.last_error
        return level, message


def main(args=None) -> int:
    return run_node(EncoderDriver, args)


if __name__ == "__main__":
    sys.exit(main())
