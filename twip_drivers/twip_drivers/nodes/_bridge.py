"""What the two serial bridge nodes share: parameters from config/devices.yaml, the serial.*
parameter block for F's backend factory, sample stamps on the control grid, and /diagnostics
that report the link (a closed port is an ERROR, new serial faults a WARN).

Why stamps on the grid: the graph pairs the inputs of a sample by exact stamp (docs/
architecture.md), but a serial device has no notion of the simulator's sample k. A bridge stamps
each reading with its clock (sim time under use_sim_time, else system time) rounded down to the
control period, so the IMU and the MCU readings of one period carry the same stamp k * T.
"""
from __future__ import annotations

from typing import Callable, Mapping

from rcl_interfaces.msg import ParameterDescriptor
from diagnostic_msgs.msg import DiagnosticStatus

from twip_drivers.cores._params import DeviceParamError
from twip_msgs_py import convert as cv
from twip_msgs_py.node_tools import ConfigError, ParamSpec, ShellNode, declare_params
from twip_msgs_py.units import has_name_range

# counters whose growth means the line or the device misbehaved (WARN until they stop growing)
FAULT_COUNTERS = ("serial_errors", "open_failures", "crc_errors", "length_errors",
                  "version_errors", "type_errors", "garbage_bytes", "frames_lost", "timeouts",
                  "stale_frames", "range_errors",
                  "bus_over_run", "error_status", "implausible", "mode_lost", "system_errors",
                  "silence_drops", "commands_not_sent")


def devices_config(node_name: str) -> dict:
    """The ros__parameters of ``node_name`` in config/devices.yaml ({} without a section)."""
    from twip_control.cores.config import read_param_file
    from twip_msgs_py.paths import config_dir
    path = config_dir() / "devices.yaml"
    if not path.is_file():
        return {}
    return read_param_file(path).get(node_name, {})


def declare_serial(node: ShellNode, defaults: Mapping, file_values: Mapping) -> dict:
    """Declare ``serial.<key>`` for every key of the backend factory (file value, else the
    factory default); list values (gyro_axes) as string arrays. Returns {key: value}."""
    specs, lists = [], {}
    merged = {"port": "", **defaults, **dict(file_values)}
    for k, v in merged.items():
        if k not in defaults and k != "port":
            raise ConfigError(f"{node.get_name()}: parameter 'serial.{k}' in config/devices.yaml"
                              f": unknown; known: {sorted(['port', *defaults])}")
        if isinstance(v, (list, tuple)):
            lists[k] = [str(x) for x in v]
            continue
        if isinstance(defaults.get(k), float) and isinstance(v, int):
            v = float(v)
        # a float without a range of its own in twip_msgs_py.units is >= 0; one with a range
        # gets it (lo 0 here used to hide it: response_timeout_s 0 was declared valid)
        tabled = has_name_range(f"serial.{k}")
        specs.append(ParamSpec(f"serial.{k}", v, f"serial device parameter {k} "
                               "(docs/protocol.md)",
                               lo=0.0 if isinstance(v, float) and not tabled else None))
    vals = {name[len("serial."):]: v for name, v in declare_params(node, specs).items()}
    for k, v in lists.items():
        p = node.declare_parameter(f"serial.{k}", v, ParameterDescriptor(
            description=f"serial device parameter {k} (docs/protocol.md)", read_only=True))
        vals[k] = list(p.value)
    return vals


def build_backend(node: ShellNode, factory: Callable, params: dict):
    """The backend from F's factory; a DeviceParamError names the node and the key."""
    try:
        return factory(params, where=f"{node.get_name()}.serial")
    except (DeviceParamError, ValueError, TypeError) as e:
        raise ConfigError(str(e)) from None


GRID_POLL_S = 0.002  # without sim time: how often a bridge checks whether a new period began


