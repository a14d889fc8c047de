"""`twip launch` as a user meets it: a recorded run with its summary, a dying node named in the
exit status, Ctrl-C stopping every process, and the user's hands driving an interactive graph."""
import json
import os
import pathlib
import re
import signal
import subprocess
import sys
import threading
import time
import uuid

import numpy as np
import pytest

from twip_bringup import launcher as L
from twip_sim._cfg import load_sim_config


def _twip(*args, env=None, **kw):
    return [sys.executable, "-m", "twip_bringup.cli", *args]


def _procs_with_mark(mark):
    """pids of processes whose environment carries TWIP_TEST_MARK=mark."""
    out = []
    for d in pathlib.Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            if f"TWIP_TEST_MARK={mark}".encode() in (d / "environ").read_bytes():
                out.append(int(d.name))
        except OSError:
            pass
    return out


def test_launch_records_and_prints_the_table2_summary(tmp_path):
    run_dir = tmp_path / "demo"
    # with a fault program for plant_sim: the MCU's hardware e-stop for the last 0.1 s
    p = subprocess.run(_twip("launch", "--scenario", "position_hold", "--duration", "2",
                             "--record", str(run_dir), "--faults",
                             '[{"kind": "estop", "target": "mcu", "t0": 1.9, "t1": 5}]'),
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    out = p.stdout
    assert "[plant_sim] [WARN] fault estop: the MCU's hardware e-stop input asserted at " \
        "t=1.900 s" in out and "-> protective_stop: hardware e-stop" in out, out[-3000:]
    assert "| pitch psi" in out and "| position P" in out
    assert "[plant_sim]" in out and "[mixer]" in out  # node logs, prefixed
    # when the launcher saw every node and when sample 0 went out: two events nothing orders
    # (plant_sim's own discovery may see the graph before the launcher's probe does)
    up = re.search(r"graph up in ([0-9.]+) s, sample 0 at ([0-9.]+) s; run took", out)
    assert up and float(up[1]) > 0 and float(up[2]) > 0, out[-3000:]
    assert (run_dir / "bag" / "metadata.yaml").is_file()
    assert f"bag:    {run_dir / 'bag'}" in out
    assert (run_dir / "plots" / "position_hold.png").is_file()
    rec, info = L.load_record(run_dir / "run")
    assert info["samples"] == 81 and info["missed_deadlines"] == 0
    assert (run_dir / "logs" / "cascade.log").is_file()


def test_a_dying_node_ends_the_run_naming_it(tmp_path):
    with pytest.raises(L.NodeDied) as e:
        L.run_graph("position_hold", "lockstep", run_dir=tmp_path, duration_s=1.0,
                    log=lambda line: None,
                    node_overrides={"steering": {"voltage_limit_v": -3.0}})
    assert e.value.name == "steering" and e.value.code == 2
    assert "voltage_limit_v" in (tmp_path / "logs" / "steering.log").read_text()


def test_ctrl_c_stops_every_node(tmp_path):
    mark = uuid.uuid4().hex
    env = dict(os.environ, TWIP_TEST_MARK=mark)
    p = subprocess.Popen(_twip("launch", "--scenario", "interactive", "--mode", "realtime",
                               "--record", str(tmp_path / "run")), env=env,
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines = []
    try:
        t0 = time.monotonic()
        for line in p.stdout:
            lines.append(line)
            if L.START_MARK in line:
                break
            assert time.monotonic() - t0 < 90, "".join(lines)
        assert len(_procs_with_mark(mark)) >= 1 + len(L.GRAPH) + 1  # launcher, nodes, recorder
        time.sleep(2.0)  # let the interactive run simulate some samples (realtime)
        p.send_signal(signal.SIGINT)
        rest = p.communicate(timeout=60)[0]
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 130, "".join(lines) + rest
    assert "interrupted" in rest and "| pitch psi" in rest
    assert _procs_with_mark(mark) == [], "node processes survived Ctrl-C"


HOLD_S = 4.0
HOLD = [{"kind": "pause", "target": "clock", "t0": 1.0, "t1": 1.01, "value": HOLD_S}]


def test_the_users_hands_drive_an_interactive_graph(tmp_path):
    import rclpy

    from twip_msgs_py import contract
    from twip_msgs_py import convert as cv
    from twip_msgs_py.qos import qos_profile

    result = {}

    def run():
        try:
            result["run"] = L.run_graph("interactive", "lockstep", run_dir=tmp_path,
                                        duration_s=4.0, log=lambda line: None,
                                        node_overrides={"plant_sim": {
                                            "hands_timeout": 60.0, "faults": json.dumps(HOLD)}})
        except Exception as e:  # noqa: BLE001 - reported by the assertion below
            result["error"] = e

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        node = rclpy.create_node("hands_probe", context=ctx)
        pubs = {s: node.create_publisher(contract.topic(f"hands_{s}").msg_class(),
                                         contract.topic(f"hands_{s}").name,
                                         qos_profile(contract.topic(f"hands_{s}")))
                for s in ("left", "right")}
        th = threading.Thread(target=run, daemon=True)
        th.start()
        t0 = time.monotonic()
        # 7.5 N per grip, from the moment plant_sim has matched both publishers (reliable QoS)
        # until the run ends; plant_sim holds sample 1 s for HOLD_S wall s, so the hands are
        # on the handrail from then on whatever the machine's speed
        while not all(p.get_subscription_count() > 0 for p in pubs.values()):
            assert time.monotonic() - t0 < 60 and th.is_alive(), result
            time.sleep(0.05)
        while th.is_alive() and time.monotonic() - t0 < 120:
            for s, p in pubs.items():
                p.publish(cv.force_to_msg(f"hands_{s}", 0, 7.5))
            th.join(timeout=0.05)
    finally:
        rclpy.shutdown(context=ctx)
    assert "error" not in result, result.get("error")
    rec, info = L.load_record(tmp_path / "run")
    assert info["scenario"] == "interactive" and info["samples"] == 161
    assert np.all(rec["f_l_true"][-120:] == 7.5) and np.all(rec["f_r_true"][-120:] == 7.5)
    assert rec["v"][-1] > 0.05, "15 N on the handrail should walk the robot forward"


def test_realtime_mode_is_paced_by_the_wall_clock(tmp_path):
    res = L.run_graph("position_hold", "realtime", run_dir=tmp_path, duration_s=1.5,
                      log=lambda line: None)
    info = res.info
    assert info["samples"] == 61
    sim_s = info["samples"] * info["dt"]
    assert info["wall_s"] >= 0.97 * sim_s, info  # not faster than real time
    # every sample got either its command or was counted as a missed deadline
    assert info["latency_ms"]["n"] + info["missed_deadlines"] >= info["samples"]
    # each command acted when it arrived (realtime_delay arrival): after its sample's instant,
    # so no sooner than the sample left plant_sim, and within the period (realtime_factor 1:
    # wall s = sim s); sample 0 (start-up) and samples without their own command at
    # actuation_delay_s
    rec, _ = L.load_record(res.record)
    fresh = (rec["cmd_fresh"] == 1.0) & (np.arange(len(rec["t"])) > 0)
    assert fresh.sum() >= 40
    applied, lat = rec["applied_delay_s"][fresh], rec["latency_s"][fresh]
    assert np.all(applied >= lat) and np.all(applied <= info["dt"]), (applied, lat)
    assert np.median(applied - lat) < 0.005  # plant_sim's own step before the sample left
    fixed = load_sim_config()["actuation_delay_s"]
    assert np.all(rec["applied_delay_s"][~fresh] == fixed)
    assert len(set(applied)) > 1  # measured, not a constant


def test_a_stall_of_plant_sim_itself_costs_only_the_samples_it_spans(tmp_path):
    """SIGSTOP plant_sim for 0.2 s in a realtime run: its wall-clock schedule slips behind, and
    the commands after it must still count as on time (each is judged from the tick that made
    its sample, not from the original schedule -- which once made every later sample a miss)."""
    state = {}

    def stall(graph):
        if not graph.run_started.is_set() or "done" in state:
            return
        state.setdefault("t0", time.monotonic())
        if time.monotonic() - state["t0"] > 0.8:
            pid = graph.pids()["plant_sim"]
            os.kill(pid, signal.SIGSTOP)
            time.sleep(0.2)
            os.kill(pid, signal.SIGCONT)
            state["done"] = True

    res = L.run_graph("position_hold", "realtime", run_dir=tmp_path, duration_s=5.0,
                      log=lambda line: None, every=stall)
    assert state.get("done")
    rec, info = L.load_record(res.record)
    assert info["samples"] == 201
    # sim time stops with plant_sim, so the stall itself costs a sample or two; the old rule
    # missed every sample after it (~34 of a 3 s run); a loaded machine adds a few of its own
    assert info["missed_deadlines"] <= 20, info["missed_deadlines"]
    assert np.sum(rec["cmd_fresh"][-80:] == 0.0) <= 5  # on time again after it


def test_realtime_delay_fixed_applies_the_lockstep_delay(tmp_path):
    res = L.run_graph("position_hold", "realtime", run_dir=tmp_path, duration_s=0.5,
                      log=lambda line: None,
                      node_overrides={"plant_sim": {"realtime_delay": "fixed"}})
    rec, _ = L.load_record(res.record)
    assert np.all(rec["applied_delay_s"] == load_sim_config()["actuation_delay_s"])
