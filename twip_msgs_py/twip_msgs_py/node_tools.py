"""The shared shell of every node: parameters from a schema, validated inputs, /diagnostics, main.

Why one toolkit: every node must refuse bad configuration with the key and the reason, validate
and count every message it receives, report the same diagnostics, and shut down the same way on
SIGINT/SIGTERM. Writing that once keeps the node modules thin shells over their cores.
"""
from __future__ import annotations

import dataclasses
import math
import os
import sys
import time
import traceback
from typing import Any, Callable, Optional, Sequence

import rclpy
from diagnostic_msgs.msg import DiagnosticStatus
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterType, SetParametersResult)
from rclpy.exceptions import (InvalidParameterTypeException, InvalidParameterValueException,
                              ParameterUninitializedException)
from rclpy.node import Node

from twip_msgs_py import contract
from twip_msgs_py import convert as cv
from twip_msgs_py.config_check import ConfigFileError
from twip_msgs_py.config_comments import describe
from twip_msgs_py.paths import config_dir
from twip_msgs_py.qos import qos_profile
from twip_msgs_py.units import choices_for, out_of_range, range_for
from twip_msgs_py.units import has_name_range as _table_has

_PTYPE = {float: ParameterType.PARAMETER_DOUBLE, int: ParameterType.PARAMETER_INTEGER,
          bool: ParameterType.PARAMETER_BOOL, str: ParameterType.PARAMETER_STRING}


class ConfigError(ValueError):
    """A configuration value the node refuses; the text names the parameter and the reason."""


@dataclasses.dataclass(frozen=True)
class ParamSpec:
    """One declared parameter: type, default, meaning, and the values it may take."""

    name: str
    default: Any
    description: str
    lo: Optional[float] = None  # inclusive range for numbers
    hi: Optional[float] = None
    choices: Optional[Sequence] = None
    read_only: bool = True  # most parameters shape the cores and are fixed after start-up

    @property
    def ptype(self):
        return type(self.default)

    def check(self, value) -> Optional[str]:
        """None if ``value`` is acceptable, else the reason it is not."""
        t = self.ptype
        if t is float and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        if not isinstance(value, t) or (t is int and isinstance(value, bool)):
            return f"expected {t.__name__}, got {type(value).__name__} {value!r}"
        if t is float and not math.isfinite(value):
            return f"{value!r} is not finite"
        if (self.lo is not None and value < self.lo) or (self.hi is not None and value > self.hi):
            return f"{value!r} is outside {self.range_text()}"
        if self.choices is not None and value not in self.choices:
            return f"{value!r} is not one of {list(self.choices)}"
        return None

    def range_text(self) -> str:
        """The range as a reader writes it: (0, 45] for "> 0 and <= 45", [0, inf) unbounded."""
        from twip_msgs_py.units import POSITIVE
        lo = "(-inf" if self.lo is None else ("(0" if self.lo == POSITIVE else f"[{self.lo:g}")
        if self.hi is None:
            hi = "inf)"
        else:  # an open bound is stored as the float just below it (units.below)
            up = math.nextafter(self.hi, math.inf)
            hi = f"{up:g})" if float(f"{up:g}") == up and float(f"{self.hi:g}") != self.hi \
                else f"{self.hi:g}]"
        return f"{lo}, {hi}"

    def descriptor(self) -> ParameterDescriptor:
        d = ParameterDescriptor(name=self.name, type=_PTYPE[self.ptype],
                                description=self.description, read_only=self.read_only)
        if self.choices is not None:
            d.additional_constraints = f"one of {list(self.choices)}"
        if self.ptype is float and (self.lo is not None or self.hi is not None):
            d.floating_point_range = [FloatingPointRange(
                from_value=float(-sys.float_info.max if self.lo is None else self.lo),
                to_value=float(sys.float_info.max if self.hi is None else self.hi), step=0.0)]
        if self.ptype is int and (self.lo is not None or self.hi is not None):
            d.integer_range = [IntegerRange(
                from_value=int(-2**63 if self.lo is None else self.lo),
                to_value=int(2**63 - 1 if self.hi is None else self.hi), step=1)]
        return d


