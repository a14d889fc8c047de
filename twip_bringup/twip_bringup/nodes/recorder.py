"""recorder: record every topic of the contract into a rosbag2-compatible MCAP bag.

Run: ``ros2 run twip_bringup recorder --ros-args -p output_dir:=runs/demo``
(``twip launch --record DIR`` starts it this way).

Parameters (all read once at start; a value of the wrong type or out of range exits 2 with
``config error: recorder: parameter '<name>': ...``, as every node of the graph):
- ``output_dir`` (string): the bag folder to create; must not exist or be empty.
  Default "": ``./twip_<YYYYmmdd_HHMMSS>`` in the working directory.
- ``topics`` (string[]): contract keys (``imu``) or topic names (``/imu/data``) to record.
  Default empty: every topic of ``twip_msgs_py.contract.TOPICS``.
- ``flush_period_s`` (double, 0.05..1.0, default 0.8): every period (wall clock, also under
  use_sim_time) the open chunk is closed and fsynced and metadata.yaml is rewritten, so a killed
  recorder loses at most this much (plus in-flight messages); ``twip bag reindex DIR`` (run
  automatically by every twip reader) then completes the file.
- ``queue_depth`` (int, 1..100000, default 1000): subscriber history depth, so a burst from a
  lockstep run (faster than real time) waits in DDS instead of being dropped.
- ``config_files`` (string[]): parameter YAML files of the run, stored as MCAP attachments
  ``config/<file name>`` (media type application/yaml). Default empty: every ``*.yaml`` in
  ``twip_msgs_py.paths.config_dir()``. Every ``--params-file`` given to the recorder itself
  (e.g. the launcher's per-run overrides) is attached too, as ``params/<file name>``.
- ``run_info`` (string, default ""): free text (e.g. ``scenario=walk_assist mode=lockstep
  seed=1``), stored in the MCAP metadata record ``twip_run`` (key ``run_info``, with the
  recorder's parameters, start time and ROS_DOMAIN_ID) and in metadata.yaml ``custom_data``.
- The common parameters of every node (``twip_msgs_py.node_tools.COMMON_PARAMS``); the recorder
  uses ``diagnostics_period`` (s), on the wall clock.

Timestamps: log_time = the DDS receive time on the wall clock (as ``ros2 bag record`` without
``--use-sim-time``), publish_time = the publisher's source timestamp. Simulation time is in the
messages themselves (header stamps, /clock); analysis and ``twip replay --timing stamp`` use it.

Subscriptions use the contract's reliability and durability (a best-effort publisher needs a
best-effort reader) with ``queue_depth``; offered_qos_profiles in the bag are the contract's
profiles. The subscriptions exist as soon as the node is in the graph. A reliable topic loses
nothing once both sides have matched: the publisher sees the recorder (its subscription count),
and the recorder logs ``matched <topic>`` at debug level (``--log-level recorder:=debug``) when
its subscription first matches a publisher other than its own /diagnostics publisher, so a
test or tool that must not lose the first sample waits for both before publishing.

Lost messages are counted per topic, never dropped silently (``LossCounter``): from gaps in
the publisher's sequence numbers (a message the recorder never got, whether DDS lost it or the
subscription's ``queue_depth`` history overflowed; counted while the topic has one publisher,
after the first message received from it), and from the DDS ``message_lost`` event, which
Fast DDS raises for some losses only (measured with rmw_fastrtps_cpp, a 3000-message burst into
a slow reader: best effort, reader depth 5: no event for 2959 missing; reliable, depth 5 on both
sides: events for 726 of 2925 missing).
Each loss is logged as a warning; /diagnostics (status ``recorder``, every
``diagnostics_period`` s of wall time; WARN while anything was lost) carries ``received``,
``lost`` and ``<topic>.received`` / ``<topic>.lost`` of every recorded topic, and metadata.yaml
``custom_data`` carries ``twip.recorder.received``, ``twip.recorder.lost`` and
``twip.recorder.lost_by_topic`` (JSON {topic: n}), rewritten at every flush and at close.
The recorder records its own /diagnostics too. Their stamp is the graph's time: the last /clock
time once /clock flows (0 before it, while a /clock publisher is matched: a simulation not yet
started), else the newest header stamp recorded (the wall clock of a robot's nodes), 0 before
any: the same time base as the other nodes' reports, so ``twip replay --timing stamp`` is not
given a second time base by the recorder.

Stop with SIGINT or SIGTERM: the recorder drains what is queued (until 0.5 s pass without a
message published before the stop, at most 25 s; what a publisher still running sends meanwhile
is recorded too), then writes the summary and footer and exits 0.
"""
from __future__ import annotations

