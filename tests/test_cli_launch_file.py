"""The launch file (ros2 launch twip_bringup twip.launch.py) checks its arguments by `twip
launch`'s rules (twip_bringup.cli_types) before any node starts: a bad value raises one
LaunchArgumentError naming the argument and the value (the reviewer's seed:=abc raised a raw
ValueError; seed:=-5, duration_s:=-3 / nan, mode:=fast reached plant_sim, which refused them
after 8 other nodes had started; scenario:=nope listed the scenarios without interactive).
`launch` is not installed here: the file's own functions are called, as test_graph_tools does."""
import importlib.util
import pathlib
import types

import pytest

from twip_bringup import launcher as L

LAUNCH_FILE = pathlib.Path(__file__).resolve().parents[1] / "twip_bringup" / "launch" / \
    "twip.launch.py"


@pytest.fixture(scope="module")
def mod():
    spec = importlib.util.spec_from_file_location("twip_launch_file_args", LAUNCH_FILE)
    m = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(m)
    return m


@pytest.mark.parametrize("arg,value,why", [
    ("seed", "abc", "'abc' is not an integer"),
    ("seed", "-5", "-5 is out of range: must be >= 0 and <= 2147483647"),
    ("seed", "1.5", "'1.5' is not an integer"),
    ("duration_s", "-3", "-3 is out of range"),
    ("duration_s", "nan", "'nan' is not a finite number"),
    ("duration_s", "0.01", "0.01 is too short: a run needs at least 2 samples"),
    ("mode", "fast", "one of lockstep, realtime"),
    ("scenario", "nope", "unknown scenario; one of " + ", ".join(L.SCENARIOS)),
])
def test_a_bad_argument_is_refused_naming_it_before_any_node(mod, arg, value, why):
    with pytest.raises(mod.LaunchArgumentError) as e:
        mod.launch_arguments({arg: value})
    assert str(e.value).startswith(f"twip.launch.py: {arg}:={value}: "), str(e.value)
    assert why in str(e.value), str(e.value)
    assert "\n" not in str(e.value)
    # the node actions are built by _nodes, which checks first (here launch_ros is missing, so
    # anything past the check would raise ImportError instead)
    ctx = types.SimpleNamespace(launch_configurations={arg: value})
    with pytest.raises(mod.LaunchArgumentError):
        mod._nodes(ctx)


def test_good_arguments_come_back_typed(mod, tmp_path):
    a = mod.launch_arguments({"seed": "7", "duration_s": "2.5", "mode": "realtime",
                              "record_dir": str(tmp_path / "bag")})
    assert (a["seed"], a["duration_s"], a["mode"]) == (7, 2.5, "realtime")
    assert mod.launch_arguments({})["duration_s"] == 0.0  # the default: the scenario's length


def test_a_record_dir_the_recorder_would_refuse_is_refused_first(mod, tmp_path):
    (tmp_path / "bag").mkdir()
    (tmp_path / "bag" / "old.mcap").write_text("x")
    with pytest.raises(mod.LaunchArgumentError, match="record_dir:=.*not an empty folder"):
        mod.launch_arguments({"record_dir": str(tmp_path / "bag")})
    f = tmp_path / "file"
    f.write_text("")
    with pytest.raises(mod.LaunchArgumentError, match="is not a folder"):
        mod.launch_arguments({"record_dir": str(f / "bag")})
    assert (tmp_path / "bag" / "old.mcap").read_text() == "x"
