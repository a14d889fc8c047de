"""Pieces of the graph that need no running graph: stamp joins, parameter schemas, the launch
file's tables, and a node refusing a bad parameter (a real process, exits 2 with the reason)."""
import ast
import importlib.util
import pathlib
import subprocess
import sys

import pytest

from twip_bringup import launcher as L
from twip_msgs_py.join import StampJoin
from twip_msgs_py.node_tools import ParamSpec

ROOT = pathlib.Path(__file__).resolve().parents[1]
LAUNCH_FILE = ROOT / "twip_bringup" / "launch" / "twip.launch.py"


def test_stamp_join_names_the_overdue_sample_and_completes_it():
    j = StampJoin(("a", "b"))
    j.add("b", 1, "b1")  # no clock: not an input that starts the timeout
    j.add("a", 2, "a2", now=10.0)
    j.touch(3, 10.5)  # a sign of sample 3 that is not one of its inputs
    assert j.overdue(10.2, 0.3) is None and j.overdue(10.3, 0.3) == 2
    assert j.complete(2, None) == {"a": "a2", "b": None} and j.forced == 1
    assert j.dropped == 1 and j.overdue(10.7, 0.3) is None and j.overdue(10.8, 0.3) == 3
    assert j.add("b", 3, "b3") is None and j.add("a", 3, "a3") == {"a": "a3", "b": "b3"}
    assert j.overdue(99.0, 0.3) is None  # fired samples have no clock
    j.touch(3, 11.0)
    assert j.pending == 0  # a sign of a sample that already fired is ignored


def test_stamp_join_skip_absent_does_not_wait_again_for_an_input_that_stopped():
    """skip_absent: once two samples in a row were forced without b, the next ones fire without
    waiting for b (None, counted in forced) until a message of b arrives again; after one
    forced sample (a single lost message) the next still waits; without skip_absent, always."""
    for skip in (False, True):
        j = StampJoin(("a", "b"), skip_absent=skip)
        j.add("a", 1, "a1", now=10.0)
        assert j.complete(1, None) == {"a": "a1", "b": None}
        assert j.add("a", 2, "a2", now=10.1) is None  # one miss: still waits for b
        assert j.complete(2, None) == {"a": "a2", "b": None}
        got = j.add("a", 3, "a3", now=10.2)
        if not skip:
            assert got is None and j.pending == 1 and j.absent == set()
            continue
        assert got == {"a": "a3", "b": None} and j.forced == 3 and j.absent == {"b"}
        assert j.add("b", 3, "b3") is None and j.late == 1  # b is back, after its sample
        assert j.absent == set()
        assert j.add("a", 4, "a4") is None  # waits for b again
        assert j.add("b", 4, "b4") == {"a": "a4", "b": "b4"}
        j.add("a", 5, "a5", now=11.0)
        j.complete(5, None)
        j.add("b", 6, "b6")  # back after one miss: the count starts again
        j.add("a", 6, "a6")
        j.add("a", 7, "a7", now=11.1)
        j.complete(7, None)
        assert j.absent == set()
        # every input absent: a sign of the sample (touch) fires it
        j.absent.update(("a", "b"))
        assert j.touch(9, 11.3) == {"a": None, "b": None}
    # a sample waiting (all but b in) when b becomes absent fires at once (take_ready), not
    # dropped by the next one; saw() takes an input back that came for a decided sample
    j = StampJoin(("a", "b"), skip_absent=True)
    j.add("a", 1, "a1", now=1.0)
    j.complete(1, None)
    j.add("a", 2, "a2", now=1.01)
    j.add("a", 3, "a3", now=1.02)
    assert j.complete(2, None) == {"a": "a2", "b": None} and j.absent == {"b"}
    assert j.take_ready() == [(3, {"a": "a3", "b": None})] and j.dropped == 0
    assert j.take_ready() == []
    j.saw("b")
    assert j.absent == set() and j.add("a", 4, "a4") is None
    # force: complete and take_ready in one call, the forced sample first; nothing for a
    # sample that fired already
    j = StampJoin(("a", "b"), skip_absent=True)
    j.add("a", 1, "a1", now=1.0)
    assert j.force(1) == [(1, {"a": "a1", "b": None})]
    j.add("a", 2, "a2", now=1.01)
    j.add("a", 3, "a3", now=1.02)
    assert j.force(2) == [(2, {"a": "a2", "b": None}), (3, {"a": "a3", "b": None})]
    assert j.force(3) == [] and j.forced == 3
    # may_skip: a sample it refuses waits for its timeout, and the samples after it wait for
    # it (decided in order, never dropped by a newer one that could skip)
    no = {2}
    j = StampJoin(("a", "b"), skip_absent=True, may_skip=lambda k, s: s not in no)
    j.add("a", 0, "a0", now=0.0)
    j.force(0)
    j.add("a", 1, "a1", now=0.01)
    j.force(1)
    assert j.absent == {"b"}
    assert j.add("a", 2, "a2", now=0.02) is None  # refused: waits
    assert j.add("a", 3, "a3", now=0.03) is None  # an older one waits: so does this one
    assert j.force(2) == [(2, {"a": "a2", "b": None}), (3, {"a": "a3", "b": None})]
    assert j.add("a", 4, "a4", now=0.04) == {"a": "a4", "b": None} and j.dropped == 0