import functools
import json
import os
import signal
import socket
import struct
import sys
import time
from typing import Optional

import rclpy
import rclpy.executors
import yaml
from diagnostic_msgs.msg import DiagnosticStatus
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.exceptions import (InvalidParameterTypeException, InvalidParameterValueException,
                              ParameterException, ParameterUninitializedException)
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile
from rclpy.signals import SignalHandlerOptions

from twip_bringup.bag import metadata as md
from twip_bringup.bag.writer import RUN_INFO_RECORD, BagWriter
from twip_msgs_py import contract
from twip_msgs_py.node_tools import ConfigError, ParamSpec, ShellNode
from twip_msgs_py.qos import qos_profile

NODE_NAME = "recorder"
DRAIN_S = 25.0  # longest drain after SIGINT/SIGTERM (the launcher waits 30 s for the recorder)
DRAIN_QUIET_S = 0.5  # the drain ends once this long passes without a message from before the stop

SPECS = [
    ParamSpec("output_dir", "", "bag folder to create (must not exist or be empty); empty: "
              "./twip_<YYYYmmdd_HHMMSS>"),
    ParamSpec("flush_period_s", 0.8, "chunk + fsync + metadata.yaml period, s (wall clock)",
              lo=0.05, hi=1.0),
    ParamSpec("queue_depth", 1000, "subscriber history depth", lo=1, hi=100000),
    ParamSpec("run_info", "", "free text describing the run"),
]
ARRAYS = {"topics": "contract keys or topic names; empty = all",
          "config_files": "parameter files to attach; empty = config/*.yaml"}
OWN_PARAMS = ("output_dir", "topics", "flush_period_s", "queue_depth", "config_files", "run_info")


def resolve_topics(items) -> list:
    """Contract entries for keys or names; ConfigError (a ValueError) names an unknown one."""
    if not items:
        return list(contract.TOPICS.values())
    by_name = {t.name: t for t in contract.TOPICS.values()}
    out = []
    for it in items:
        t = contract.TOPICS.get(it) or by_name.get(it)
        if t is None:
            raise ConfigError(f"recorder: parameter 'topics': {it!r} is neither a contract key "
                              f"nor a topic name; known keys: {sorted(contract.TOPICS)}")
        if t not in out:
            out.append(t)
    return out


def params_files_of(argv) -> list:
    """The ``--params-file`` arguments of this process (the launcher's per-run overrides)."""
    argv = list(argv or [])
    return [argv[i + 1] for i, a in enumerate(argv[:-1]) if a == "--params-file"]


def default_config_files() -> list:
    from twip_msgs_py.paths import config_dir
    try:
        return [str(p) for p in sorted(config_dir().glob("*.yaml"))]
    except FileNotFoundError:
        return []


def starts_with_stamp(msg_class) -> bool:
    """Whether the type's first field is a header or a builtin_interfaces/Time (every contract
    type but std_msgs/Bool), so its CDR starts with the stamp (``cdr_stamp``)."""
    fields = list(msg_class.get_fields_and_field_types().values())
    return bool(fields) and fields[0] in ("std_msgs/Header", "builtin_interfaces/Time")


def cdr_stamp(data) -> Optional[int]:
    """The stamp (ns) at the start of a serialized message of a ``starts_with_stamp`` type:
    after the 4-byte encapsulation header, int32 sec and uint32 nanosec. None for an
    encapsulation other than plain CDR or a message too short."""
    if len(data) < 12 or data[0] != 0 or data[1] not in (0, 1):
        return None
    sec, nsec = struct.unpack_from("<iI" if data[1] == 1 else ">iI", data, 4)
    return sec * 1_000_000_000 + nsec


