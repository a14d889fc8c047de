"""The real node graph, recorded: the bag holds every sample, and its analysis equals the live one.

`launcher.run_graph` (the graph behind `twip launch`) runs position_hold in lockstep with the
recorder; rosbags decodes the bag independently, and `twip analyze` of the bag must give the
metrics of the run's own record (the live summary, computed by twip_sim.metrics on the
simulator's state) - psi exactly, P to the along-track approximation of the path length.
"""
import math

import numpy as np
import pytest
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore

from twip_bringup import launcher
from twip_bringup.cmd_analyze import analyze, load_run
from twip_msgs_py import contract


@pytest.fixture(scope="module")
def graph_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("graph")
    res = launcher.run_graph("position_hold", "lockstep", seed=2, run_dir=d, record_bag=True,
                             log=lambda s: None)
    return d, res


def test_bag_has_every_sample_and_the_true_state(graph_run):
    d, res = graph_run
    rec, info = launcher.load_record(d / "run")
    n = len(rec["t"])
    ts = get_typestore(Stores.ROS2_JAZZY)
    gt = contract.topic("ground_truth").name
    with Reader(res.bag) as r:
        counts = {c.topic: c.msgcount for c in r.connections}
        psi = []
        for c, _, raw in r.messages([c for c in r.connections if c.topic == gt]):
            o = ts.deserialize_cdr(raw, c.msgtype).pose.pose.orientation
            psi.append(math.asin(2 * (o.w * o.y - o.z * o.x)))
    for k in ("ground_truth", "imu", "device_motor_cmd", "balance_voltage", "clock"):
        assert counts[contract.topic(k).name] == n, k
    np.testing.assert_allclose(psi, rec["psi"], atol=1e-12)


def test_bag_analysis_equals_the_live_summary(graph_run):
    d, res = graph_run
    live = launcher.record_metrics(d / "run")
    got = analyze(load_run(res.bag))
    assert got["scenario"] == "position_hold" and got["balance_point_deg"] == \
        pytest.approx(launcher.load_record(d / "run")[1]["balance_point_deg"])
    # psi is recorded exactly; P is rebuilt from the recorded x, y (the bag carries no path
    # length), which agrees with the simulator's path length to well under a micrometre
    for grp, rel, abs_ in (("psi", 1e-9, 1e-9), ("position", 1e-6, 1e-3)):
        for k, v in live[grp].items():
            g = got["metrics"][grp][k]
            assert (g is None) if v is None else g == pytest.approx(v, rel=rel, abs=abs_), k
    assert live["psi"]["mae_deg"] is not None  # the full 15 s run settles: MAE compared too


def test_paper_figure_from_the_bag(graph_run, tmp_path):
    import json
    import subprocess
    import sys
    d, res = graph_run
    out = subprocess.run([sys.executable, "-m", "twip_bringup.cli", "analyze", str(res.bag),
                          "--json", "--plot", str(tmp_path)], capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0, out.stderr
    got = json.loads(out.stdout)
    for key in ("plot", "plot_paper"):
        png = open(got[key], "rb").read()
        assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 30_000, key
    from twip_bringup.cmd_analyze import figure_record, load_run
    rec = figure_record(load_run(res.bag))
    run_rec, _ = launcher.load_record(d / "run")
    np.testing.assert_allclose(rec["psi"], run_rec["psi"], atol=1e-12)
    for k in ("v_left", "v_right", "psi_ref", "v_ref", "w"):  # the same numbers, through DDS
        assert np.array_equal(rec[k], run_rec[k]), k
    assert np.isfinite(rec["v_psi"]).all() and np.isfinite(rec["torque"]).all()


def test_walk_assist_bag_gives_the_live_summary_s_walk_figures(tmp_path):
    """`twip analyze` of a walk_assist bag reports the scenario's own figures (speed, turn,
    stop, roll-back, hold) equal to those of the run's record (what `twip launch` prints)."""
    from twip_bringup.cmd_analyze import SCENARIO_FIGURE_KEYS, csv_row
    res = launcher.run_graph("walk_assist", "lockstep", seed=0, run_dir=tmp_path,
                             record_bag=True, log=lambda s: None)
    live = launcher.record_metrics(tmp_path / "run")
    full = analyze(load_run(res.bag))
    got = full["metrics"]
    keys = [k for k in SCENARIO_FIGURE_KEYS if k in live]
    row = csv_row(full)  # --csv: a column per figure, empty (None) where the scenario has none
    assert set(SCENARIO_FIGURE_KEYS) <= set(row)
    assert row["stop_distance_m"] == got["stop_distance_m"]
    assert row["final_error_m"] is None
    assert {"steady_speed_mps", "turn_rate_dps", "stop_distance_m", "release_rollback_m",
            "hold_speed_mps"} <= set(keys)
    for k in keys:
        assert got[k] == pytest.approx(live[k], rel=1e-6, abs=1e-6), k
    assert 0.36 <= got["steady_speed_mps"] <= 0.44 and got["stop_distance_m"] < 0.5
    # the whole run covers every window; a bag that ends inside one says so
    from twip_bringup.cmd_analyze import _figures_line
    assert "scenario_windows_cut" not in got
    cut = analyze(load_run(res.bag, window=(0.0, 16.0)))["metrics"]  # inside "turn" (13.5-17.5)
    assert cut["scenario_windows_cut"] == ["turn"]
    assert "from part of the window(s) turn: the bag ends inside them" in _figures_line(cut)

    from twip_bringup.cmd_analyze import run_arrays
    run = load_run(res.bag)

    def again(series, source):  # the same run's other series through the same analysis
        r = run_arrays(series, source, "again", "scenario=walk_assist",
                       (run["balance_point_deg"], run["psi_target_from"]))
        r.update({k: run[k] for k in ("intent_params", "rejected", "rejections")})
        return analyze(r)
    # a bag holding some messages twice: one sample per stamp (the figures were NaN)
    dup = again({k: v + v[::50] for k, v in run["series"].items()}, run["source"])
    assert dup["samples"] == full["samples"]
    for k in keys:
        assert dup["metrics"][k] == got[k], k
    # --source measured: the figures from /odom, as on a robot without /sim/ground_truth
    # (they came from the ground truth, labelled measured)
    measured = analyze(load_run(res.bag, source="measured"))["metrics"]
    robot = again({**run["series"], "ground_truth": []}, "measured")["metrics"]
    for k in keys:
        assert measured[k] == pytest.approx(robot[k], rel=1e-12, abs=1e-12), k
    assert measured["hold_speed_mps"] != got["hold_speed_mps"]
