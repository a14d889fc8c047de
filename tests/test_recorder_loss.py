"""The recorder counts what it loses, per topic, and reports it: /diagnostics, log, metadata.

Real parts: the recorder node in its own process (queue_depth 1, so a burst overflows its
history), a publisher and a /diagnostics listener in this process, Fast DDS between them. The
expected loss is computed from the bag itself: the recorder stores each message's publisher
sequence number as the MCAP message sequence, so the gaps between the recorded numbers are
exactly the messages that never reached the bag.
"""
import json
import struct
import threading
import time

import pytest
import yaml
from mcap.reader import make_reader

from bag_procs import start_recorder, stop, stop_pumped
from twip_bringup.bag import reindex
from twip_bringup.nodes.recorder import LossCounter, cdr_stamp, starts_with_stamp
from twip_msgs_py import contract
from twip_msgs_py import convert as cv
from twip_msgs_py.qos import qos_profile

BURST = 3000  # best-effort IMU messages published back to back
HANDS = 40  # reliable, paced: none may be lost


# --------------------------------------------------------------------------- the counter
def test_loss_counter_counts_gaps_of_one_publisher_only():
    c = LossCounter()
    assert c.note(5, 1) == ()  # the first one: what came before is not counted
    assert c.note(6, 1) == ()
    assert c.note(9, 1) == (7, 8)
    assert (c.seq_gaps, c.lost, c.received) == (2, 2, 3)
    assert c.note(2, 1) == ()  # a restarted publisher starts again from 1
    assert c.note(4, 1) == (3, 3)
    c.restart()  # the matched publishers changed
    assert c.note(90, 1) == () and c.note(92, 1) == (91, 91)
    assert c.note(0, 1) == () and c.note(None, 1) == ()  # no sequence number: not counted
    # two publishers: their numbers interleave, nothing can be attributed -- for good: when
    # the count reads 1 again an exited publisher's last messages may still be queued
    assert c.note(100, 2) == () and c.note(7, 2) == () and c.note(101, 2) == ()
    assert c.note(50, 1) == () and c.note(63, 1) == () and c.note(52, 1) == ()
    assert c.seq_gaps == 4 and c.received == 15 and c.shared
    c.dds_lost = 9
    assert c.lost == 9  # the larger of the two lower bounds


def test_a_gap_in_the_backlog_of_an_exited_publisher_is_counted():
    # the launcher stops the publishers first, then the recorder drains their queued messages:
    # the matched count reads 0 then, and the gap went uncounted
    c = LossCounter()
    assert c.note(5, 1) == () and c.note(6, 1) == ()
    assert c.note(7, 0) == () and c.note(1007, 0) == (8, 1006)
    assert c.seq_gaps == 999


def test_cdr_stamp_reads_the_header_stamp_of_every_stamped_contract_type():
    from rclpy.serialization import serialize_message
    for t in contract.TOPICS.values():
        cls = t.msg_class()
        if not starts_with_stamp(cls):
            assert t.msg_type == "std_msgs/msg/Bool", t.msg_type
            continue
        m = cls()
        st = m.clock if t.msg_type == "rosgraph_msgs/msg/Clock" else m.header.stamp
        st.sec, st.nanosec = 1_700_000_123, 456_789
        assert cdr_stamp(serialize_message(m)) == 1_700_000_123_000_456_789, t.msg_type
    assert cdr_stamp(b"\x00\x01\x00\x00") is None  # too short
    assert cdr_stamp(b"\x00\x07\x00\x00" + struct.pack("<iI", 1, 2)) is None  # not plain CDR


