"""The recorder writes a rosbag2-compatible bag that independent readers decode correctly.

A real recorder process records a real publisher process (synthetic run on the contract's
topics); the bag is then read by rosbags (its own CDR decoder, with the definitions stored in the
bag) and by the mcap library, and the decoded values are compared with what was published.
"""
import math

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.msg import get_types_from_msg

from bag_procs import record_synthetic
from twip_bringup.bag import msgdef, reindex
from twip_msgs_py import contract

N = 400


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    return record_synthetic(tmp_path_factory.mktemp("rec"), samples=N, rate=200.0, seed=3)


def _rosbags_decode(bag):
    """{topic: [decoded messages]} with rosbags, types built from the bag's own schemas."""
    ts = get_typestore(Stores.EMPTY)
    out = {}
    with Reader(bag) as r:
        for c in r.connections:
            assert c.msgdef.data, f"{c.topic}: no stored definition"
            ts.register(get_types_from_msg(c.msgdef.data, c.msgtype))
        for c, _, raw in r.messages():
            out.setdefault(c.topic, []).append(ts.deserialize_cdr(raw, c.msgtype))
        meta = {c.topic: (c.msgtype, c.msgcount, c.digest, c.ext) for c in r.connections}
    return out, meta


def _index(stamp) -> int:
    """The sample number k of a header stamp t_k = k * T_s."""
    ns = stamp.sec * 10**9 + stamp.nanosec
    k = round(ns * contract.CONTROL_RATE_HZ / 1e9)
    assert abs(k * 1e9 / contract.CONTROL_RATE_HZ - ns) < 1, ns
    return k


def test_rosbags_decodes_what_was_published(run):
    bag, a = run
    msgs, meta = _rosbags_decode(bag)
    name = lambda k: contract.topic(k).name  # noqa: E731
    # every contract topic is in the bag, with the contract's type and its type hash
    for t in contract.TOPICS.values():
        typ, _, digest, ext = meta[t.name]
        assert typ == t.msg_type and digest == msgdef.type_hash(t.msg_type).strip()
        assert digest.startswith("RIHS01_")
        assert ext.serialization_format == "cdr"
        want = "BEST_EFFORT" if t.qos == contract.SENSOR else "RELIABLE"
        assert ext.offered_qos_profiles[0].reliability.name == want
    # reliable topics: every sample (the publisher started only after both sides of every
    # topic had matched, see bag_procs.record_synthetic); best effort may lose a sample under
    # load. Content is exact for what arrived.
    for k in ("device_motor_cmd", "hands_left", "hands_right"):
        ks = [_index(m.header.stamp) for m in msgs[name(k)]]
        assert ks == list(range(N)) and meta[name(k)][1] == N, k
    for k in ("clock", "ground_truth", "imu", "handrail_right"):
        assert 0.97 * N <= len(msgs[name(k)]) == meta[name(k)][1] <= N, k
    gt = msgs[name("ground_truth")]
    idx = np.array([_index(m.header.stamp) for m in gt])  # which published sample each is
    assert list(idx) == sorted(set(idx))
    assert [m.pose.pose.position.x for m in gt] == list(a["x"][idx])
    q = [m.pose.pose.orientation for m in gt]
    psi = [math.asin(2 * (o.w * o.y - o.z * o.x)) for o in q]
    np.testing.assert_allclose(psi, a["psi"][idx], atol=1e-12)
    mc = msgs[name("device_motor_cmd")]
    k0 = _index(mc[0].header.stamp)
    assert [list(m.effort) for m in mc] == [[vl, vr] for vl, vr in zip(a["vl"][k0:],
                                                                         a["vr"][k0:])]
    assert list(mc[0].name) == list(contract.WHEEL_JOINTS)
    hl = msgs[name("hands_left")]
    assert [m.wrench.force.x for m in hl] == list(a["fl"][_index(hl[0].header.stamp):])
    assert hl[0].header.frame_id == contract.FRAME_HANDRAIL_LEFT
    # the publisher's /diagnostics (the recorder's own are in the bag too, see test_recorder_loss)
    diag = [m for m in msgs[name("diagnostics")] if m.status[0].name == "bag_synth_pub"]
    assert N // int(contract.CONTROL_RATE_HZ) - 1 <= len(diag) <= N // int(contract.CONTROL_RATE_HZ)
    assert diag[-1].status[0].values[0].value == str(N - int(contract.CONTROL_RATE_HZ))