def declare_params(node: Node, specs: Sequence[ParamSpec]) -> dict:
    """Declare every parameter with its descriptor; refuse invalid values, naming the key.
    A parameter whose key carries a comment in config/ is described by that comment.

    Returns {name: value}. Later ``set_parameters`` calls go through the same checks and are
    refused with the reason (read-only parameters are refused by rclpy itself).
    """
    # the comment on the key's line in config/ is its description, where the files have it
    try:
        cdir = config_dir()
    except OSError:  # no config/ folder: the specs' own texts
        cdir = None
    if cdir is not None:
        specs = [dataclasses.replace(s, description=d) if d else s
                 for s in specs for d in (describe(node.get_name(), s.name, cdir),)]
    specs = [_with_table_range(node.get_name(), s) for s in specs]
    by_name = {s.name: s for s in specs}
    values = {}
    overrides = getattr(node, "_parameter_overrides", {})  # -p name:=value, parameter files
    for s in specs:
        given = overrides.get(s.name)
        reason = None if given is None else s.check(given.value)
        if reason:  # said here in the range's own terms (rclpy's text prints 2.2e-308 for > 0)
            raise ConfigError(f"{node.get_name()}: parameter {s.name!r}: {reason}")
        try:
            p = node.declare_parameter(s.name, s.default, s.descriptor())
        except (InvalidParameterTypeException, InvalidParameterValueException,
                ParameterUninitializedException) as e:
            raise ConfigError(f"{node.get_name()}: parameter {s.name!r}: {e}") from None
        v = p.value
        reason = s.check(v)
        if reason:
            raise ConfigError(f"{node.get_name()}: parameter {s.name!r}: {reason}")
        values[s.name] = float(v) if s.ptype is float else v

    sim_time = node.get_parameter("use_sim_time").value if node.has_parameter(
        "use_sim_time") else None

    def _on_set(params):
        for p in params:
            if p.name == "use_sim_time" and sim_time is not None and p.value != sim_time:
                # the nodes choose /clock or wall timers, and the simulation-only checks, at
                # start-up: switching the clock under them would judge every input stale
                return SetParametersResult(successful=False, reason=(
                    f"use_sim_time: {p.value!r}: read at start-up only (now {sim_time!r}); "
                    "restart the node with the new value"))
            s = by_name.get(p.name)
            if s is None:
                continue
            reason = s.check(p.value)
            if reason:
                return SetParametersResult(successful=False, reason=f"{p.name}: {reason}")
        for p in params:
            if p.name in values:
                values[p.name] = p.value
        return SetParametersResult(successful=True)

    node.add_on_set_parameters_callback(_on_set)
    return values


def _with_table_range(node_name: str, s: ParamSpec) -> ParamSpec:
    """A number declared without a range gets the one twip_msgs_py.units has for its name (and
    its choices), e.g. the serial parameters of the bridges."""
    if s.ptype not in (int, float) or s.lo is not None or s.hi is not None:
        return s
    lo, hi = range_for(s.name, node_name)
    if lo is None and hi is None or not _table_has(s.name, node_name):
        return s
    if s.ptype is int:
        lo, hi = (None if lo is None else math.ceil(lo)), (None if hi is None else math.floor(hi))
    ch = s.choices if s.choices is not None else choices_for(s.name, node_name)
    return dataclasses.replace(s, lo=lo, hi=hi, choices=ch)


def declare_mapping(node: Node, prefix: str, defaults: dict, description: str) -> dict:
    """Declare a block of float parameters ``prefix.name`` (e.g. the plant's Table 1 values)."""
    specs = [ParamSpec(f"{prefix}.{k}", float(v), f"{description}: {k}")
             for k, v in defaults.items()]
    got = declare_params(node, specs)
    return {k: got[f"{prefix}.{k}"] for k in defaults}