class LossCounter:
    """Messages of one topic the recorder never got, from the publisher's sequence numbers.

    rclpy's message info has the publisher's sequence number (Fast DDS: the writer's) but not
    which publisher sent it, so gaps are counted only on a topic that has had one matched
    publisher (``note``'s ``publishers``; 0 once it has exited: the messages still queued for
    us are its numbers, and a gap among them is counted) all along; once it has had several, their numbers
    interleave and a gap cannot be told from another publisher's message, for good: when the
    count reads 1 again (the others exited) their last messages may still be queued, and 52
    false losses of /diagnostics were reported at the end of a run that lost none (a
    reviewer's decode of every publisher's sequence numbers). Such a topic is counted by the
    DDS event alone.
    A number not above the last one is a new or restarted publisher. What was lost before the
    first message received from a publisher is not counted (a volatile subscription that joins
    late is not meant to get it). ``dds_lost`` adds what the DDS message_lost event reports; the
    topic's ``lost`` is the larger of the two counts (both are lower bounds of the same losses).
    """

    def __init__(self):
        self.received = 0
        self.seq_gaps = 0
        self.dds_lost = 0
        self.shared = False  # the topic has had more than one publisher: no gap counting
        self._last: Optional[int] = None

    @property
    def lost(self) -> int:
        return max(self.seq_gaps, self.dds_lost)

    def restart(self) -> None:
        """Forget the last number (the matched publishers changed)."""
        self._last = None

    def note(self, seq: Optional[int], publishers: int) -> tuple:
        """Count one received message; returns the missing range (first, last) it revealed,
        or () if none."""
        self.received += 1
        self.shared = self.shared or publishers > 1
        # publishers 0: the one publisher has exited and its queued messages are drained (the
        # launcher stops the recorder last): still its numbers, still counted (a gap there
        # went uncounted: received 1100, lost 0, with 1000 missing)
        if not seq or publishers > 1 or self.shared:
            self._last = None
            return ()
        last, self._last = self._last, seq
        if last is None or seq <= last + 1:
            return ()
        self.seq_gaps += seq - last - 1
        return (last + 1, seq - 1)