def test_mcap_layout_is_what_rosbag2_writes(run):
    bag, _ = run
    path = reindex.mcap_path(bag)
    assert path.name == f"{bag.name}_0.mcap" and reindex.is_complete(path)
    with open(path, "rb") as f:
        r = make_reader(f)
        assert r.get_header().profile == "ros2"
        s = r.get_summary()
        for sc in s.schemas.values():
            assert sc.encoding == "ros2msg"
            text = sc.data.decode()
            assert text.startswith(msgdef.msg_text(sc.name))  # root .msg verbatim
            assert text == msgdef.full_text(sc.name)
        wrench = next(sc for sc in s.schemas.values()
                      if sc.name == "geometry_msgs/msg/WrenchStamped").data.decode()
        assert "\n" + "=" * 80 + "\nMSG: geometry_msgs/Wrench\n" in wrench
        assert "MSG: builtin_interfaces/Time\n" in wrench
        for ch in s.channels.values():
            assert ch.message_encoding == "cdr"
            assert set(ch.metadata) == {"offered_qos_profiles", "topic_type_hash"}
            assert yaml.safe_load(ch.metadata["offered_qos_profiles"])[0]["history"] == \
                "keep_last"
        meta = {m.name: m.metadata for m in r.iter_metadata()}
        info = yaml.safe_load(meta["rosbag2"]["serialized_metadata"])  # unwrapped, as rosbag2
        assert info["version"] == 9 and info["storage_identifier"] == "mcap"
        assert info["message_count"] == s.statistics.message_count
        assert meta["twip_run"]["run_info"] == "synthetic test run"
        atts = {a.name: a for a in r.iter_attachments()}
    # the parameter snapshot: every config file of the run, verbatim
    from twip_msgs_py.paths import config_dir
    files = sorted(config_dir().glob("*.yaml"))
    assert files, "config/ has no yaml files to snapshot"
    for f in files:
        assert atts[f"config/{f.name}"].data == f.read_bytes()
        assert atts[f"config/{f.name}"].media_type == "application/yaml"
    # a bare .mcap (no metadata.yaml) is a bag too, as for `ros2 bag info x.mcap`
    with Reader(path) as r:
        assert r.message_count == info["message_count"]
        assert {c.topic for c in r.connections} == {t.name for t in contract.TOPICS.values()}
    # metadata.yaml agrees with the file
    disk = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert disk == info


def test_mcap_reader_decodes_the_same_bytes_as_rclpy(run):
    from rclpy.serialization import deserialize_message
    from twip_bringup.bag.reader import BagReader
    bag, a = run
    r = BagReader(bag)
    assert r.report is None  # complete file: no recovery needed
    hands = [m.wrench.force.x for _, m in r.decoded([contract.topic("hands_right").name])]
    assert hands == list(a["fr"])
    bm = next(r.messages([contract.topic("clock").name]))
    cls = contract.topic("clock").msg_class()
    assert deserialize_message(bm.data, cls).clock.nanosec == 0
    assert bm.log_time >= bm.publish_time > 0


def test_foxglove_layout_matches_the_contract():
    """docs/foxglove_layout.json: Foxglove's layout format, panels for the bag's topics."""
    import json
    import pathlib
    import re
    f = pathlib.Path(__file__).resolve().parents[1] / "docs" / "foxglove_layout.json"
    lay = json.loads(f.read_text())
    assert set(lay) >= {"configById", "layout", "globalVariables", "userNodes"}

    def leaves(node):
        if isinstance(node, str):
            return [node]
        assert node["direction"] in ("row", "column") and 0 < node["splitPercentage"] < 100
        return leaves(node["first"]) + leaves(node["second"])

    assert sorted(leaves(lay["layout"])) == sorted(lay["configById"])
    names = {t.name for t in contract.TOPICS.values()}
    script = next(iter(lay["userNodes"].values()))["sourceCode"]
    outputs = set(re.findall(r'export const output = "([^"]+)"', script))
    assert outputs and all(o.startswith("/studio_script/") for o in outputs)
    assert set(re.findall(r'"(/[a-z_/]+)"', script.split("export const output")[0])) <= names
    plotted = set()
    for pid, cfg in lay["configById"].items():
        if pid.startswith("Plot!"):
            for p in cfg["paths"]:
                topic = re.match(r"(/[A-Za-z0-9_/]+)", p["value"]).group(1)
                assert topic in names | outputs, p["value"]
                plotted.add(topic)
        else:
            assert pid.startswith("RawMessages!") and cfg["topicPath"] == \
                contract.topic("diagnostics").name
    for k in ("ground_truth", "device_motor_cmd", "handrail_left", "hands_right", "odom"):
        assert contract.topic(k).name in plotted, k


def test_bag_info_lists_topics_counts_and_snapshot(run):
    import subprocess
    from bag_procs import PY
    bag, _ = run
    out = subprocess.run([PY, "-m", "twip_bringup.cli", "bag", "info", str(bag)],
                         capture_output=True, text=True, timeout=30)
    assert out.returncode == 0, out.stderr
    line = next(ln for ln in out.stdout.splitlines() if contract.topic("hands_left").name in ln)
    assert line.split()[-1] == str(N)
    assert "attachment config/" in out.stdout and "twip_run" in out.stdout