def flatten(tree: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in tree.items():
        name = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(flatten(v, name + "."))
        else:
            out[name] = v
    return out


def unflatten(flat: dict) -> dict:
    out: dict = {}
    for name, v in flat.items():
        d = out
        *path, leaf = name.split(".")
        for p in path:
            d = d.setdefault(p, {})
        d[leaf] = v
    return out


def declare_tree(node: Node, tree: dict, prefix: str = "", description: str = "",
                 skip: Sequence[str] = ()) -> dict:
    """Declare every leaf of a config tree (its file value as the default, its type fixed,
    numbers with the range of twip_msgs_py.units (by name, else by unit suffix), the comment on
    its line in config/ as its description);
    returns the tree of the values the node got."""
    specs = []
    for name, v in flatten(tree, prefix).items():
        if any(name.startswith(s) for s in skip) or isinstance(v, (list, tuple)) or v is None:
            continue
        num = isinstance(v, (int, float)) and not isinstance(v, bool)
        lo, hi = range_for(name, node.get_name()) if num else (None, None)
        if isinstance(v, int) and not isinstance(v, bool):  # an integer range for an integer
            lo = None if lo is None else math.ceil(lo)
            hi = None if hi is None else math.floor(hi)
        bad = out_of_range(name, v, node.get_name()) if num else None
        if bad:  # the file itself is out of range: refuse
            raise ConfigError(f"{node.get_name()}: config value {bad}")
        specs.append(ParamSpec(name, v, f"{description} {name}".strip(), lo=lo, hi=hi))
    vals = declare_params(node, specs)
    tree_out = unflatten(vals)
    return tree_out[prefix.rstrip(".")] if prefix else tree_out


def design_rate_hz() -> float:
    """The control rate of config/design.yaml (``design.rate_hz``): the default of every node."""
    from twip_msgs_py.paths import read_param_key
    path = config_dir() / "design.yaml"
    rate = read_param_key(path, "design").get("rate_hz")
    if isinstance(rate, bool) or not isinstance(rate, (int, float)) or not rate > 0:
        raise ConfigError(f"{path}: design.rate_hz={rate!r}: expected a rate > 0 Hz")
    return float(rate)


COMMON_PARAMS = [
    ParamSpec("max_age", 0.1, "inputs older than this (sim time) are rejected as stale, s",
              lo=0.0, hi=10.0),
    ParamSpec("max_future", 0.05, "inputs stamped further ahead of the node clock are rejected, s"
              " (/clock and data travel separately, so a small lead is normal)", lo=0.0, hi=10.0),
    ParamSpec("deadline", 0.02, "wall time budget from the first input of a sample to the "
              "output, s; exceeding it counts as a missed deadline", lo=1e-4, hi=10.0),
    ParamSpec("diagnostics_period", 1.0, "period of /diagnostics, s (sim time; the recorder: "
              "wall time)", lo=0.01, hi=60.0),
    ParamSpec("stall_gap", 0.075, "wall s without any callback of this node that count as a "
              "stall of the node itself (the scheduler or the VM did not run it); its input "
              "timeouts then restart at the stall's end, because what arrived meanwhile is still "
              "queued behind the callback that notices it (at least twice its timeout tick)",
              lo=0.01, hi=10.0),
    ParamSpec("recorder_node", "", "name of a recorder that must be matched to every contract "
              "topic this node publishes before it reports ready (the launcher sets it when it "
              "records a run, so the bag has sample 0); empty: none", read_only=True),
]


def _compatible(offered, requested) -> bool:
    """Would a subscription with ``requested`` QoS match a publisher offering ``offered``?
    (Only the two policies in which the contract's profiles differ. Not rclpy's
    ``qos_check_compatible``: on a discovered endpoint's profile it reports a deadline and a
    liveliness lease that the local default lacks, an ERROR for every pair, measured.)"""
    from rclpy.qos import DurabilityPolicy, ReliabilityPolicy
    if (offered.reliability == ReliabilityPolicy.BEST_EFFORT
            and requested.reliability == ReliabilityPolicy.RELIABLE):
        return False
    return not (offered.durability == DurabilityPolicy.VOLATILE
                and requested.durability == DurabilityPolicy.TRANSIENT_LOCAL)


class ShellNode(Node):
    """A node of the graph: common parameters, validated subscriptions, counted diagnostics."""

    def __init__(self, name: str, specs: Sequence[ParamSpec] = (),
                 common: Optional[Sequence[str]] = None, **kw):
        """``common``: the names of the COMMON_PARAMS this node uses (default: all). Only those
        are declared, so `ros2 param list` shows no parameter that does nothing; the others
        keep their defaults in ``self.p``."""
        super().__init__(name, **kw)
        rate = ParamSpec("design.rate_hz", design_rate_hz(), "control rate, Hz "
                         "(config/design.yaml; Section 2: T_s = 0.025 s)", lo=1.0, hi=10000.0)
        names = {s.name for s in COMMON_PARAMS}
        if common is not None and not set(common) <= names:
            raise ConfigError(f"{name}: common parameter(s) {sorted(set(common) - names)} are "
                              f"not among {sorted(names)}")
        used = [s for s in COMMON_PARAMS if common is None or s.name in common]
        self.p = declare_params(self, [rate] + used + list(specs))
        for s in COMMON_PARAMS:
            self.p.setdefault(s.name, s.default)
        self.dt = 1.0 / self.p["design.rate_hz"]
        self.period_ns = cv.period_to_ns(self.dt)
        self.counts: dict[str, int] = {}
        self.last_error: str = ""
        self._reject_keys: set = set()  # counters reject() counted (each makes /diagnostics WARN)
        self._reject_logged: dict = {}  # counter -> monotonic time of its last log line
        self._reject_report_at = -math.inf  # monotonic time of the last report reject() sent
        self.missed_deadlines = 0
        self._diag_pub = self.create_publisher(
            contract.topic("diagnostics").msg_class(), contract.topic("diagnostics").name,
            qos_profile(contract.topic("diagnostics")))
        self._next_diag_ns = 0
        self._pubs = {}
        self._subs = {}
        self.started = False
        # a stall of this process (ShellNode.note_running): wall time of the last callback and
        # of the end of the last stall; input timeouts do not count time before resumed_at
        self._last_run: Optional[float] = None
        self.resumed_at = -math.inf
        self._stall_gap = self.p["stall_gap"]
        self.counts["self_stalls"] = 0
        # Until the first sample arrives, report on a wall-clock timer whether every endpoint has
        # matched its peers: the simulator starts sample 0 only when every node says so, so no
        # sample of a lockstep run is lost to discovery.
        from rclpy.clock import Clock, ClockType, JumpThreshold
        from rclpy.duration import Duration
        self._ready_timer = self.create_timer(0.1, self._report_ready,
                                              clock=Clock(clock_type=ClockType.STEADY_TIME))
        # sim time that runs backwards (/clock restarted): reported, never acted on silently
        self._jump_handle = self.get_clock().create_jump_callback(
            JumpThreshold(min_forward=None, min_backward=Duration(nanoseconds=-self.period_ns),
                          on_clock_change=False), post_callback=self._on_time_jumped_back)

    # ---------------------------------------------------------------- time
    def now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    def _on_time_jumped_back(self, info) -> None:
        """Sim time went back by more than one period: /clock restarted (plant_sim or a bag
        replay started again) under a running graph. Why only a report: every stage keeps the
        state of the old run (unwrapped wheel angles, integrators, hold point, the supervisor's
        latches) and judges stamps against it, and no automatic reset of a controller is safe
        on a robot; so the node says it loudly (an ERROR log line, /diagnostics ERROR with
        ``clock.jumped_back``) and a new run needs a new graph. The diagnostics schedule,
        which runs on stamps, starts again at the new time."""
        self.count("clock.jumped_back")
        back = -info.delta.nanoseconds * 1e-9
        self.last_error = (f"sim time jumped back by {back:.3f} s to {self.now_ns() * 1e-9:.3f} s "
                           "(/clock restarted): this node keeps the old run's state; restart "
                           "the graph for a new run")
        self.get_logger().error(self.last_error)
        self._next_diag_ns = 0
        self.publish_diagnostics()

    # ---------------------------------------------------------------- io
    def publisher(self, key: str, required: bool = True):
        t = contract.topic(key)
        pub = self.create_publisher(t.msg_class(), t.name, qos_profile(t))
        if required:
            self._pubs[key] = pub
        return pub

    def matched(self) -> dict:
        """{topic key: matched peer count} of every required endpoint."""
        out = {f"pub:{k}": p.get_subscription_count() for k, p in self._pubs.items()}
        out.update({f"sub:{k}": s.get_publisher_count() for k, s in self._subs.items()})
        return out

    def ready(self) -> bool:
        return all(v > 0 for v in self.matched().values()) and not self.unrecorded()

    def unrecorded(self) -> list:
        """Contract topics this node publishes that ``recorder_node`` has not matched yet.

        Why: the recorder is one more subscriber. A publisher that some other node already
        matched is "ready", and without this check a lockstep run could start (and, at 5x
        real time, publish a hundred samples) before the recorder's discovery of it completes.
        Matched means: the recorder's subscription is in this node's graph view and every
        discovered compatible subscription is matched (rclpy does not name the matched ones).
        """
        rec = self.p.get("recorder_node", "")
        if not rec:
            return []
        names = {t.name for t in contract.TOPICS.values()}
        out = []
        for pub in list(self._pubs.values()) + [self._diag_pub]:
            topic = pub.topic_name
            if topic not in names:  # remapped off the contract (emulated devices): not recorded
                continue
            subs = [i for i in self.get_subscriptions_info_by_topic(topic)
                    if _compatible(pub.qos_profile, i.qos_profile)]
            seen = any(i.node_name == rec for i in subs)
            if not seen or pub.get_subscription_count() < len(subs):
                out.append(topic)
        return out

    def _report_ready(self):
        if self.started:
            self._ready_timer.cancel()
            return
        if not getattr(self, "_said_ready", False) and self.ready():
            self._said_ready = True
            self.get_logger().info(f"ready: {len(self.matched())} endpoints matched")
        self.publish_diagnostics(0)

    def mark_started(self):
        """The first sample arrived: stop the readiness reports."""
        if not self.started:
            self.started = True
            self._ready_timer.cancel()

    def timeout_timer(self, timeout_s: float, callback: Callable):
        """A wall-clock (steady) timer for a stage's input timeout: it ticks at half the
        timeout, within [5, 50] ms, so an incomplete sample is decided at most 1.5 timeouts
        after its first input, with few wake-ups (sim time may stand still: not a ROS timer).
        Each tick notes that the node runs (``note_running``); ``stall_gap`` is kept at least
        twice the tick, so a node that only ticks is never taken for a stalled one."""
        from rclpy.clock import Clock, ClockType
        tick = min(max(timeout_s / 2.0, 0.005), 0.05)
        self._stall_gap = max(self._stall_gap, 2.0 * tick)

        def _tick():
            self.note_running()
            callback()
        return self.guarded_timer(tick, _tick, Clock(clock_type=ClockType.STEADY_TIME))

    def guarded_timer(self, period_s: float, callback: Callable, clock=None):
        """``create_timer`` whose callback cannot end the node: an exception is counted as
        ``timer.handler_errors`` (/diagnostics ERROR, the first traceback logged), as a failing
        subscription handler is, and the next tick runs. Unguarded, it would leave the
        executor's spin and end the process: for the mixer, the motors to the bridge's 0 V."""
        def _guarded():
            try:
                callback()
            except Exception as e:  # noqa: BLE001  one bad tick must not end the node
                self._handler_error("timer", e, where=getattr(callback, "__name__", "timer"))
        return self.create_timer(period_s, _guarded, clock=clock)

    def note_running(self) -> float:
        """Called by every callback of the node (subscriptions, timeout ticks); returns the wall
        time. A gap longer than ``stall_gap`` since the previous callback means this process
        was not running (a VM pause, the scheduler): the inputs that came meanwhile are queued
        behind this callback, so ``resumed_at`` is set and input timeouts restart from it.
        Why: a clean 30-min soak saw a 120 ms stall of several nodes; on resuming, the
        supervisor took the IMU samples still in its queue for missing ones, judged the IMU
        stale and turned the motors off while walking (docs/safety.md, "A stall of the node
        itself")."""
        now = time.monotonic()
        if self._last_run is not None and now - self._last_run > self._stall_gap:
            self.resumed_at = now
            self.counts["self_stalls"] += 1
        self._last_run = now
        return now

    def just_resumed(self, window_s: float) -> bool:
        """True within ``window_s`` wall seconds of the end of a stall of this node."""
        return time.monotonic() - self.resumed_at < window_s

    def subscribe(self, key: str, parse: Callable, handle: Callable, check_age=True,
                  required: bool = True, depth: Optional[int] = None):
        """Subscribe to ``key``; each message is parsed by ``parse(msg, now_ns, max_age,
        max_future)`` (a ``convert.*_from_msg``); a ContractError counts as a rejection and is
        logged (throttled); a good value goes to ``handle(value)``. ``check_age``: True (the
        node's max_age and max_future), "future" (any age, but not beyond max_future: a message
        that waits for the sample of its stamp, such as a goal or the supervisor's decision) or
        False (``parse(msg)`` only). ``depth``: this reader's history instead of the contract's
        (not part of QoS matching): a latched level read with depth 1 keeps only the newest of
        the messages that came while the node was busy, and a short pulse would be lost."""
        t = contract.topic(key)
        self.counts[f"{key}.received"] = 0
        self.counts[f"{key}.rejected"] = 0

        def _cb(msg):
            self.note_running()
            self.counts[f"{key}.received"] += 1
            try:
                if check_age:
                    max_age = math.inf if check_age == "future" else self.p["max_age"]
                    value = parse(msg, now_ns=self.now_ns(), max_age=max_age,
                                  max_future=self.p["max_future"])
                else:
                    value = parse(msg)
            except cv.ContractError as e:
                self.reject(f"{key}.rejected", str(e))
                return
            try:
                handle(value)
            except Exception as e:  # noqa: BLE001  one bad sample must not end the node
                self._handler_error(key, e)

        qos = qos_profile(t)
        if depth is not None:
            qos.depth = int(depth)
        sub = self.create_subscription(t.msg_class(), t.name, _cb, qos)
        if required:
            self._subs[key] = sub
        return sub

    def _handler_error(self, key: str, e: Exception, where: Optional[str] = None) -> None:
        """A message that passed its checks but failed in the node's handler (e.g. a value
        that overflows downstream), or a timer tick that failed (``where``: its callback):
        counted as ``KEY.handler_errors``, /diagnostics ERROR, the first one per key logged
        with its traceback; the node keeps running."""
        name = f"{key}.handler_errors"
        first = name not in self.counts
        self.count(name)
        src = contract.topic(key).name if where is None else where
        self.last_error = f"{src}: {type(e).__name__}: {e}"
        if first:
            what = "handling a message" if where is None else f"the timer tick {where}"
            self.get_logger().error(f"{what} failed (counted in {name}; the node keeps "
                                    f"running):\n{traceback.format_exc()}")
        else:
            self.get_logger().error(self.last_error, throttle_duration_sec=1.0)

    def count(self, name: str, n: int = 1) -> None:
        self.counts[name] = self.counts.get(name, 0) + n

    def reject(self, counter: str, reason: str) -> None:
        """An input refused (by the contract's check or a node's own): counted in ``counter``
        (any counter counted here makes /diagnostics WARN), kept as ``last_error`` and logged,
        throttled to one line a second per counter (rclpy's throttle is per call site: one
        topic refusing steadily hid every other topic's reason), so a refusal is never silent.
        A /diagnostics report is due by the clock too: a node whose every input is refused
        publishes nothing, and its last report said OK."""
        self.count(counter)
        self._reject_keys.add(counter)
        self.last_error = reason
        now = time.monotonic()
        if now - self._reject_logged.get(counter, -math.inf) >= 1.0:
            self._reject_logged[counter] = now
            self.get_logger().warning(f"rejected: {reason}")
        # on the wall clock, apart from the stamp schedule (which the outputs drive)
        if now - self._reject_report_at >= self.p["diagnostics_period"]:
            self._reject_report_at = now
            self.publish_diagnostics()

    # ---------------------------------------------------------------- diagnostics
    def diagnostics_values(self) -> dict:
        """Override to add node-specific values."""
        return {}

    def diagnostics_level(self) -> tuple:
        """(level, message) of /diagnostics: ERROR after sim time jumped back or a handler
        error, WARN after missed deadlines or rejected messages, else OK. Override to add a
        node's own rules (call this for the shared ones)."""
        rejected = sum(v for k, v in self.counts.items()
                       if k.endswith(".rejected") or k in self._reject_keys)
        if self.counts.get("clock.jumped_back"):
            return DiagnosticStatus.ERROR, "sim time jumped back: restart the graph"
        if any(v for k, v in self.counts.items() if k.endswith(".handler_errors")):
            return DiagnosticStatus.ERROR, self.last_error
        if self.missed_deadlines or rejected:
            return DiagnosticStatus.WARN, (self.last_error or "missed deadlines")
        return DiagnosticStatus.OK, "ok"

    def diagnostics_stamp(self) -> int:
        """The stamp of a /diagnostics report published without one: the node's clock."""
        return self.now_ns()

    def publish_diagnostics(self, stamp_ns: Optional[int] = None) -> None:
        stamp_ns = self.diagnostics_stamp() if stamp_ns is None else stamp_ns
        values = dict(self.counts)
        values["missed_deadlines"] = self.missed_deadlines
        values["ready"] = int(self.started or self.ready())
        values.update(self.diagnostics_values())
        level, message = self.diagnostics_level()
        if self.last_error:
            values["last_error"] = self.last_error
        self._diag_pub.publish(cv.diagnostics_to_msg(max(0, stamp_ns), self.get_name(), level,
                                                     message[:200], values))

    def tick_diagnostics(self, stamp_ns: int) -> None:
        """Publish /diagnostics when sample time crosses the next diagnostics period."""
        if stamp_ns >= self._next_diag_ns:
            self._next_diag_ns = stamp_ns + cv.period_to_ns(self.p["diagnostics_period"])
            self.publish_diagnostics(stamp_ns)

    def on_shutdown(self) -> None:
        """Override for end-of-run work (flush files); called once before the node is destroyed."""


class Stage:
    """Wall-time deadline bookkeeping of one sample through a stage (first input -> output)."""

    def __init__(self, node: ShellNode):
        self.node = node
        self._t0: dict[int, float] = {}

    def input(self, stamp_ns: int) -> None:
        self._t0.setdefault(stamp_ns, time.perf_counter())
        if len(self._t0) > 64:
            for s in sorted(self._t0)[:-32]:
                del self._t0[s]

    def done(self, stamp_ns: int) -> None:
        t0 = self._t0.pop(stamp_ns, None)
        if t0 is not None and time.perf_counter() - t0 > self.node.p["deadline"]:
            self.node.missed_deadlines += 1


def build_core(node_name: str, fn: Callable, *args, **kw):
    """Construct a core; its validation error (a ValueError naming the key) becomes a
    ConfigError, so the node exits with the reason instead of a traceback."""
    try:
        return fn(*args, **kw)
    except (ValueError, TypeError, KeyError) as e:
        text = str(e)  # the cores' errors name the full key, which starts with the node's name
        raise ConfigError(text if text.startswith(f"{node_name}.") or
                          text.startswith(f"{node_name}:") else f"{node_name}: {text}") from None


def make_executor():
    """rclpy's EventsExecutor (TWIP_EXECUTOR=single: the SingleThreadedExecutor).

    Measured in rclpy 7.1.6: about 1.6x faster per lockstep sample than SingleThreadedExecutor.
    Its ``spin()`` ignored SIGINT/SIGTERM and spun a core, so run_node drives it with
    ``spin_once(timeout)`` in a loop, which stops on signals and idles at low CPU.
    """
    if os.environ.get("TWIP_EXECUTOR", "events") == "events":
        try:
            from rclpy.experimental import EventsExecutor
            return EventsExecutor()
        except ImportError:
            pass
    return rclpy.executors.SingleThreadedExecutor()


PARENT_ENV = "TWIP_PARENT_PID"  # set by the launcher for the nodes it starts


def parent_watch() -> Callable[[], bool]:
    """A check, cheap enough for every turn of a spin loop, that is true once the process that
    started this node with ``TWIP_PARENT_PID`` has gone (this process was re-parented): the
    launcher was killed (SIGKILL, a closed terminal) and cannot stop its graph any more, whose
    nodes run in their own sessions. Always false without the variable (`ros2 run`, a launch
    file): then whoever started the node stops it."""
    raw = os.environ.get(PARENT_ENV, "")
    try:
        parent = int(raw)
    except ValueError:
        return lambda: False
    state = {"next": 0.0, "gone": False}

    def gone() -> bool:
        now = time.monotonic()
        if now >= state["next"]:
            state["next"] = now + 0.25
            state["gone"] = os.getppid() != parent
        return state["gone"]
    return gone


def run_node(factory: Callable[[], ShellNode], args=None) -> int:
    """main() of every node: init, build (config errors exit 2 with the reason), spin, shut down.

    SIGINT and SIGTERM set a flag that ends the spin loop (rclpy's own handlers are off: they
    would shut the context down under a running callback), and so does ``node.done`` becoming
    true (plant_sim at the end of its run); then the node's ``on_shutdown`` runs and a final
    /diagnostics goes out while the context is still up, and the process exits 0.
    """
    import os
    import signal

    from rclpy.signals import SignalHandlerOptions
    # DDS discovery stays on this machine unless the user opted in (docs/deployment.md); this
    # covers nodes started directly (`ros2 run`, lib/<pkg>/<exe>), not only through `twip`.
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    stop = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.append(1))
    progress = _shutdown_watchdog()
    rclpy.init(args=sys.argv if args is None else args,
               signal_handler_options=SignalHandlerOptions.NO)
    node = None
    executor = None
    code = 0
    try:
        try:
            node = factory()
        except (ConfigError, ConfigFileError) as e:
            print(f"config error: {e}", file=sys.stderr, flush=True)
            return 2
        executor = make_executor()
        executor.add_node(node)
        quiet_gc()
        orphaned = parent_watch()
        while not stop and not getattr(node, "done", False):
            executor.spin_once(timeout_sec=0.05)
            if orphaned():
                node.get_logger().warning("the launcher that started this node is gone: "
                                          "stopping")
                break
    finally:
        if node is not None:
            progress["name"] = node.get_name()
            try:
                node.on_shutdown()
                node.publish_diagnostics()
            except Exception as e:  # noqa: BLE001 - shutdown must finish; report and exit non-zero
                print(f"{node.get_name()}: error during shutdown: {e!r}", file=sys.stderr)
                code = 1
            progress["stage"] = "teardown"
            progress["code"] = code
            _teardown(executor, node)
        if rclpy.ok():
            rclpy.shutdown()
    return code