class RecorderNode(ShellNode):
    """The rclpy shell: subscriptions (raw) -> BagWriter, loss counts -> /diagnostics."""

    def __init__(self, argv=(), **kw):
        # of the common parameters only the diagnostics period applies (no stamped inputs to
        # age, no samples to time, no recorder to wait for)
        super().__init__(NODE_NAME, SPECS, common=("diagnostics_period",), **kw)
        try:
            self._setup(argv)
        except BaseException:
            writer = getattr(self, "writer", None)
            if writer is not None:
                writer.close()
            self.destroy_node()
            raise

    def _setup(self, argv):
        # the recorder has no samples: no readiness reports (stamped 0, 10 Hz), its own timer
        self.mark_started()
        self.counts.pop("self_stalls", None)  # no input timeouts to restart: not measured here
        p = self._params()
        self.topics = resolve_topics(p["topics"])
        started = time.time_ns()
        attachments = []  # read every file before the bag folder is created
        for f in (p["config_files"] or default_config_files()):
            try:
                attachments.append((f"config/{os.path.basename(f)}", open(f, "rb").read()))
            except OSError as e:
                raise ConfigError(f"recorder: parameter config_files: cannot read {f!r}: "
                                  f"{e}") from None
        for f in params_files_of(argv):
            try:
                attachments.append((f"params/{os.path.basename(f)}", open(f, "rb").read()))
            except OSError as e:
                raise ConfigError(f"recorder: --params-file {f!r} cannot be read: {e}") from None
        out = p["output_dir"] or time.strftime("twip_%Y%m%d_%H%M%S")
        custom = {"twip.run_info": p["run_info"]} if p["run_info"] else {}
        self.writer = BagWriter(out, custom_data=custom)
        self.received = 0
        # set at SIGINT/SIGTERM (wall ns): a message published before it is backlog to drain;
        # one published after it comes from a publisher still running (a user's `twip teleop`)
        self.stop_ns: Optional[int] = None
        self.backlog_received = 0  # messages published before stop_ns, received after it
        self.matched: dict[str, int] = {}  # topic -> publishers matched by our subscription
        self.loss = {t.name: LossCounter() for t in self.topics}
        self.clock_ns: Optional[int] = None  # the last /clock time received
        self.newest_stamp = 0  # the newest header stamp received (a graph without /clock)
        diag = contract.topic("diagnostics").name
        self._own = {diag: 1}  # our own /diagnostics publisher, matched by our subscription
        self.writer.add_metadata(RUN_INFO_RECORD, {
            "run_info": p["run_info"], "started_ns": started, "host": socket.gethostname(),
            "ros_domain_id": os.environ.get("ROS_DOMAIN_ID", "0"),
            "recorder_parameters": yaml.safe_dump(p, sort_keys=True)})
        for name, data in attachments:
            self.writer.attach(name, data, "application/yaml", started)
        self._subs_by_topic = {}
        self._stamped = {}
        for t in self.topics:
            prof = qos_profile(t)
            self.writer.add_topic(t.name, t.msg_type, [md.qos_dict(prof)])
            sub_qos = QoSProfile(history=prof.history, depth=p["queue_depth"],
                                 reliability=prof.reliability, durability=prof.durability)
            events = SubscriptionEventCallbacks(
                matched=functools.partial(self._on_matched, t.name),
                message_lost=functools.partial(self._on_lost, t.name))
            self._stamped[t.name] = starts_with_stamp(t.msg_class())
            self._subs_by_topic[t.name] = self.create_subscription(
                t.msg_class(), t.name, functools.partial(self._on_msg, t.name), sub_qos,
                raw=True, event_callbacks=events)
        self._clock_topic = contract.topic("clock").name
        self._clock_sub = self._subs_by_topic.get(self._clock_topic)
        self._update_custom_data()
        self.writer.sync()
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(p["flush_period_s"], self.flush, clock=steady)
        self.diag_timer = self.create_timer(self.p["diagnostics_period"],
                                            self.publish_diagnostics, clock=steady)
        self.get_logger().info(f"recording {len(self.topics)} topics to {self.writer.dir}")

    # ---------------------------------------------------------------- parameters
    def _params(self) -> dict:
        """The recorder's own parameters ({name: value}); ConfigError names a bad one."""
        for name, text in ARRAYS.items():
            try:
                self.declare_parameter(name, Parameter.Type.STRING_ARRAY,
                                       ParameterDescriptor(description=text, read_only=True))
            except (InvalidParameterTypeException, InvalidParameterValueException,
                    ParameterException) as e:
                raise ConfigError(f"recorder: parameter {name!r}: {e} (a list of strings, e.g. "
                                  f"{name}:=[a, b])") from None
        out = {}
        for name in OWN_PARAMS:
            if name in ARRAYS:
                try:
                    v = self.get_parameter(name).value
                except ParameterUninitializedException:  # string arrays not set: empty
                    v = []
                out[name] = list(v or [])
            else:
                out[name] = self.p[name]
        return out

    # ---------------------------------------------------------------- callbacks
    def _on_matched(self, topic, info):
        """The reader side of discovery: log the first matched publisher of each topic (other
        than our own /diagnostics); a change of the matched set restarts the loss counter."""
        own = self._own.get(topic, 0)
        if info.current_count > own and not self.matched.get(topic, 0) > own:
            self.get_logger().debug(f"matched {topic}")
        before = self.matched.get(topic, 0)
        self.matched[topic] = info.current_count
        if info.current_count > before:  # a new publisher: its numbers start afresh; one that
            self.loss[topic].restart()   # left changes nothing for the messages still queued

    def _on_lost(self, topic, status):
        """DDS's message_lost event (Fast DDS: e.g. samples a KEEP_LAST writer dropped before
        they reached us)."""
        c = self.loss[topic]
        c.dds_lost = max(c.dds_lost, int(status.total_count))
        self.get_logger().warning(f"{topic}: DDS reports {status.total_count_change} message(s) "
                                  f"lost ({c.lost} lost on this topic so far)",
                                  throttle_duration_sec=1.0)

    def _on_msg(self, topic, data, info):
        recv = info.get("received_timestamp") or time.time_ns()
        seq = info.get("publication_sequence_number") or 0
        src = info.get("source_timestamp") or recv
        self.writer.write(topic, data, recv, src, seq)
        self.received += 1
        if self.stop_ns is not None and src < self.stop_ns:
            self.backlog_received += 1
        c = self.loss[topic]
        gap = c.note(seq, self._subs_by_topic[topic].get_publisher_count())
        if gap:
            self.get_logger().warning(
                f"{topic}: {gap[1] - gap[0] + 1} message(s) lost (publisher sequence numbers "
                f"{gap[0]}..{gap[1]} never arrived; {c.lost} lost on this topic so far)",
                throttle_duration_sec=1.0)
        if self._stamped[topic]:
            st = cdr_stamp(data)
            if st is not None:
                if topic == self._clock_topic:
                    self.clock_ns = st
                elif st > self.newest_stamp:
                    self.newest_stamp = st

    # ---------------------------------------------------------------- reports
    def lost_by_topic(self) -> dict:
        return {n: c.lost for n, c in self.loss.items() if c.lost}

    def graph_time_ns(self) -> int:
        """The stamp of our /diagnostics: the graph's time base (module docstring)."""
        if self.clock_ns is not None:
            return self.clock_ns
        if self._clock_sub is not None and self._clock_sub.get_publisher_count() > 0:
            return 0  # a simulation before its first /clock
        return self.newest_stamp

    def diagnostics_values(self) -> dict:
        out = {"received": self.received, "lost": sum(c.lost for c in self.loss.values())}
        for n, c in self.loss.items():
            out[f"{n}.received"] = c.received
            out[f"{n}.lost"] = c.lost
        return out

    def diagnostics_level(self) -> tuple:
        """The recorder's level: WARN while anything was lost."""
        lost = self.lost_by_topic()
        if lost:
            return DiagnosticStatus.WARN, f"lost {sum(lost.values())} messages: " + ", ".join(
                f"{n} {k}" for n, k in sorted(lost.items(), key=lambda it: -it[1]))
        return DiagnosticStatus.OK, f"recording {len(self.topics)} topics"

    def diagnostics_stamp(self) -> int:
        return self.graph_time_ns()

    def _update_custom_data(self) -> None:
        self.writer.custom_data.update({
            "twip.recorder.received": str(self.received),
            "twip.recorder.lost": str(sum(c.lost for c in self.loss.values())),
            "twip.recorder.lost_by_topic": json.dumps(self.lost_by_topic(), sort_keys=True)})

    def flush(self) -> None:
        self._update_custom_data()
        self.writer.sync()

    def close(self) -> None:
        """Finish the bag (with the final counts in metadata.yaml custom_data)."""
        self._update_custom_data()
        self.writer.close()
        lost = self.lost_by_topic()
        if lost:
            self.get_logger().warning(
                f"lost {sum(lost.values())} messages: " +
                ", ".join(f"{n} {k} of {k + self.loss[n].received}" for n, k in
                          sorted(lost.items())))