def test_stamp_join_timeout_restarts_after_a_stall_of_the_stage():
    j = StampJoin(("a", "b"))
    j.add("a", 1, "a1", now=10.0)
    assert j.overdue(10.5, 0.3) == 1
    # the stage itself did not run from 10.1 to 10.45: its clock starts again at 10.45
    assert j.overdue(10.5, 0.3, since=10.45) is None
    assert j.overdue(10.75, 0.3, since=10.45) == 1


def test_stamp_join_pairs_by_stamp_not_arrival_order():
    j = StampJoin(("a", "b"))
    assert j.add("a", 2, "a2") is None
    assert j.add("b", 1, "b1") is None  # a different sample: no pairing across stamps
    assert j.add("b", 2, "b2") == {"a": "a2", "b": "b2"}
    assert j.dropped == 1  # sample 1 can no longer complete
    assert j.add("a", 1, "a1") is None and j.late == 1  # older than what fired: refused
    assert j.add("a", 3, "x") is None and j.add("a", 3, "y") is None and j.duplicates == 1
    assert j.add("b", 3, "b3") == {"a": "y", "b": "b3"}
    j.add("a", 4, 0)
    j.discard_before(5)
    assert j.pending == 0 and j.dropped == 2
    with pytest.raises(KeyError, match="unknown input 'c'"):
        j.add("c", 5, 0)
    with pytest.raises(ValueError):
        StampJoin(("a", "a"))


def test_param_spec_checks_type_range_and_choices():
    s = ParamSpec("deadline", 0.02, "s", lo=1e-4, hi=10.0)
    assert s.check(0.5) is None and s.check(1) is None
    assert s.check(0.0) == "0.0 is outside [0.0001, 10]"
    assert s.check(11.0) == "11.0 is outside [0.0001, 10]"
    from twip_msgs_py.units import POSITIVE
    assert ParamSpec("x", 1.0, "", lo=POSITIVE).check(0.0) == "0.0 is outside (0, inf)"
    from twip_msgs_py.units import below  # an open upper bound reads as one: (0, 90)
    assert ParamSpec("x", 1.0, "", lo=POSITIVE, hi=below(90.0)).check(90.0) == \
        "90.0 is outside (0, 90)"
    assert "not finite" in s.check(float("nan"))
    assert "expected float, got str" in s.check("x")
    c = ParamSpec("mode", "lockstep", "", choices=("lockstep", "realtime"))
    assert "not one of" in c.check("fast")
    d = s.descriptor()
    assert d.floating_point_range[0].from_value == 1e-4 and d.read_only
    i = ParamSpec("seed", 0, "", lo=0, hi=10)
    assert i.descriptor().integer_range[0].to_value == 10 and "bool" in i.check(True)