# --------------------------------------------------------------------------- a real recorder
@pytest.fixture
def ros():
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("loss_probe", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    yield node, ex
    node.destroy_node()
    rclpy.shutdown(context=ctx)


def _spin_until(ex, cond, timeout, what, state=lambda: ""):
    t_end = time.monotonic() + timeout
    while not cond():
        assert time.monotonic() < t_end, f"timed out waiting for {what}: {state()}"
        ex.spin_once(timeout_sec=0.05)


def _recorded_sequences(bag, topic):
    with open(reindex.mcap_path(bag), "rb") as f:
        return [m.sequence for _, _, m in make_reader(f).iter_messages(topics=[topic])]


def test_recorder_reports_lost_messages(ros, tmp_path):
    node, ex = ros
    imu_t, hands_t, diag_t = (contract.topic(k) for k in ("imu", "hands_left", "diagnostics"))
    imu_pub = node.create_publisher(imu_t.msg_class(), imu_t.name, qos_profile(imu_t))
    hands_pub = node.create_publisher(hands_t.msg_class(), hands_t.name, qos_profile(hands_t))
    reports = []  # the recorder's /diagnostics: (stamp ns, level, message, values)

    def on_diag(m):
        for s in m.status:
            if s.name == "recorder":
                level = s.level if isinstance(s.level, int) else ord(s.level)  # a byte field
                reports.append((cv.stamp_to_ns(m.header.stamp), level, s.message,
                                {kv.key: kv.value for kv in s.values}))
    node.create_subscription(diag_t.msg_class(), diag_t.name, on_diag, qos_profile(diag_t))
    bag = tmp_path / "bag"
    rec = start_recorder(bag, "queue_depth:=1", "diagnostics_period:=0.2",
                         "topics:=[imu, hands_left, diagnostics]", debug=True)
    lines: list = []
    pump = threading.Thread(target=lambda: lines.extend(iter(rec.stdout.readline, "")),
                            daemon=True)
    pump.start()
    try:
        # both sides of both topics matched before anything is published (bag_procs)
        _spin_until(ex, lambda: imu_pub.get_subscription_count() > 0 and
                    hands_pub.get_subscription_count() > 0 and
                    all(any(f"matched {n}" in ln for ln in list(lines))
                        for n in (imu_t.name, hands_t.name)) and reports, 30.0,
                    "the recorder to match the publishers and report")
        assert reports[0][1] == 0 and reports[0][3]["lost"] == "0", reports[0]
        # of the common node parameters it declares only the one it uses
        from rcl_interfaces.srv import ListParameters
        cli = node.create_client(ListParameters, "/recorder/list_parameters")
        assert cli.wait_for_service(timeout_sec=10.0)
        fut = cli.call_async(ListParameters.Request())
        ex.spin_until_future_complete(fut, timeout_sec=10.0)
        names = set(fut.result().result.names)
        assert {"diagnostics_period", "queue_depth", "topics"} <= names, names
        assert not names & {"max_age", "max_future", "deadline", "stall_gap", "recorder_node"}
        hands = [cv.force_to_msg("hands_left", (BURST + k) * 1_000_000, 1.0)
                 for k in range(HANDS)]  # stamped after every IMU message: the newest stamps
        # the first message of each publisher is in before the burst: a loss before a
        # publisher's first received message cannot be told from a late join, not counted
        hands_pub.publish(hands[0])
        imu_pub.publish(cv.imu_to_msg(0, (0.0, 0.0, 0.0, 1.0), (0.0, 0.0, 0.0)))
        _spin_until(ex, lambda: reports[-1][3][f"{hands_t.name}.received"] == "1" and
                    reports[-1][3][f"{imu_t.name}.received"] == "1", 30.0,
                    "the first messages", lambda: reports[-1:])
        for k in range(1, BURST):  # far faster than the recorder takes them: it loses most
            imu_pub.publish(cv.imu_to_msg(k * 1_000_000, (0.0, 0.0, 0.0, 1.0), (0.0, 0.0, 0.0)))
        for m in hands[1:]:  # paced, reliable (a loaded machine may still overflow depth 1)
            hands_pub.publish(m)
            ex.spin_once(timeout_sec=0.02)
        keys = [f"{n}.{c}" for n in (imu_t.name, hands_t.name) for c in ("received", "lost")]

        def settled():  # the last hands message is in, two reports in a row with equal counts
            done = [[r[3][k] for k in keys] for r in reports
                    if r[0] == cv.stamp_to_ns(hands[-1].header.stamp)]
            return len(done) >= 2 and done[-1] == done[-2]
        _spin_until(ex, settled, 30.0, "the recorder to report the last hands message",
                    lambda: reports[-1:])
    finally:
        stop_pumped(rec, pump)
        out = "".join(lines)
    assert rec.returncode == 0, out
    stamp, level, message, values = reports[-1]
    lost = {}
    for t in (imu_t, hands_t):
        seqs = _recorded_sequences(bag, t.name)
        assert seqs[0] == 1, (t.name, seqs[:3])
        lost[t.name] = sum(b - a - 1 for a, b in zip(seqs, seqs[1:]))
        # /diagnostics: exactly the gaps in what reached the bag
        assert values[f"{t.name}.received"] == str(len(seqs)), t.name
        assert int(values[f"{t.name}.lost"]) == lost[t.name], (t.name, values, seqs[:5])
    assert len(_recorded_sequences(bag, hands_t.name)) + lost[hands_t.name] == HANDS
    gaps = lost[imu_t.name]
    assert gaps > 0, "the burst did not overflow the recorder's history: nothing to test"
    total = sum(lost.values())
    assert int(values["lost"]) == total and level == 1  # WARN
    assert values[f"{diag_t.name}.lost"] == "0"
    assert message.startswith(f"lost {total} messages: {imu_t.name} {gaps}"), message
    # stamped in the graph's time base: the newest stamp recorded (no /clock here)
    assert stamp == cv.stamp_to_ns(hands[-1].header.stamp)
    # the log says so, and metadata.yaml has the final counts
    assert "message(s) lost" in out and f"lost {total} messages: " in out, out
    assert f"{imu_t.name} {gaps} of {gaps + len(_recorded_sequences(bag, imu_t.name))}" in out
    custom = yaml.safe_load((bag / "metadata.yaml").read_text())[
        "rosbag2_bagfile_information"]["custom_data"]
    assert json.loads(custom["twip.recorder.lost_by_topic"]) == \
        {n: k for n, k in lost.items() if k}
    assert custom["twip.recorder.lost"] == str(total)
    # the recorder's reports are in its own bag
    with open(reindex.mcap_path(bag), "rb") as f:
        from rclpy.serialization import deserialize_message
        names = {s.name for _, _, m in make_reader(f).iter_messages(topics=[diag_t.name])
                 for s in deserialize_message(m.data, diag_t.msg_class()).status}
    assert "recorder" in names


def test_recorder_reports_in_the_time_base_of_the_graph(ros, tmp_path):
    """With /clock (a simulation): 0 before the first /clock, then the last /clock time, even
    when a wall-clock-stamped topic is recorded too (`twip teleop` without --sim-time)."""
    node, ex = ros
    clock_t, hands_t, diag_t = (contract.topic(k) for k in ("clock", "hands_left",
                                                           "diagnostics"))
    clock_pub = node.create_publisher(clock_t.msg_class(), clock_t.name, qos_profile(clock_t))
    hands_pub = node.create_publisher(hands_t.msg_class(), hands_t.name, qos_profile(hands_t))
    stamps = []
    node.create_subscription(
        diag_t.msg_class(), diag_t.name,
        lambda m: stamps.extend(cv.stamp_to_ns(m.header.stamp) for s in m.status
                                if s.name == "recorder"), qos_profile(diag_t))
    rec = start_recorder(tmp_path / "bag", "diagnostics_period:=0.1",
                         "topics:=[clock, hands_left, diagnostics]")
    try:
        _spin_until(ex, lambda: clock_pub.get_subscription_count() > 0 and
                    hands_pub.get_subscription_count() > 0 and len(stamps) >= 3, 30.0,
                    "the recorder to match and report")
        wall = time.time_ns()
        hands_pub.publish(cv.force_to_msg("hands_left", wall, 1.0))
        n = len(stamps)
        _spin_until(ex, lambda: len(stamps) >= n + 3, 10.0, "reports")
        assert set(stamps) == {0}, stamps  # a /clock publisher, no /clock yet: not started
        clock_pub.publish(cv.clock_to_msg(5_000_000_000))
        _spin_until(ex, lambda: stamps[-1] == 5_000_000_000, 10.0, "a report at /clock time",
                    lambda: stamps[-3:])
        hands_pub.publish(cv.force_to_msg("hands_left", wall + 10**9, 1.0))
        n = len(stamps)
        _spin_until(ex, lambda: len(stamps) >= n + 3, 10.0, "reports")
        assert set(stamps[n:]) == {5_000_000_000}, stamps[n:]
    finally:
        out = stop(rec)
    assert rec.returncode == 0, out