@pytest.mark.parametrize("param, needle", [
    ("topics:=[imu, nope]", "'nope'"),
    ("queue_depth:=0", "parameter 'queue_depth'"),
    # the wrong type: rclpy's InvalidParameterTypeException, named with the value
    ("flush_period_s:=1", "parameter 'flush_period_s': Trying to set parameter "
                          "'flush_period_s' to '1' of type 'INTEGER', expecting type 'DOUBLE'"),
    ("queue_depth:=2.5", "parameter 'queue_depth'"),
    ("topics:=imu", "parameter 'topics'"),
    ("config_files:=[/nonexistent/x.yaml]", "/nonexistent/x.yaml")])
def test_recorder_refuses_bad_parameters(tmp_path, param, needle):
    from bag_procs import start_recorder, stop
    p = start_recorder(tmp_path / "bag", param)
    try:
        p.wait(timeout=20)
    finally:
        out = stop(p)
    assert p.returncode == 2 and needle in out and "Traceback" not in out, out
    assert out.startswith("config error: recorder: "), out
    assert not (tmp_path / "bag").exists()  # refused before the bag folder is created


def test_recorder_refuses_a_used_folder(tmp_path):
    from bag_procs import start_recorder, stop
    (tmp_path / "bag").mkdir()
    (tmp_path / "bag" / "x").write_text("precious")
    p = start_recorder(tmp_path / "bag")
    p.wait(timeout=20)
    out = stop(p)
    assert p.returncode == 2 and "not empty" in out, out
    assert (tmp_path / "bag" / "x").read_text() == "precious"


def test_recorder_attaches_its_params_files(tmp_path):
    """The launcher's per-run override file (passed as --params-file) lands in the bag."""
    import signal
    import subprocess
    from bag_procs import PY, stop, wait_for
    f = tmp_path / "params_run.yaml"
    f.write_text("recorder:\n  ros__parameters:\n    run_info: scenario=goto seed=4\n"
                 "plant_sim:\n  ros__parameters:\n    scenario_balance_point: false\n"
                 "    balance_point_deg: 0.7\n")
    p = subprocess.Popen([PY, "-m", "twip_bringup.nodes.recorder", "--ros-args", "-p",
                          f"output_dir:={tmp_path / 'bag'}", "--params-file", str(f)],
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                         start_new_session=True)
    wait_for(lambda: (tmp_path / "bag" / "metadata.yaml").exists(), what="bag started")
    out = stop(p, signal.SIGINT)
    assert p.returncode == 0, out
    from twip_bringup.bag.reader import BagReader
    from twip_bringup.cmd_analyze import _balance_point
    r = BagReader(tmp_path / "bag")
    assert r.attachments["params/params_run.yaml"].data == f.read_bytes()
    assert r.metadata["twip_run"]["run_info"] == "scenario=goto seed=4"
    # the analyzer finds plant_sim's balance point in it
    assert _balance_point(r, None) == (0.7, "params/params_run.yaml")


def test_a_publisher_still_running_does_not_hold_up_the_drain(tmp_path):
    """After SIGINT the recorder drains the backlog, messages published before the signal; a
    publisher that goes on (a user's `twip teleop` at 20 Hz) used to keep the drain going for its
    whole 25 s cap. Every message published before the signal is in the bag."""
    import signal
    import threading
    import time

    import rclpy
    from bag_procs import start_recorder, stop_pumped, wait_for
    from twip_bringup.nodes.recorder import DRAIN_S
    from twip_msgs_py import convert as cv
    from twip_msgs_py.qos import qos_profile
    t = contract.topic("hands_left")
    rec = start_recorder(tmp_path / "bag", debug=True)
    lines: list = []
    pump = threading.Thread(target=lambda: lines.extend(iter(rec.stdout.readline, "")),
                            daemon=True)
    pump.start()
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    published, signalled, done = [], threading.Event(), threading.Event()
    try:
        node = rclpy.create_node("drain_talker", context=ctx)
        pub = node.create_publisher(t.msg_class(), t.name, qos_profile(t))
        wait_for(lambda: any(f"matched {t.name}" in ln for ln in list(lines)), timeout=30,
                 what="the recorder matching the talker")

        def talk():  # 50 Hz until the recorder has exited, whatever the signal
            while not done.is_set():
                stamp = time.time_ns()
                pub.publish(cv.force_to_msg("hands_left", stamp, 5.0))
                published.append((stamp, signalled.is_set()))
                time.sleep(0.02)

        th = threading.Thread(target=talk, daemon=True)
        th.start()
        time.sleep(1.0)
        signalled.set()
        t0 = time.monotonic()
        rec.send_signal(signal.SIGINT)
        rec.wait(timeout=DRAIN_S + 10)
        took = time.monotonic() - t0
        done.set()
        th.join(timeout=5)
    finally:
        stop_pumped(rec, pump)
        rclpy.shutdown(context=ctx)
    assert rec.returncode == 0, "".join(lines)
    assert took < DRAIN_S / 2, (took, "".join(lines[-5:]))
    before = [s for s, after in published if not after]
    got = _rosbags_decode(tmp_path / "bag")[0][t.name]
    stamps = {m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in got}
    assert len(before) >= 40 and set(before) <= stamps, (len(before), len(stamps))