def _load_launch_file():
    spec = importlib.util.spec_from_file_location("twip_launch_file", LAUNCH_FILE)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_launch_file_starts_the_same_graph_and_imports_without_ros_launch():
    tree = ast.parse(LAUNCH_FILE.read_text())
    top_imports = [n for n in tree.body if isinstance(n, (ast.Import, ast.ImportFrom))]
    assert all(isinstance(n, ast.Import) and [a.name for a in n.names] == ["os"]
               for n in top_imports), "launch/launch_ros must be imported lazily"
    mod = _load_launch_file()
    assert [(p, e, n, st) for p, e, n, st in mod.NODES] == \
        [(s.package, s.executable, s.name, s.sim_time) for s in L.GRAPH]
    assert mod.RECORDER[:3] == (L.RECORDER.package, L.RECORDER.executable, L.RECORDER.name)
    assert tuple(mod.CONFIG_FILES) == L.CONFIG_FILES
    assert callable(mod.generate_launch_description)
    for sc in L.SCENARIOS:
        for mode in ("lockstep", "realtime"):
            a = mod.scenario_parameters(sc, mode, 3, 0.0)
            b = L.scenario_overrides(sc, mode, 3)
            b["plant_sim"].pop("record_path")
            assert a == b, (sc, mode)
    # mode '' = twip launch's default: realtime for a person at the keyboard, else lockstep
    assert mod.ARGUMENTS["mode"][0] == ""
    assert mod.launch_arguments({"scenario": "interactive"})["mode"] == "realtime"
    assert mod.launch_arguments({})["mode"] == "lockstep"  # walk_assist
    assert mod.launch_arguments({"scenario": "interactive", "mode": "lockstep"})["mode"] == \
        "lockstep"


def test_config_nodes_yaml_declares_only_parameters_the_nodes_know():
    import yaml
    doc = yaml.safe_load((ROOT / "config" / "nodes.yaml").read_text())
    from twip_sim.nodes.plant_sim import SPECS
    plant_keys = {s.name for s in SPECS}
    assert set(doc["plant_sim"]["ros__parameters"]) <= plant_keys
    from twip_control.nodes import cascade
    assert set(doc["cascade"]["ros__parameters"]) <= {s.name for s in cascade.SPECS}
    assert set(doc) == {"/**", "imu_driver", "encoder_driver", "force_driver", "plant_sim",
                        "cascade"}
    from twip_msgs_py.node_tools import COMMON_PARAMS
    assert set(doc["/**"]["ros__parameters"]) == {s.name for s in COMMON_PARAMS}


@pytest.mark.parametrize("override,needle", [
    ("motor_voltage_limit_v:=-1.0", "motor_voltage_limit_v"),
    ("deadline:=0.0", "parameter 'deadline': 0.0 is outside [0.0001, 10]"),
    ("motor_voltage_limit_v:=fast", "motor_voltage_limit_v"),
    ("auto_arm:=true", "auto_arm=true (voltage before the supervisor engages) is for simulation"),
])
def test_a_node_refuses_an_invalid_parameter_with_the_reason(override, needle):
    p = subprocess.run([sys.executable, "-m", "twip_control.nodes.mixer", "--ros-args",
                        "-p", override], capture_output=True, text=True, timeout=60)
    assert p.returncode == 2, p.stdout + p.stderr
    assert "config error" in p.stderr and needle in p.stderr, p.stderr


def test_row_record_streams_a_long_run_through_a_fixed_ring(tmp_path):
    """plant_sim's record: memory is one ring; rows leave it in order; late values land while
    their row is in the ring, later ones are refused; the file holds the whole run."""
    import numpy as np
    from twip_sim.nodes.row_record import RowRecord
    r = RowRecord(("t", "late"), tmp_path / "rows", ring=8, lag=3)
    refused = 0
    for i in range(50):
        r.begin(i)
        assert r.set(i, "t", float(i))
        if i >= 2:
            assert r.set_many(i - 2, {"late": -(i - 2.0)})  # two samples late: in the ring
        refused += not r.set(i - 9, "late", 1.0)  # beyond the ring: refused
    assert refused == 50 and r._buf.shape == (8, 2)
    # get: NaN until set (plant_sim counts a cascade state once, not a repeat), None off the ring
    assert np.isnan(r.get(49, "late")) and r.get(49, "t") == 49.0 and r.get(40, "t") is None
    with pytest.raises(ValueError, match="out of order"):
        r.begin(7)
    rows = r.finish()
    assert rows.shape == (50, 2)
    assert np.array_equal(rows[:, 0], np.arange(50.0))
    assert np.array_equal(rows[:48, 1], -np.arange(48.0)) and np.isnan(rows[48:, 1]).all()
    r.discard()
    assert not (tmp_path / "rows").exists()
    with pytest.raises(ValueError, match="lag"):
        RowRecord(("a",), None, ring=4, lag=4)


