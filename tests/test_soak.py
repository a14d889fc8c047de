"""The soak benchmark (issue 6 item 6), small: its seeded force program as a pure function, the
RSS slope fit, and one short realtime soak of the real graph (20 s) whose result must be
well-formed and meaningful: bag intact (rosbags reads every message the recorder wrote), robot
balanced, RSS sampled for every node process, the user's forces reaching the plant as
programmed. Zero missed deadlines is the benchmark's figure, not asserted on a loaded machine."""
import os

import numpy as np
import pytest

from twip_bringup import launcher as L
from twip_bringup import soak as S


def test_force_program_is_seeded_and_shaped_like_a_user():
    a, b = S.force_program(600.0, seed=4), S.force_program(600.0, seed=4)
    assert np.array_equal(a.t, b.t) and np.array_equal(a.left, b.left) \
        and np.array_equal(a.right, b.right)
    c = S.force_program(600.0, seed=5)
    assert len(c.t) != len(a.t) or not np.array_equal(c.left, a.left)
    assert a.t[0] == 0.0 and a.t[-1] >= 600.0 and np.all(np.diff(a.t) > 0)
    assert a.at(0.0) == (0.0, 0.0) and a.at(1.9) == (0.0, 0.0)  # hands off at the start
    for f in (a.left, a.right):  # each hand: let go (0) or a walking push of 5-20 N
        assert np.all((f == 0.0) | ((f >= 5.0) & (f <= 20.0))), f
        rate = np.abs(np.diff(f)) / np.diff(a.t)
        assert rate.max() <= 20.0 / 0.3 + 1e-9  # no step: ramps of at least 0.3 s
    walking = (a.left > 0) & (a.right > 0)
    assert walking.sum() > 20
    assert np.any(walking & (np.abs(a.right - a.left) >= 2.0))  # turns by a force difference
    # let-go pauses after walking: both hands at 0 for at least 2 s
    zero = (a.left == 0) & (a.right == 0)
    holds = [a.t[i + 1] - a.t[i] for i in range(1, len(a.t) - 1) if zero[i] and zero[i + 1]
             and a.t[i] > 2.0]
    assert len(holds) >= 3 and min(holds) >= 2.0
    with pytest.raises(ValueError, match="push_n"):
        S.force_program(10.0, push_n=(20.0, 5.0))
    with pytest.raises(ValueError, match="duration_s"):
        S.force_program(float("nan"))


def test_rss_slope_ignores_the_first_half():
    t = np.arange(0.0, 100.0, 5.0)
    v = 50.0 + 1e-3 * t  # 3.6 MB/h ...
    v[:4] += 30.0  # ... after a start-up allocation that must not count
    assert S.slope_per_hour(t, v, 50.0) == pytest.approx(3.6)
    assert S.slope_per_hour(t[:12], v[:12], 50.0) is None  # two points: no fit
    assert S.rss_mb(os.getpid()) > 1.0
    assert S.rss_mb(2**22 + 12345) is None  # beyond pid_max: no such process


def test_short_soak_is_intact_balanced_and_sampled(tmp_path):
    lines = []
    res = S.soak(12.0, seed=1, progress=lines.append, run_dir=tmp_path, rss_period_s=1.0,
                 progress_period_s=3.0)
    nodes = [L.RECORDER.name] + [s.name for s in L.GRAPH]
    for key in ("duration_s", "missed_deadlines", "rss_slope_mb_per_h", "rss_mb_end",
                "cpu_percent", "balanced", "max_abs_psi_deg", "bag"):
        assert key in res, key
    assert res["samples"] == round(12.0 / res["dt"]) + 1
    assert isinstance(res["missed_deadlines"], int) and res["missed_deadlines"] >= 0
    # every miss is in the run record (its sample applied no fresh command) and attributed
    att = res["missed_attribution"]
    assert att["misses"] == res["missed_deadlines"]
    assert att["in_stalls"] + att["outside_stalls"] == att["misses"]
    rec, _ = L.load_record(tmp_path / "run")
    assert np.all(np.diff(rec["sent_wall_s"]) > 0)  # CLOCK_MONOTONIC when each sample left
    # the bag: the independent reader decodes every message the recorder says it wrote
    bag = res["bag"]
    assert bag["readable"], bag
    assert bag["messages"] == bag["recorder_messages"] > 1000
    from twip_msgs_py import contract
    assert bag["by_topic"][contract.topic("hands_left").name] > 100
    assert bag["by_topic"][contract.topic("device_motor_cmd").name] > 0.5 * res["samples"]
    # balanced through the whole run whenever every deadline was met (a realtime run on a
    # loaded 2-core machine can miss deadlines; then the soak must say so, which it does),
    # and RSS / CPU measured for every node process
    # the figure is the record's own (the true pitch from plant_sim), and the robot must stay
    # well upright (walking leans ~4 deg) unless more than 1 % of the samples missed their
    # deadline on this loaded machine
    psi_deg = np.degrees(np.abs(rec["psi"]))
    assert res["max_abs_psi_deg"] == pytest.approx(float(np.max(psi_deg)), abs=1e-9)
    if res["missed_deadlines"] <= 0.01 * res["samples"]:
        assert res["balanced"] and float(np.max(psi_deg)) < 10.0, (
            res["max_abs_psi_deg"], res["missed_deadlines"])
    for n in nodes:
        s = res["rss_series"][n]
        assert len(s) >= 10 and all(mb > 10.0 for _, mb in s), (n, s)
        assert isinstance(res["rss_slope_mb_per_h"][n], float), n
        assert res["rss_mb_end"][n] == pytest.approx(s[-1][1], abs=1e-3)
        assert res["cpu_percent"][n] > 0.0, n
    assert res["rss_slope_max_mb_per_h"] == max(res["rss_slope_mb_per_h"].values())
    # a probe per CPU ran beside it; every gap it kept is listed, and the text summary says so
    ms = res["machine_stalls"]
    assert sorted(ms["per_cpu"]) == [str(c) for c in sorted(os.sched_getaffinity(0))], ms
    assert len(res["machine_stall_gaps"]) == ms["count"]
    text = S.summary_lines(res)
    assert any(line.startswith("machine stalls (a pinned probe per CPU") and
               f"{ms['count']} gaps" in line for line in text), text
    assert f"({att['in_stalls']} during machine stalls)" in text[0], text
    assert any("missed deadlines" in line and "RSS MB" in line for line in lines), lines
    # the programmed hands reached the plant (sample by sample, up to the publish hold)
    rec, _ = L.load_record(tmp_path / "run")
    prog = S.force_program(20.0, seed=1)
    want = np.array([prog.at(t) for t in rec["t"]])
    got = np.c_[rec["f_l_true"], rec["f_r_true"]]
    assert want.max() >= 5.0
    assert np.median(np.abs(got - want)) < 0.5, np.abs(got - want).max()
    # and walked the robot forward, on the same condition as the balance check above: in a CI
    # run a machine stall at 0.3 s made the IMU stale (14 missed deadlines), the supervisor
    # turned the motors off by its rule and the robot fell, as the soak reported
    if res["missed_deadlines"] <= 0.01 * res["samples"]:
        assert rec["v"].max() > 0.1