def _teardown(executor, node) -> None:
    """Detach the node from the executor, stop the executor, then destroy the node (rclpy.spin's
    order: no callback can be dispatched into a node being destroyed).

    Why the timers: CI runs saw nodes of the emulated graph (imu_bridge, device_emulator) hang
    in ``destroy_node`` after their summary, holding the GIL (the shutdown watchdog's Python
    thread could not run), until the launcher SIGKILLed them and reported them dead.
    faulthandler's timer (a C thread) writes every thread's stack into the node's log after
    2.5 s; at TEARDOWN_ALARM_S the kernel ends the process with SIGALRM (its default action
    needs no Python code). Everything the node had to do (``on_shutdown``, the last
    /diagnostics) is done by then; the launcher reports such an exit as a hung teardown, exit 0
    (launcher.Graph.stop)."""
    import faulthandler
    import signal
    faulthandler.dump_traceback_later(2.5, exit=False)
    try:
        signal.signal(signal.SIGALRM, signal.SIG_DFL)
        signal.setitimer(signal.ITIMER_REAL, TEARDOWN_ALARM_S)
    except ValueError:  # not the main thread (a node run inside a test process): no alarm
        pass
    try:
        if executor is not None:
            try:
                executor.remove_node(node)
                executor.shutdown(timeout_sec=1.0)
            except Exception as e:  # noqa: BLE001 - the node is destroyed whatever happened
                print(f"{node.get_name()}: executor shutdown: {e!r}", file=sys.stderr)
        node.destroy_node()
    finally:
        faulthandler.cancel_dump_traceback_later()
        signal.setitimer(signal.ITIMER_REAL, 0.0)