def test_bag_writer_keeps_chunk_indexes_packed_and_the_file_unchanged(tmp_path):
    """The packed chunk indexes write the same summary bytes mcap's own objects would."""
    import mcap.writer
    from twip_bringup.bag.writer import BagWriter, _PackedRecord
    from twip_msgs_py import contract
    t = contract.topic("clock")

    def write(bag, pack):
        w = BagWriter(bag)
        w.add_topic(t.name, t.msg_type, [])
        if not pack:
            w._chunk_indexes = None
        for k in range(30):
            w.write(t.name, b"\x00\x01\x00\x00" + bytes(8), 10**9 + k, 10**9 + k, k)
            if k % 3 == 2:
                w.sync()
        idx = w._w._Writer__chunk_indices
        assert isinstance(w._w, mcap.writer.Writer) and len(idx) == 10
        assert all(isinstance(i, _PackedRecord) for i in idx) == pack
        w.close()
        return (bag / f"{bag.name}_0.mcap").read_bytes()

    a, b = write(tmp_path / "a" / "x", True), write(tmp_path / "b" / "x", False)
    assert a == b


def test_design_cache_is_keyed_by_the_design_and_bit_identical(tmp_path, monkeypatch):
    """A cached controller equals the fresh design exactly; another design is another entry."""
    import numpy as np
    from twip_control.design import delivered
    from twip_control.design.config import read_design_tree
    from twip_control.nodes import design_cache as DC
    monkeypatch.setenv("TWIP_CACHE_DIR", str(tmp_path))
    tree = read_design_tree()
    fresh = delivered.steering_controller(tree)
    first, again = DC.controller("steering", tree), DC.controller("steering", tree)
    assert len(list((tmp_path / "design").glob("steering_*.npz"))) == 1
    for c in (first, again):
        assert all(np.array_equal(getattr(c, m), getattr(fresh, m)) for m in "ABCD")
        assert c.dt == fresh.dt
    other = dict(tree, steering=dict(tree["steering"],
                                     weight_gain=tree["steering"]["weight_gain"] * 1.1))
    assert DC.design_key("steering", other) != DC.design_key("steering", tree)
    assert DC.design_key("balance", tree) != DC.design_key("steering", tree)
    with pytest.raises(ValueError, match="'nope'"):
        DC.design_key("nope", tree)


def test_scheduling_env_is_validated_and_applied_in_the_child():
    """TWIP_NICE: bad values are refused naming the variable; a valid nice
    value reaches the child process (and the threads it starts) before exec."""
    assert L.scheduling({}) is None and L.scheduling({"TWIP_NICE": " "}) is None
    for env, needle in (({"TWIP_NICE": "x"}, "TWIP_NICE=.x."),
                        ({"TWIP_NICE": "-21"}, "TWIP_NICE=-21"),
                        ({"TWIP_NICE": "20"}, "TWIP_NICE=20")):
        with pytest.raises(ValueError, match=needle):
            L.scheduling(env)
    import os
    want = min(19, os.nice(0) + 3)  # lowering the priority is always allowed
    out = subprocess.run([sys.executable, "-c", "import os; print(os.nice(0))"],
                         preexec_fn=L.scheduling({"TWIP_NICE": str(want)}),
                         capture_output=True, text=True, timeout=20)
    assert int(out.stdout) == want


def test_launcher_scenarios_come_from_the_simulator_registry():
    """launcher.SCENARIOS is twip_sim's registry plus interactive (was a hand-typed list that
    lacked balance, velocity and push); `twip launch --scenario` offers exactly these."""
    from twip_sim import scenarios
    from twip_sim.nodes.plant_sim import INTERACTIVE, scenario_names
    assert L.SCENARIOS == scenario_names()
    assert set(L.SCENARIOS) == set(scenarios.SCENARIOS) | {INTERACTIVE} == \
        set(L.scenario_names())
    from twip_bringup.cli import build_parser
    sub = next(a for a in build_parser()._actions if a.dest == "command")
    launch = sub.choices["launch"]
    opt = next(a for a in launch._actions if a.dest == "scenario")
    assert tuple(opt.choices) == L.SCENARIOS
    for sc in L.SCENARIOS:  # each one sets up: plant_sim knows it
        assert L.scenario_overrides(sc, "lockstep", 0)["plant_sim"]["scenario"] == sc


