"""`twip replay --timing stamp` on a bag whose stamps come from different clocks.

Why: scheduled from the smallest stamp across topics, one wall-clock-stamped topic among
sim-time ones (``twip teleop`` without --sim-time) made replay sleep about 1.7e9 s, silently.
The bags are real MCAP files written by the project's writer (twip_bringup.bag.writer, what the
recorder uses); replay runs as the real `twip` CLI process.
"""
import re
import subprocess
import time

import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.serialization import serialize_message

from bag_procs import PY
from twip_bringup.bag import metadata as md
from twip_bringup.bag.writer import BagWriter
from twip_bringup.cmd_replay import one_time_base, time_base_gap_ns, time_bases
from twip_msgs_py import contract
from twip_msgs_py import convert as cv
from twip_msgs_py.qos import qos_profile

N = 100  # samples at 40 Hz: 2.475 s of stamps
T_NS = 25_000_000
RATE = "10"  # replay speed: the sim timeline in 0.25 s
OK = DiagnosticStatus.OK


def _write_bag(path, wall_right: bool, wall_all: bool = False):
    """/clock, /sim/hands/left and right, /diagnostics (the first one stamped 0, a readiness
    report); sim-time stamps k*T, or wall-clock stamps: /sim/hands/right if ``wall_right``, every
    topic but /clock (absent then) if ``wall_all``."""
    keys = ("hands_left", "hands_right", "diagnostics") + (() if wall_all else ("clock",))
    w = BagWriter(path)
    for k in keys:
        t = contract.topic(k)
        w.add_topic(t.name, t.msg_type, [md.qos_dict(qos_profile(t))])
    t0 = time.time_ns()
    for i in range(N):
        log = t0 + i * T_NS
        sim = i * T_NS

        def put(key, msg):
            w.write(contract.topic(key).name, serialize_message(msg), log)
        if not wall_all:
            put("clock", cv.clock_to_msg(sim))
        put("hands_left", cv.force_to_msg("hands_left", log if wall_all else sim, 1.0))
        put("hands_right", cv.force_to_msg("hands_right",
                                           log if (wall_right or wall_all) else sim, 2.0))
        if i == 0:  # a node's readiness report, before the run: stamped 0
            put("diagnostics", cv.diagnostics_to_msg(0, "mixer", OK, "ok", {"ready": 1}))
        if i % 40 == 1:
            put("diagnostics", cv.diagnostics_to_msg(log if wall_all else sim, "mixer", OK, "ok",
                                                     {"ready": 1}))
    w.close()
    return path


def _replay(bag, *extra):
    return subprocess.run([PY, "-m", "twip_bringup.cli", "replay", str(bag), "--timing", "stamp",
                           "--rate", RATE, *extra], capture_output=True, text=True, timeout=60)


def _plan(stderr):
    """(messages, topics, seconds) of replay's "N messages on M topics, X s" line."""
    m = re.search(r"twip replay: (\d+) messages on (\d+) topics, ([0-9.]+) s", stderr)
    assert m, stderr
    return int(m.group(1)), int(m.group(2)), float(m.group(3))


@pytest.fixture(scope="module")
def mixed(tmp_path_factory):
    return _write_bag(tmp_path_factory.mktemp("tb") / "mixed", wall_right=True)


def test_a_second_time_base_is_refused_naming_its_topics_and_range(mixed):
    t0 = time.monotonic()
    out = _replay(mixed)
    assert out.returncode == 2, out.stderr
    assert time.monotonic() - t0 < 30  # no wait of decades
    err = out.stderr
    assert "2 time bases" in err and "Traceback" not in err, err
    # the sim base with its topics, the wall-clock one with /sim/hands/right only
    sim = next(ln for ln in err.splitlines() if ln.strip().startswith("stamps 0.000 .. "))
    assert "/clock (100)" in sim and "/sim/hands/left (100)" in sim and "/diagnostics" in sim
    assert "/sim/hands/right" not in sim
    wall = next(ln for ln in err.splitlines() if "(wall clock, from " in ln)
    assert wall.rstrip().endswith("/sim/hands/right (100)"), wall
    assert "--skip-other-time-bases" in err and "--topics" in err
    assert "messages on" not in err  # nothing was published


def test_one_time_base_of_a_mixed_bag_replays(mixed):
    out = _replay(mixed, "--topics", "clock", "hands_left", "diagnostics")
    assert out.returncode == 0, out.stderr
    n, topics, secs = _plan(out.stderr)
    assert (n, topics) == (N + N + 4, 3) and secs == pytest.approx((N - 1) * T_NS / 1e9 / 10, abs=0.006)
    assert "warning" not in out.stderr  # the readiness report stamped 0 is sim time 0 here