class BridgeNode(ShellNode):
    """A ShellNode owning one serial backend: readiness needs the port open, diagnostics carry
    the backend's counters (``serial.*``) and the link state."""

    backend = None

    def start_preparing(self) -> None:
        """Until the first sample, open (and configure) the device on a wall timer, so the
        node reports ready (plant_sim starts sample 0 only then) with its port already open."""
        from rclpy.clock import Clock, ClockType
        self._prep_timer = self.create_timer(0.1, self._prepare_tick,
                                             clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _prepare_tick(self) -> None:
        if self.started:
            self._prep_timer.cancel()
            return
        self.prepare()

    def prepare(self) -> None:
        """Override: bring the device up before the first sample."""
        self.guarded(self.backend.link.ensure_open)

    def guarded(self, fn, *args, passthrough=(), **kw):
        """Call a backend method; an exception it did not foresee closes the port (reopened
        later like after any I/O error) and is counted, instead of killing the node.
        ``passthrough``: exception types the caller handles (a refused value)."""
        try:
            return fn(*args, **kw)
        except passthrough:
            raise
        except Exception as e:  # noqa: BLE001 - the node must outlive a broken device
            self.count("backend.exceptions")
            self.last_error = f"{fn.__name__}: {e!r}"
            self.get_logger().error(f"backend error, reopening the port: {e!r}",
                                    throttle_duration_sec=1.0)
            self.backend.link.drop(repr(e))
            return None

    def link_ok(self) -> bool:
        return self.backend is not None and self.backend.link.is_open

    def ready(self) -> bool:
        return super().ready() and self.link_ok()

    def bridge_values(self) -> dict:
        """Override: node-specific values besides the backend counters."""
        return {}

    def fault_values(self) -> dict:
        """Override: node-level counts of lost samples; /diagnostics WARNs while one grows, as
        for the backend's FAULT_COUNTERS."""
        return {}

    def publish_diagnostics(self, stamp_ns=None) -> None:
        stamp_ns = self.now_ns() if stamp_ns is None else stamp_ns
        counters = self.backend.counters() if self.backend is not None else {}
        values = dict(self.counts)
        values["missed_deadlines"] = self.missed_deadlines
        values["ready"] = int(self.started or self.ready())
        values["port"] = self.backend.link.path if self.backend is not None else ""
        values["port_open"] = int(self.link_ok())
        values.update({f"serial.{k}": v for k, v in counters.items()})
        values.update(self.bridge_values())
        prev = getattr(self, "_prev_faults", {})
        faults = {**{k: counters.get(k, 0) for k in FAULT_COUNTERS}, **self.fault_values()}
        grew = sorted(k for k, v in faults.items() if v > prev.get(k, 0))
        self._prev_faults = faults
        dev_err = (getattr(self.backend, "last_error", "") or
                   (self.backend.link.last_error if self.backend is not None else ""))
        level, message = self.diagnostics_level()  # the shared rules (ShellNode)
        if not self.link_ok():
            level, message = DiagnosticStatus.ERROR, f"port closed: {dev_err or 'not opened'}"
        elif level != DiagnosticStatus.ERROR and grew:
            level, message = DiagnosticStatus.WARN, f"serial faults: {', '.join(grew)}" + (
                f"; {dev_err}" if dev_err else "")
        if self.last_error:
            values["last_error"] = self.last_error
        if dev_err:
            values["device_error"] = dev_err
        self._diag_pub.publish(cv.diagnostics_to_msg(max(0, stamp_ns), self.get_name(), level,
                                                     message[:200], values))

    def on_shutdown(self) -> None:
        if self.backend is not None:
            c = self.backend.counters()
            self.get_logger().info("summary: " + ", ".join(
                f"{k} {v}" for k, v in {**self.counts, **c}.items()
                if k.endswith((".published", "_sent", ".sent", "reconnects", "serial_errors",
                               "crc_errors", "garbage_bytes", "samples", "readings",
                               "timeouts", "zero_sent", "exceptions", "silence_drops",
                               "open_failures"))) + (
                f"; last device error: {self.backend.link.last_error}"
                if self.backend.link.last_error else ""))
            self.backend.close()