def main(argv=None) -> int:
    argv = argv if argv is not None else sys.argv
    # DDS discovery stays on this machine unless the user opted in (as node_tools.run_node)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    stop = []
    signal.signal(signal.SIGINT, lambda *_: stop.append(1))
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    try:
        rec = RecorderNode(argv)
    except (ValueError, OSError) as e:  # ConfigError, ConfigFileError; a used bag folder
        what = "config error" if isinstance(e, ValueError) else NODE_NAME
        print(f"{what}: {e}", file=sys.stderr, flush=True)
        rclpy.shutdown()
        return 2
    ex = rclpy.executors.SingleThreadedExecutor()
    ex.add_node(rec)
    from twip_msgs_py.node_tools import parent_watch
    orphaned = parent_watch()
    try:
        while not stop and not orphaned():  # a killed launcher: close the bag, then exit
            ex.spin_once(timeout_sec=0.1)
        # drain: take what is queued until DRAIN_QUIET_S pass without a message published
        # before the stop, at most DRAIN_S: a lockstep run can leave the recorder seconds
        # behind; messages of exited publishers stay queued. A publisher that goes on (a user's
        # `twip teleop` at 20 Hz) is recorded meanwhile but does not keep the drain going: it
        # did for the full 25 s. The quiet time is measured, not counted in spins (spin_once
        # returns after any one callback, a live message's too).
        # The publish times are the publishers' wall clocks: on another host with a clock
        # ahead of this one, its backlog could count as live and end the drain early.
        rec.diag_timer.cancel()  # the final counts go out once, after the drain
        rec.stop_ns = time.time_ns()
        t_last = time.monotonic()  # when the last message from before the stop came
        t_end = t_last + DRAIN_S
        last = rec.backlog_received
        while True:
            now = time.monotonic()
            if now >= t_end or now - t_last >= DRAIN_QUIET_S:
                break
            ex.spin_once(timeout_sec=0.05)
            if rec.backlog_received != last:
                last, t_last = rec.backlog_received, time.monotonic()
    finally:
        rec.close()
        rec.get_logger().info(f"wrote {rec.received} messages to {rec.writer.dir}")
        rec.publish_diagnostics()  # the final counts, for a live listener (not in the bag)
        ex.shutdown()
        rec.destroy_node()
        rclpy.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