def test_skip_other_time_bases_keeps_the_largest(mixed):
    out = _replay(mixed, "--skip-other-time-bases")
    assert out.returncode == 0, out.stderr
    assert re.search(r"skipping 100 message\(s\) of another time base, stamps [0-9.]+ .. "
                     r"[0-9.]+ s \(wall clock, from .*\): /sim/hands/right \(100\)", out.stderr)
    n, topics, secs = _plan(out.stderr)
    assert n == 3 * N - N + 4 and secs == pytest.approx((N - 1) * T_NS / 1e9 / 10, abs=0.006)


def test_stamp_0_messages_in_a_wall_clock_bag_are_skipped_with_a_warning(tmp_path):
    bag = _write_bag(tmp_path / "wall", wall_right=False, wall_all=True)
    out = _replay(bag)
    assert out.returncode == 0, out.stderr
    assert "skipping 1 message(s) stamped 0" in out.stderr and "/diagnostics (1)" in out.stderr
    n, _, secs = _plan(out.stderr)
    assert n == 2 * N + 3 and secs == pytest.approx((N - 1) * T_NS / 1e9 / 10, abs=0.006)


def test_messages_without_a_stamp_go_at_the_stamp_recorded_before_them(tmp_path):
    """The e-stop levels (std_msgs/Bool) have no header: every e-stop fault run's bag was
    refused ("Bool has no header stamp")."""
    from std_msgs.msg import Bool
    w = BagWriter(tmp_path / "estop")
    for k in ("clock", "hands_left", "hardware_estop"):
        t = contract.topic(k)
        w.add_topic(t.name, t.msg_type, [md.qos_dict(qos_profile(t))])
    t0 = time.time_ns()
    for i in range(N):
        log = t0 + i * T_NS
        w.write(contract.topic("clock").name, serialize_message(cv.clock_to_msg(i * T_NS)), log)
        w.write(contract.topic("hands_left").name,
                serialize_message(cv.force_to_msg("hands_left", i * T_NS, 1.0)), log)
        if i in (0, 40, 60):
            w.write(contract.topic("hardware_estop").name,
                    serialize_message(Bool(data=i == 40)), log + 1)
    w.close()
    out = _replay(tmp_path / "estop")
    assert out.returncode == 0, out.stderr
    assert "/safety/hardware_estop (3): message(s) of a type without a stamp" in out.stderr
    n, topics, secs = _plan(out.stderr)
    assert (n, topics) == (2 * N + 3, 3)
    assert secs == pytest.approx((N - 1) * T_NS / 1e9 / 10, abs=0.006)  # the timeline unchanged
    # only the stampless topic selected: nothing to place it by (all went out at one instant)
    out = _replay(tmp_path / "estop", "--topics", "hardware_estop")
    assert out.returncode == 2 and "no stamped topic selected" in out.stderr, out.stderr


class _M:
    def __init__(self, topic, log):
        self.topic, self.log_time = topic, log


def test_the_time_base_rule():
    # the gap: 100 x the recorded duration, within [1 h, 1 day]
    assert time_base_gap_ns(0) == 3600 * 10**9
    assert time_base_gap_ns(60 * 10**9) == 6000 * 10**9
    assert time_base_gap_ns(10**6 * 10**9) == 86400 * 10**9
    pairs = [(_M("/a", 0), s) for s in (0, 10, 20)] + [(_M("/b", 0), 10**6)]
    assert [len(b) for b in time_bases(pairs, 100)] == [3, 1]
    assert [len(b) for b in time_bases(pairs, 10**6)] == [4]
    # a lockstep run: sparse sim stamps far beyond the wall duration are one base
    lock = [(_M("/diagnostics", i * 10**7), i * 10**9) for i in range(600)]  # 600 s in 6 s
    assert one_time_base(lock) == lock
    # sim time, wall clock and stamp 0
    wall = 1_797_000_000 * 10**9
    mixed = [(_M("/diagnostics", 0), 0), (_M("/clock", 1), 10**13), (_M("/h", 2), wall)]
    with pytest.raises(ValueError, match="3 time bases"):
        one_time_base(mixed)
    warned = []
    assert one_time_base(mixed[1:] + mixed[1:2], skip_others=True,
                         warn=warned.append) == [mixed[1]] * 2
    assert "/h (1)" in warned[0]
    warned.clear()
    assert one_time_base([mixed[0], mixed[2]], warn=warned.append) == [mixed[2]]
    assert "stamped 0" in warned[0] and "/diagnostics (1)" in warned[0]
