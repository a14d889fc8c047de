import pytest
"""Garbage on the serial lines of the emulated-device graph, lockstep (issue 6, item 5).

plant_sim sits behind device_emulator and the serial bridges; the unchanged drivers and
controllers balance it. Once the run is under way the test injects, through the emulator's fault
services, random bytes on both lines and three MCU frames that fail their CRC. Safe behaviour:
the corrupted frames are never used (each costs its sample: no encoder reading, so no command,
and plant_sim counts a missed deadline and holds the previous command for that period), the
garbage is skipped and counted, nobody dies, and the robot stays balanced on the path of the
undisturbed run. The safety supervisor runs alongside (armed by the test at 0.1 s): it engages,
and the lost samples (at most 3 periods without encoders) never trip a protective stop.
"""
import json
import math
import pathlib
import threading

import numpy as np

from twip_bringup import launcher as L
from twip_drivers import emulated_graph as E
from twip_sim import offline
from twip_sim.nodes.plant_sim import get_scenario

DURATION = 3.0
ARM_AT_S = 0.1
FAULT_AT_S = 1.0
DT = 0.025
HOLD_S = 2.5  # wall s plant_sim holds the sample at ARM_AT_S and FAULT_AT_S (a `pause` fault)
# so that the injector's service calls land at those sim times whatever the machine's speed:
# sim time stands still at t - DT (the last published /clock) while plant_sim holds sample t
PAUSES = [{"kind": "pause", "target": "clock", "t0": t, "t1": t + DT / 2, "value": HOLD_S}
          for t in (ARM_AT_S, FAULT_AT_S)]


def _call(ex, stop, cli, req):
    while not stop.is_set() and not cli.service_is_ready():
        ex.spin_once(timeout_sec=0.01)
    fut = cli.call_async(req)
    while not stop.is_set() and not fut.done():
        ex.spin_once(timeout_sec=0.01)
    return fut.result() if fut.done() else None