def quiet_gc() -> None:
    """After start-up: move every object built so far out of the collector's reach and collect
    the young generation less often. Why: a full collection scans every live object (numpy,
    the rclpy types, the controller designs), a pause of milliseconds that lands on a
    sample's path at random; the per-sample garbage is short-lived and freed by reference
    counting anyway. ``TWIP_GC=default`` keeps Python's defaults."""
    import gc
    if os.environ.get("TWIP_GC", "") == "default":
        return
    gc.collect()
    gc.freeze()
    gc.set_threshold(10_000, 50, 1000)


SHUTDOWN_TIMEOUT_S = 4.0  # below the launcher's 5 s SIGINT grace
TEARDOWN_ALARM_S = 3.0  # DDS teardown bound (a GIL-holding hang); exit by SIGALRM


def _shutdown_watchdog() -> dict:
    """Exit the process if it has not finished ``SHUTDOWN_TIMEOUT_S`` after SIGINT/SIGTERM.

    Why: on a loaded machine a node was seen stuck after the stop signal (in the DDS teardown or
    a C-level wait that never returns to Python, so the Python handler cannot even run); the
    launcher then had to SIGKILL it and reported it as dead. The C-level signal handler still
    writes to the wakeup fd, so a thread reading it sees the signal whatever the main thread
    does. Exit code: the node's own (0) when only the teardown hung, 1 otherwise.
    """
    import signal
    import threading
    progress = {"stage": "running", "code": 1, "name": "node"}
    r, w = os.pipe()
    os.set_blocking(w, False)
    try:
        signal.set_wakeup_fd(w, warn_on_full_buffer=False)
    except ValueError:  # not the main thread (a node run inside a test process)
        os.close(r)
        os.close(w)
        return progress

    def watch():
        os.read(r, 1)
        time.sleep(SHUTDOWN_TIMEOUT_S)
        print(f"{progress['name']}: shutdown did not finish {SHUTDOWN_TIMEOUT_S:g} s after the "
              f"stop signal (stuck in {progress['stage']}); exiting", file=sys.stderr,
              flush=True)
        os._exit(progress["code"] if progress["stage"] == "teardown" else 1)
    threading.Thread(target=watch, daemon=True, name="shutdown-watchdog").start()
    return progress
