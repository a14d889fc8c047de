"""`twip analyze` gives the metrics of C's module on the recorded arrays, plots and CSV rows.

A real recorder records a real publisher's synthetic run; the analyzer's numbers are compared
with ``twip_sim.metrics.table2`` applied directly to the arrays the publisher sent. A truncated
copy of the bag (killed recorder) is analyzed too: through a recovered copy, and its numbers are
those of the prefix that survived.
"""
import csv
import json
import math
import shutil
import subprocess

import numpy as np
import pytest

from bag_procs import PY, record_synthetic
from twip_bringup.bag import reindex
from twip_bringup.bag.reader import BagReader
from twip_msgs_py import contract
from twip_sim.metrics import table2


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("analyze")
    bag, a = record_synthetic(tmp, samples=480, rate=240.0, seed=11,
                              params=["flush_period_s:=0.1"],
                              run_info="scenario=position_hold balance_point_deg=0.0")
    cut = tmp / "cut"
    shutil.copytree(bag, cut)
    p = reindex.mcap_path(cut)
    with open(p, "r+b") as f:
        f.truncate(int(p.stat().st_size * 0.6))
    return tmp, bag, cut, a


def _recorded(bag, key="ground_truth"):
    """Indices of the published samples whose ground truth made it into the bag (best effort
    may drop one under load; the analyzer must then use exactly the recorded ones)."""
    r = BagReader(bag)
    return np.array([round((m.header.stamp.sec * 10**9 + m.header.stamp.nanosec)
                           * contract.CONTROL_RATE_HZ / 1e9)
                     for _, m in r.decoded([contract.topic(key).name])])


def _path(x, yaw):
    """Signed distance along the path (y = 0 in the synthetic run), the analyzer's P."""
    s = [x[0] * math.cos(yaw[0])]
    for i in range(1, len(x)):
        s.append(s[-1] + (x[i] - x[i - 1]) * math.cos(yaw[i - 1]))
    return np.array(s)


def _close(got: dict, want: dict):
    for grp in ("psi", "position"):
        for k, v in want[grp].items():
            if v is None:
                assert got[grp][k] is None, (grp, k)
            else:
                assert got[grp][k] == pytest.approx(v, rel=1e-9, abs=1e-9), (grp, k)