def _injector(stop: threading.Event, done: list, states: list):
    """A node that arms the supervisor at sim time 0.1 s, calls the fault services at
    FAULT_AT_S (both on /clock) and records /safety/state."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticStatus
    from rclpy.executors import SingleThreadedExecutor
    from std_srvs.srv import Trigger

    from twip_control.nodes.supervisor import state_from_msg
    from twip_msgs_py import contract
    from twip_msgs_py import convert as cv
    from twip_msgs_py.qos import qos_profile
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        node = rclpy.create_node("fault_injector", context=ctx)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        now = [0]
        t = contract.topic("clock")
        subs = [node.create_subscription(t.msg_class(), t.name,
                                         lambda m: now.__setitem__(0, cv.clock_from_msg(m)),
                                         qos_profile(t))]
        t = contract.topic("safety_state")
        subs.append(node.create_subscription(t.msg_class(), t.name,
                                             lambda m: states.append(state_from_msg(m)),
                                             qos_profile(t)))
        # plant_sim waits for this node (extra_wait): report ready on /diagnostics, as every
        # node of the graph does, once /clock and /safety/state are matched, so no state of the
        # run is lost to discovery (a late match once left the check below without the states
        # before the faults)
        t = contract.topic("diagnostics")
        diag = node.create_publisher(t.msg_class(), t.name, qos_profile(t))
        while not stop.is_set() and now[0] == 0:
            ex.spin_once(timeout_sec=0.05)
            if all(sub.get_publisher_count() > 0 for sub in subs):
                diag.publish(cv.diagnostics_to_msg(0, "fault_injector", DiagnosticStatus.OK,
                                                   "ready", {"ready": "1"}))
        clients = {n: node.create_client(Trigger, f"/device_emulator/fault/{n}")
                   for n in ("mcu_garbage", "imu_garbage", "mcu_corrupt")}
        arm = node.create_client(Trigger, contract.supervisor_service("arm"))
        while not stop.is_set() and now[0] < round((ARM_AT_S - DT) * 1e9):
            ex.spin_once(timeout_sec=0.01)
        r = _call(ex, stop, arm, Trigger.Request())
        if r is not None and r.success:
            done.append(("arm", now[0]))
        while not stop.is_set() and now[0] < round((FAULT_AT_S - DT) * 1e9):
            ex.spin_once(timeout_sec=0.01)
        for name, cli in clients.items():
            r = _call(ex, stop, cli, Trigger.Request())
            if r is not None and r.success:
                done.append((name, now[0]))
        while not stop.is_set():
            ex.spin_once(timeout_sec=0.01)
    finally:
        rclpy.shutdown(context=ctx)


def test_garbage_and_corrupted_frames_on_the_serial_lines_keep_the_robot_balanced(tmp_path):
    specs = list(L.GRAPH) + [L.NodeSpec(*n) for n in E.NODES]  # GRAPH has the supervisor
    assert "safety_supervisor" in [sp.name for sp in specs]
    over = L.scenario_overrides("walk_assist", "lockstep", 0, str(tmp_path / "run"), DURATION,
                                extra_wait=E.NAMES + ("fault_injector",))
    over.update(E.overrides(str(tmp_path / "dev"), "lockstep"))
    over["plant_sim"]["step_deadline"] = 0.25  # a lost sample costs 0.25 s of wall time
    over["plant_sim"]["faults"] = json.dumps(PAUSES)
    ofile = L.write_overrides(tmp_path / "params_run.yaml", over, specs)
    files = L.param_files() + [str(pathlib.Path(L.param_files()[0]).with_name(E.PARAM_FILE))]
    graph = L.Graph(specs, lambda sp: L.node_argv(sp, files + [ofile]) + E.remap_args(sp.name),
                    log=lambda line: None, log_dir=tmp_path / "logs")
    stop, done, states = threading.Event(), [], []
    inj = threading.Thread(target=_injector, args=(stop, done, states), daemon=True)
    with graph:
        graph.wait_in_graph([sp.name for sp in specs], timeout=60)
        inj.start()
        try:
            graph.wait_exit("plant_sim", timeout=120)
            codes = graph.stop()
        finally:
            stop.set()
            inj.join(timeout=10)
    logs = {p.stem: p.read_text() for p in (tmp_path / "logs").iterdir()}
    assert all(c == 0 for c in codes.values()), (codes, logs)
    assert [n for n, _ in done] == ["arm", "mcu_garbage", "imu_garbage", "mcu_corrupt"], done
    rec, info = L.load_record(tmp_path / "run.npz")
    n = round(DURATION / info["dt"]) + 1
    assert info["samples"] == n
    # each corrupted frame cost its sample (never used), nothing else was lost for good: the
    # samples at 1.0 and 1.025 s (measured; before StampJoin.skip_absent the stages waited
    # their timeout again in the next sample too, and 1.05 s missed as well)
    assert 2 <= info["missed_deadlines"] <= 6, info["missed_deadlines"]
    mcu, imu = logs["mcu_bridge"], logs["imu_bridge"]
    assert "crc_errors 3" in mcu or "crc_errors 4" in mcu, mcu
    assert "garbage_bytes 0" not in mcu and "garbage_bytes 0" not in imu, (mcu, imu)
    # still balanced, on the undisturbed path (one held command per lost sample)
    off = offline.run(get_scenario("walk_assist", DURATION), seed=0).rec
    assert np.max(np.abs(rec["psi"])) < math.radians(5.0)
    assert np.max(np.abs(rec["psi"] - off["psi"])) < math.radians(1.0)
    assert np.max(np.abs(rec["p"] - off["p"])) < 0.05
    # the supervisor engaged before the faults and kept the motors on through them
    by = {x["stamp_ns"]: x for x in states}
    t_fault = done[1][1]
    engaged = [k for k in sorted(by) if by[k]["state"] == "balancing"]
    assert engaged and engaged[0] < t_fault, [by[k]["state"] for k in sorted(by)][:20]
    after = [by[k] for k in sorted(by) if k >= engaged[0]]
    assert all(x["motors_enabled"] and x["state"] != "protective_stop" for x in after), [
        (x["stamp_ns"], x["state"], x["reason"]) for x in after if not x["motors_enabled"]]
    assert max(x["encoder_age_s"] for x in after) <= 3 * info["dt"] + 1e-9