def test_the_run_summary_counts_commands_beyond_the_certified_varying_delay():
    import numpy as np

    from twip_bringup.cmd_launch import summary_lines
    # five fresh commands (two beyond 15 ms) and one held one (a missed deadline: not counted)
    rec = {"applied_delay_s": np.array([0.003, 0.007, 0.012, 0.016, 0.024, 0.003]),
           "cmd_fresh": np.array([1.0, 1.0, 1.0, 1.0, 1.0, 0.0])}
    d = L.applied_delay_summary(rec, 0.015)
    assert (d["n"], d["beyond_certified"], d["max_ms"]) == (5, 2, 24.0)
    assert d["p50_ms"] == 12.0 and d["certified_max_ms"] == 15.0
    assert L.applied_delay_summary({}, 0.015) is None
    info = {"scenario": "x", "mode": "realtime", "seed": 0, "samples": 6, "dt": 0.025,
            "wall_s": 0.15, "missed_deadlines": 1}
    m = {"psi": dict.fromkeys(("rise_time_s", "settling_time_s", "overshoot_deg", "mae_deg",
                               "rmse_deg")),
         "position": dict.fromkeys(("overshoot_mm", "mae_mm", "rmse_mm"))}
    text = "\n".join(summary_lines(m, info, d))
    assert "2 of 5 beyond the 15 ms certified for a varying delay" in text


def test_the_run_summary_says_when_p_measures_travel_not_a_hold_error():
    """A walk's P "overshoot" is the distance walked (the demo printed 5623 mm): the summary
    says so under the table for a scenario that moves the robot, and not for one that holds
    position (Table 2's own) or a bag of an unknown scenario."""
    from twip_bringup.cmd_launch import summary_lines
    from twip_sim.scenarios import POSITION_NOTE
    m = {"psi": dict.fromkeys(("rise_time_s", "settling_time_s", "overshoot_deg", "mae_deg",
                               "rmse_deg")),
         "position": {"overshoot_mm": 5623.0, "mae_mm": 5590.0, "rmse_mm": 5590.0}}

    def text(scenario):
        info = {"scenario": scenario, "mode": "lockstep", "seed": 0, "samples": 6,
                "dt": 0.025, "wall_s": 0.15, "missed_deadlines": 0}
        return "\n".join(summary_lines(m, info))
    for moving in ("walk_assist", "goto", "velocity", "balance", "interactive"):
        out = text(moving)
        assert POSITION_NOTE in out, moving
        assert out.index("| position P") < out.index(POSITION_NOTE)  # right under the table
    for holding in ("position_hold", "push", "not_a_scenario"):
        assert POSITION_NOTE not in text(holding), holding


def _node_with_config(tmp_path, module, edit):
    """Run node ``module`` on a copy of config/ changed by ``edit(control_yaml_text)``."""
    import os
    import shutil
    cfg = tmp_path / "config"
    shutil.copytree(ROOT / "config", cfg)
    path = cfg / "control.yaml"
    path.write_text(edit(path.read_text()))
    env = {**os.environ, "TWIP_CONFIG_DIR": str(cfg)}
    return subprocess.run([sys.executable, "-m", module], capture_output=True, text=True,
                          timeout=60, env=env)


@pytest.mark.parametrize("module,edit,needle", [
    ("twip_control.nodes.handrail_intent",
     lambda t: "\n".join(ln for ln in t.splitlines() if "force_timeout_s:" not in ln),
     "missing key(s) ['force_timeout_s']"),
    ("twip_control.nodes.cascade", lambda t: t.replace("mode: walk", "mode: [walk,", 1),
     "not valid YAML"),
])
def test_a_node_with_a_broken_config_file_exits_2_naming_it(tmp_path, module, edit, needle):
    p = _node_with_config(tmp_path, module, edit)
    assert p.returncode == 2, p.stdout + p.stderr
    assert "config error" in p.stderr and needle in p.stderr and "Traceback" not in p.stderr, \
        p.stderr
