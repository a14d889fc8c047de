"""`twip replay` republishes a recorded run to a live subscriber with the original timing.

The bag is recorded by the real recorder from a real publisher; a separate subscriber process
checks that content (forces, stamps, order) and timing (receive-time and stamp timelines,
scaled by --rate) come back as recorded.
"""
import subprocess

import numpy as np
import pytest

from bag_procs import HERE, PY, JsonLines, record_synthetic, wait_for
from twip_bringup.bag.reader import BagReader
from twip_bringup.cmd_replay import schedule
from twip_msgs_py import contract

N = 200  # samples: 5 s of simulation at 40 Hz


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    b, _ = record_synthetic(tmp_path_factory.mktemp("replay"), samples=N, rate=100.0, seed=5)
    return b


def _replay(bag, *extra):
    lis = JsonLines([PY, str(HERE / "hands_listener.py")])
    try:
        wait_for(lambda: lis.snapshot(), what="listener ready")
        out = subprocess.run([PY, "-m", "twip_bringup.cli", "replay", str(bag), "--topics",
                              "hands_left", "hands_right", "--wait-for-subscribers", "10",
                              *extra], capture_output=True, text=True, timeout=60)
        assert out.returncode == 0, out.stderr
        # every message the bag holds (a loaded machine may have cost the recording one)
        want = 1 + sum(len(_recorded(bag, k)) for k in ("hands_left", "hands_right"))
        wait_for(lambda: len(lis.snapshot()) >= want, timeout=30,
                 what=f"all {want - 1} recorded messages")
    finally:
        lis.stop()
    return [it for it in lis.snapshot() if "key" in it]


def _recorded(bag, key):
    r = BagReader(bag)
    return [(bm.log_time, m) for bm, m in r.decoded([contract.topic(key).name])]


def _timeline_error_ms(recv_ns, want_ns):
    """Each message's receive time against the wanted timeline, in ms, after a late-match
    burst and up to one constant offset (the median).

    A subscriber whose side of the DDS match completes late gets the first messages in one
    burst (none lost, see cmd_replay._late_match_depth): in CI the first 15 of 200 came within
    7 ms, the last of them 83 ms after the first was due, and the rest on time. Those leading
    messages (each less than half its wanted gap after the one before) are left out of the
    timeline, but may be no more than a quarter of it; a replay that drifts from the timeline
    still fails, as the median does not follow a drift."""
    have = np.asarray(recv_ns, dtype=float)
    want = np.asarray(want_ns, dtype=float)
    k = 0
    while k + 1 < len(have) and have[k + 1] - have[k] < 0.5 * (want[k + 1] - want[k]):
        k += 1
    assert k <= len(have) // 4, f"{k} of {len(have)} messages came in one burst"
    err = (have[k:] - have[k]) - (want[k:] - want[k])
    return np.abs(err - np.median(err)) / 1e6


def test_schedule():
    assert schedule([5_000_000_000, 6_000_000_000, 5_500_000_000], 2.0) == [0.0, 0.5, 0.25]
    with pytest.raises(ValueError, match="rate"):
        schedule([0], 0.0)


def test_replay_receive_timing(bag):
    got = _replay(bag, "--rate", "1.5")
    rec = _recorded(bag, "hands_left")
    left = [it for it in got if it["key"] == "hands_left"]
    assert [it["f"] for it in left] == [m.wrench.force.x for _, m in rec]
    assert [it["stamp"] for it in left] == \
        [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for _, m in rec]
    err_ms = _timeline_error_ms([it["recv"] for it in left],
                                np.array([t for t, _ in rec]) / 1.5)
    assert np.percentile(err_ms, 95) < 25.0, np.percentile(err_ms, 95)


def test_replay_stamp_timing(bag):
    got = _replay(bag, "--timing", "stamp", "--rate", "4")
    right = [it for it in got if it["key"] == "hands_right"]
    assert len(right) == len(_recorded(bag, "hands_right")) >= 0.95 * N
    stamps = np.array([it["stamp"] for it in right])
    err_ms = _timeline_error_ms([it["recv"] for it in right], stamps / 4.0)  # 5 s in 1.25 s
    assert np.percentile(err_ms, 95) < 25.0, np.percentile(err_ms, 95)
    assert err_ms[-1] < 50.0, err_ms[-1]  # the whole run took 1.25 s, not the bag's 5 s


def test_replay_rejects_unknown_topic(bag):
    out = subprocess.run([PY, "-m", "twip_bringup.cli", "replay", str(bag), "--topics",
                          "/nope"], capture_output=True, text=True, timeout=30)
    assert out.returncode == 2 and "'/nope' is not in the bag" in out.stderr


def test_replay_writer_history_covers_a_late_match():
    """Reliable topics get a writer history of up to LATE_MATCH_DEPTH_MAX messages (so a
    subscriber whose side of the match completes late loses none); best effort is unchanged."""
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    from twip_bringup.cmd_replay import LATE_MATCH_DEPTH_MAX, _late_match_depth
    rel = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    assert _late_match_depth(rel, 400).depth == 400
    assert _late_match_depth(rel, 3).depth == 10  # never below the contract's depth
    assert _late_match_depth(rel, 10**6).depth == LATE_MATCH_DEPTH_MAX
    deep = _late_match_depth(rel, 400)
    assert (deep.reliability, deep.durability, deep.history) == \
        (rel.reliability, rel.durability, rel.history)
    be = QoSProfile(depth=5, reliability=ReliabilityPolicy.BEST_EFFORT)
    assert _late_match_depth(be, 400).depth == 5
    # transient local: the depth is what a late joiner gets (the last value), kept
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    assert _late_match_depth(latched, 400).depth == 1