def _analyze(*args):
    out = subprocess.run([PY, "-m", "twip_bringup.cli", "analyze", *map(str, args)],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    return out


def test_metrics_equal_the_metrics_module_on_the_published_arrays(run):
    tmp, bag, _, a = run
    res = json.loads(_analyze(bag, "--json").stdout)
    k = _recorded(bag)
    assert 0.98 * 480 <= len(k) <= 480 and k[0] == 0
    assert res["source"] == "truth" and res["samples"] == len(k)
    assert res["scenario"] == "position_hold" and res["duration_s"] == pytest.approx(a["t"][k[-1]])
    assert (res["balance_point_deg"], res["psi_target_from"]) == (0.0, "run_info")
    assert res["rejected"] == {}  # a clean recording: every message passed the contract check
    want = table2(a["t"][k], a["psi"][k], _path(a["x"][k], a["yaw"][k]),
                  psi_target=math.radians(0.0))
    _close(res["metrics"], want)
    assert res["metrics"]["psi"]["settling_time_s"] is not None  # the run did settle
    assert set(res["metrics"]["psi"]) == {"rise_time_s", "settling_time_s", "overshoot_deg",
                                          "mae_deg", "rmse_deg"}
    assert set(res["metrics"]["position"]) == {"overshoot_mm", "mae_mm", "rmse_mm"}
    # measured topics: IMU attitude (same quaternions) and the drifting odometry
    res = json.loads(_analyze(bag, "--json", "--source", "measured", "--psi-target", "0.1")
                     .stdout)
    assert res["balance_point_deg"] == 0.1
    k, ko = _recorded(bag, "imu"), _recorded(bag, "odom")
    # P along the recorded odometry, at the IMU stamps (interpolated where an /odom was lost)
    p = np.interp(a["t"][k], a["t"][ko], _path(a["x_odom"][ko], a["yaw"][ko]))
    _close(res["metrics"], table2(a["t"][k], a["psi"][k], p, psi_target=math.radians(0.1)))


def test_many_bags_csv_plots_and_a_truncated_bag(run):
    tmp, bag, cut, a = run
    out = _analyze(bag, cut, "--json", "--csv", tmp / "runs.csv", "--plot", tmp / "plots")
    assert "recovered" in out.stderr  # the truncated bag was read through a recovered copy
    res = json.loads(out.stdout)
    assert [r["bag"] for r in res] == [str(bag), str(cut)]
    k = _recorded(cut)
    assert 100 < len(k) < 480 and res[1]["samples"] == len(k)
    _close(res[1]["metrics"], table2(a["t"][k], a["psi"][k], _path(a["x"][k], a["yaw"][k]),
                                     psi_target=math.radians(0.0)))
    rows = list(csv.DictReader(open(tmp / "runs.csv")))
    assert len(rows) == 2 and rows[0]["bag"] == str(bag)
    assert float(rows[0]["psi.mae_deg"]) == pytest.approx(res[0]["metrics"]["psi"]["mae_deg"])
    assert float(rows[1]["position.rmse_mm"]) == \
        pytest.approx(res[1]["metrics"]["position"]["rmse_mm"])
    for r in res:
        png = open(r["plot"], "rb").read()
        assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 20_000


def test_bad_bag_is_named(tmp_path):
    # a path that does not exist: refused before any work (usage error, 2)
    out = subprocess.run([PY, "-m", "twip_bringup.cli", "analyze", str(tmp_path / "nope")],
                         capture_output=True, text=True, timeout=30)
    assert out.returncode == 2 and "nope" in out.stderr
    # a folder that holds no bag: the reading failed (runtime failure, 1)
    (tmp_path / "empty").mkdir()
    out = subprocess.run([PY, "-m", "twip_bringup.cli", "analyze", str(tmp_path / "empty")],
                         capture_output=True, text=True, timeout=30)
    assert out.returncode == 1 and "empty" in out.stderr and "Traceback" not in out.stderr


def _bag_with_bad_messages(bag_dir):
    """A bag (written in-process) of 100 samples of ground truth and IMU in which 2 ground-truth
    messages carry NaN, 3 IMU quaternions are not unit, 1 IMU message is not CDR at all, and 1
    motor command has one effort value instead of two."""
    from rclpy.serialization import serialize_message
    from twip_bringup.bag.writer import BagWriter
    from twip_msgs_py import convert as cv
    keys = ("ground_truth", "imu", "device_motor_cmd")
    period = int(round(1e9 / contract.CONTROL_RATE_HZ))
    with BagWriter(bag_dir) as w:
        for k in keys:
            t = contract.topic(k)
            w.add_topic(t.name, t.msg_type, [])
        w.add_metadata("twip_run", {"run_info": "scenario=position_hold balance_point_deg=0.0"})
        for i in range(100):
            ns, psi = i * period, math.radians(-5.0) * math.exp(-i / 20.0)
            q = cv.pitch_yaw_to_quat(psi, 0.0)
            gt = cv.odom_to_msg("ground_truth", cv.OdomSample(ns, 0.001 * i, 0.0, 0.0, 0.0, 0.0,
                                                             psi, 0.0))
            if i in (10, 11):
                gt.pose.pose.position.x = float("nan")
            imu = cv.imu_to_msg(ns, q, (0.0, 0.0, 0.0))
            if i in (20, 21, 22):
                imu.orientation.w = 0.5
            cmd = cv.motor_cmd_to_msg(ns, 1.0, 1.0)
            if i == 30:
                cmd.effort = [1.0]
            w.write(contract.topic("ground_truth").name, serialize_message(gt), ns)
            w.write(contract.topic("imu").name,
                    b"\x00\x01not cdr" if i == 40 else serialize_message(imu), ns)
            w.write(contract.topic("device_motor_cmd").name, serialize_message(cmd), ns)
    return bag_dir


def test_undecodable_and_invalid_messages_are_counted_per_topic_not_dropped_silently(tmp_path):
    bag = _bag_with_bad_messages(tmp_path / "bad")
    out = _analyze(bag, "--json", "--csv", tmp_path / "r.csv")
    res = json.loads(out.stdout)
    assert res["rejected"] == {"/sim/ground_truth": 2, "/imu/data": 4, "/device/motor_cmd": 1}
    assert res["samples"] == 98  # the truth samples that passed the check, nothing else
    assert all(v is None or math.isfinite(v) for g in ("psi", "position")
               for v in res["metrics"][g].values())
    warn = [ln for ln in out.stderr.splitlines() if "rejected" in ln]
    assert len(warn) == 3, out.stderr  # one line per topic
    imu = next(ln for ln in warn if "/imu/data" in ln)
    assert "4 of 100 messages rejected" in imu and "cannot decode as sensor_msgs/msg/Imu" in imu
    gt = next(ln for ln in warn if "/sim/ground_truth" in ln)
    assert "2 of 100" in gt and "nan" in gt
    assert list(csv.DictReader(open(tmp_path / "r.csv")))[0]["rejected"] == "7"


def test_live_analysis_equals_the_bag_analysis_of_the_same_run(tmp_path):
    """The live summary and the recorded bag give the same numbers (one run, both listening)."""
    import signal
    from bag_procs import HERE, start_recorder, stop, wait_for
    # Both analyses over the same stamped window, which leaves out the first 100 samples (0.5 s
    # of wall time at 200 Hz): the topics are best effort (sensor data), the publisher starts
    # once *its* side of each match is complete, and a listener whose side completes later
    # (matching is not symmetric; a CI run saw the recorder miss the first 3) loses what came
    # before. Stamps are k / 40 Hz, so the 400 samples span 0 .. 9.975 s.
    window = ("--window", "2.5", "9.975")
    live = subprocess.Popen([PY, "-m", "twip_bringup.cli", "analyze", "--live", "--json",
                             "--psi-target", "0", *window], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    rec = start_recorder(tmp_path / "bag")
    try:
        pub = subprocess.run([PY, str(HERE / "bag_synth_pub.py"), "--out", str(tmp_path / "a.npz"),
                              "--samples", "400", "--rate", "200", "--seed", "7",
                              "--min-subs", "ground_truth=2", "--min-subs", "odom=2",
                              "--min-subs", "imu=2"],
                             capture_output=True, text=True, timeout=60)
        assert pub.returncode == 0, pub.stderr
    finally:
        stop(rec)
        live.send_signal(signal.SIGINT)
        out, err = live.communicate(timeout=30)
    assert live.returncode == 0, err
    got = json.loads(out)
    assert got["bag"] == "live" and got["samples"] >= 0.9 * 300
    assert got["stamp_first_s"] == pytest.approx(2.5) and got["stamp_last_s"] == \
        pytest.approx(9.975)
    from_bag = json.loads(_analyze(tmp_path / "bag", "--json", "--psi-target", "0",
                                   *window).stdout)
    assert got["samples"] == from_bag["samples"]
    assert (got["stamp_first_s"], got["stamp_last_s"]) == \
        (from_bag["stamp_first_s"], from_bag["stamp_last_s"])
    _close(got["metrics"], from_bag["metrics"])


def test_window_selects_the_stamped_samples_and_bad_windows_are_refused(run):
    _, bag, _, a = run
    lo, hi = 1.0, 3.0
    part = json.loads(_analyze(bag, "--json", "--window", lo, hi).stdout)
    k = [i for i in _recorded(bag) if lo <= a["t"][i] <= hi]
    assert part["samples"] == len(k) > 0.9 * (hi - lo) * contract.CONTROL_RATE_HZ
    assert (part["stamp_first_s"], part["stamp_last_s"]) == \
        pytest.approx((a["t"][k[0]], a["t"][k[-1]]), abs=1e-9)
    _close(part["metrics"], table2(a["t"][k] - a["t"][k[0]], a["psi"][k],
                                   _path(a["x"][k], a["yaw"][k]),
                                   psi_target=math.radians(0.0)))
    bad = subprocess.run([PY, "-m", "twip_bringup.cli", "analyze", str(bag), "--window", "3",
                          "1"], capture_output=True, text=True, timeout=30)
    assert bad.returncode == 2 and "--window 3.0 1.0" in bad.stderr


def test_a_window_with_too_few_samples_says_so_naming_the_window(run):
    """`--window 0 0` holds one sample: the error names the window, what it holds and the
    minimum (not a bare "fewer than 2 samples of ground_truth")."""
    _, bag, _, a = run
    t0 = a["t"][_recorded(bag)[0]]
    out = subprocess.run([PY, "-m", "twip_bringup.cli", "analyze", str(bag), "--window",
                          f"{t0:.6f}", f"{t0:.6f}"], capture_output=True, text=True, timeout=30)
    assert out.returncode == 1, out.stderr
    assert f"--window {t0:g} {t0:g} holds too few samples for --source truth: 1 sample(s) of " \
        "/sim/ground_truth; the metrics need at least 2" in out.stderr, out.stderr
    out = subprocess.run([PY, "-m", "twip_bringup.cli", "analyze", str(bag), "--source",
                          "measured", "--window", "0", "0"], capture_output=True, text=True,
                         timeout=30)
    assert out.returncode == 1 and "--window 0 0 holds too few samples for --source measured" \
        in out.stderr and "of /imu/data and" in out.stderr and "at least 2 of each" in \
        out.stderr, out.stderr


def test_an_interactive_run_s_psi_target_is_its_scenario_s_balance_point():
    # plant_sim gives `interactive` the scenarios' 1 deg; analyze looked it up in the script
    # registry, which has no `interactive`, and fell back to config/sim.yaml's 0 deg
    from types import SimpleNamespace

    from twip_bringup.cmd_analyze import _balance_point
    from twip_sim.nodes.plant_sim import get_scenario
    reader = SimpleNamespace(metadata={"twip_run": {"run_info": "scenario=interactive"}},
                             attachments={})
    want = get_scenario("interactive").balance_point_deg
    assert want == 1.0
    assert _balance_point(reader, None) == (want, "scenario interactive")


def _write_bag(bag_dir, run_info, n, msgs):
    """An MCAP bag (written in-process) of ``msgs(i, ns) -> {key: message}`` for n samples."""
    from rclpy.serialization import serialize_message
    from twip_bringup.bag.writer import BagWriter
    period = int(round(1e9 / contract.CONTROL_RATE_HZ))
    first = msgs(0, 0)
    with BagWriter(bag_dir) as w:
        for k in first:
            t = contract.topic(k)
            w.add_topic(t.name, t.msg_type, [])
        if run_info:
            w.add_metadata("twip_run", {"run_info": run_info})
        for i in range(n):
            for k, m in msgs(i, i * period).items():
                w.write(contract.topic(k).name, serialize_message(m), i * period)
    return bag_dir


def _strict_json(text):
    def refuse(c):
        raise AssertionError(f"{c} in the JSON")
    return json.loads(text, parse_constant=refuse)


def test_a_robot_that_fell_is_not_reported_settled_on_the_floor(tmp_path):
    # a bag with no balance point (a hardware bag): the target was the tail's mean, so a robot
    # lying at -80 deg read as settled there with an MAE of 2e-14 deg
    from twip_msgs_py import convert as cv

    def msgs(i, ns):
        psi = math.radians(-80.0) * min(1.0, i / 40.0)
        return {"imu": cv.imu_to_msg(ns, cv.pitch_yaw_to_quat(psi, 0.0), (0.0, 0.0, 0.0)),
                "odom": cv.odom_to_msg("odom", cv.OdomSample(ns, 0.0, 0.0, 0.0, 0.0, 0.0,
                                                             psi, 0.0))}
    bag = _write_bag(tmp_path / "fell", None, 400, msgs)
    out = _analyze(bag, "--source", "measured", "--plot", tmp_path / "plots")  # no traceback
    assert "fell: max |psi| 80.0 deg; no Table 2 figures" in out.stdout, out.stdout
    assert list((tmp_path / "plots").glob("*.png"))
    m = _strict_json(_analyze(bag, "--source", "measured", "--json").stdout)["metrics"]
    assert m["balanced"] is False and m["max_abs_psi_deg"] == pytest.approx(80.0)
    assert set(m["psi"].values()) == {None} and set(m["position"].values()) == {None}
    # one that stayed up gets its figures, and says it balanced
    up = _write_bag(tmp_path / "up", None, 400, lambda i, ns: {
        k: v for k, v in msgs(0, ns).items()})
    m = _strict_json(_analyze(up, "--source", "measured", "--json").stdout)["metrics"]
    assert m["balanced"] is True and m["psi"]["overshoot_deg"] == 0.0


def test_a_lost_odom_message_leaves_the_scenario_figures_finite(tmp_path):
    # --source measured: one /odom message missing inside the walk window made
    # steady_speed_mps NaN, and the JSON invalid (NaN); the figures now equal the simulator's,
    # with the figures the simulator gives and the bag can (balanced, final speed, turn drift,
    # release speed) among them
    from twip_msgs_py import convert as cv
    from twip_msgs_py.frames import pitch_yaw_to_quat
    from twip_sim import offline
    res = offline.run("walk_assist")
    r = res.rec
    drop = {280, 600, 1300}  # 7 s (walk), 15 s (turn), 32.5 s (release, hold)

    def msgs(i, ns):
        out = {"imu": cv.imu_to_msg(ns, pitch_yaw_to_quat(r["psi_meas"][i], r["phi_meas"][i]),
                                    (0.0, 0.0, 0.0))}
        if i not in drop:
            out["odom"] = cv.odom_to_msg("odom", cv.OdomSample(
                ns, r["x_meas"][i], r["y_meas"][i], r["yaw_meas"][i], r["v_meas"][i], 0.0,
                r["psi_meas"][i], 0.0))
        return out
    bag = _write_bag(tmp_path / "walk", "scenario=walk_assist", len(r["t"]), msgs)
    m = _strict_json(_analyze(bag, "--source", "measured", "--json").stdout)["metrics"]
    assert m["balanced"] is True
    for k in ("steady_speed_mps", "turn_rate_dps", "turn_drift_m", "stop_distance_m",
              "release_speed_mps", "release_rollback_m", "hold_drift_m", "hold_speed_mps",
              "final_speed_mps"):
        assert m[k] is not None and math.isfinite(m[k]), k
    assert m["steady_speed_mps"] == pytest.approx(0.375, abs=0.005)
    assert m["turn_rate_dps"] == pytest.approx(-15.0, abs=0.3)
    assert m["final_psi_ref_deg"] is None  # no /cascade/state in this bag: null, not NaN


def test_an_interactive_bag_gets_the_final_figures_the_launch_summary_gives(tmp_path):
    # `interactive` is plant_sim's scenario, not in the script registry: analyze gave none of
    # the final figures `twip launch` printed for the same run
    from twip_msgs_py import convert as cv

    def msgs(i, ns):
        psi = math.radians(1.0)
        od = cv.OdomSample(ns, 0.1 * i * 0.025, 0.0, 0.0, 0.1, 0.0, psi, 0.0)
        return {"imu": cv.imu_to_msg(ns, cv.pitch_yaw_to_quat(psi, 0.0), (0.0, 0.0, 0.0)),
                "odom": cv.odom_to_msg("odom", od)}
    bag = _write_bag(tmp_path / "inter", "scenario=interactive", 400, msgs)
    m = _strict_json(_analyze(bag, "--source", "measured", "--json").stdout)["metrics"]
    assert m["balanced"] is True and m["final_speed_mps"] == pytest.approx(0.1)
