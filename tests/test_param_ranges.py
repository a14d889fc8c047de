"""Every number a node declares has a range (twip_msgs_py.units: by name, else by unit suffix)
that is not wider than what its cores accept, and a description that says more than its name.

In process: each node of the graph (and the bridges, the emulator, the recorder) is built on a
private rclpy context and its descriptors are read back (what `ros2 param describe` shows)."""
import importlib
import inspect
import subprocess
import sys

import pytest

from twip_msgs_py.units import NAME_RANGES, POSITIVE, below, out_of_range, range_for

MODULES = ["twip_sim.nodes.plant_sim", "twip_drivers.nodes.imu_driver",
           "twip_drivers.nodes.encoder_driver", "twip_drivers.nodes.force_driver",
           "twip_control.nodes.handrail_intent", "twip_control.nodes.cascade",
           "twip_control.nodes.steering", "twip_control.nodes.mixer",
           "twip_control.nodes.supervisor", "twip_bringup.nodes.recorder",
           "twip_drivers.nodes.device_emulator", "twip_drivers.nodes.imu_bridge",
           "twip_drivers.nodes.mcu_bridge"]
# the emulator refuses to start on the contract's device topics (it would talk to its bridges)
REMAP = ["--ros-args"] + [a for t in ("imu", "encoders", "handrail", "motor_cmd")
                          for a in ("-r", f"/device/{t}:=/emu/device/{t}")]
# descriptions still only the name: keys whose config lines belong to other sections of
# config/control.yaml (cascade, steering, handrail_intent); a shrinking list
NO_COMMENT_YET: set = set()  # every config line has its comment (2026-12-22)


@pytest.fixture(scope="module")
def declared(tmp_path_factory):
    """{node: {name: ParameterDescriptor}} of every node class, built in this process (in a
    scratch folder: the recorder without output_dir opens its bag in the working folder)."""
    import os

    import rclpy
    from twip_msgs_py.node_tools import ShellNode
    ctx = rclpy.Context()
    rclpy.init(args=["test"] + REMAP, context=ctx)
    out = {}
    cwd = os.getcwd()
    os.chdir(tmp_path_factory.mktemp("nodes_cwd"))
    try:
        for m in MODULES:
            mod = importlib.import_module(m)
            for _, cls in inspect.getmembers(mod, inspect.isclass):
                if issubclass(cls, ShellNode) and cls.__module__ == m:
                    node = cls(context=ctx) if "context" in inspect.signature(cls).parameters \
                        else _build(cls, ctx)
                    try:
                        names = [n for n in node._parameters if n != "use_sim_time"]
                        out[node.get_name()] = dict(zip(names, node.describe_parameters(names)))
                    finally:
                        node.destroy_node()
    finally:
        os.chdir(cwd)
        rclpy.shutdown(context=ctx)
    return out


def _build(cls, ctx):
    """A node class whose __init__ takes no context: its rclpy.node.Node gets ours."""
    import rclpy.node
    orig = rclpy.node.Node.__init__

    def init(self, *a, **kw):
        kw.setdefault("context", ctx)
        orig(self, *a, **kw)
    rclpy.node.Node.__init__ = init
    try:
        return cls()
    finally:
        rclpy.node.Node.__init__ = orig


def test_every_node_was_built(declared):
    assert {"plant_sim", "imu_driver", "encoder_driver", "force_driver", "handrail_intent",
            "cascade", "steering", "mixer", "safety_supervisor", "recorder", "device_emulator",
            "imu_bridge", "mcu_bridge"} <= set(declared)
    assert sum(len(v) for v in declared.values()) > 300


def test_every_number_has_a_range(declared):
    from rcl_interfaces.msg import ParameterType
    missing = [(node, name) for node, ps in declared.items() for name, d in ps.items()
               if d.type in (ParameterType.PARAMETER_DOUBLE, ParameterType.PARAMETER_INTEGER)
               and not d.floating_point_range and not d.integer_range]
    assert missing == []


def test_every_description_says_more_than_the_name(declared):
    # declare_tree's fallback text: "<label> <name>"
    labels = {"", "plant_sim", "device", "design", "safety", "cascade", "steering", "mixer",
              "handrail_intent"}
    bare = {(node, name) for node, ps in declared.items() for name, d in ps.items()
            if d.description.strip() in {f"{x} {name}".strip() for x in labels}}
    assert bare <= NO_COMMENT_YET, sorted(bare - NO_COMMENT_YET)


@pytest.mark.parametrize("node,name,lo,hi", [
    ("safety_supervisor", "safety.supervisor.fall_angle_deg", POSITIVE, 45.0),
    ("safety_supervisor", "safety.supervisor.engage_angle_deg", POSITIVE, 10.0),
    ("mixer", "motor_voltage_limit_v", POSITIVE, 24.0),  # convert.MAX_VOLTAGE
    ("plant_sim", "motor_voltage_limit_v", 0.0, 24.0),  # the plant's clamp may be 0 V
    ("plant_sim", "imu.angle_noise_deg", 0.0, 360.0),
    ("plant_sim", "hand_push_fraction", 0.0, 1.0),
    ("plant_sim", "balance_point_deg", -below(30.0), below(30.0)),  # signed, the fall angle
    ("cascade", "balance.aw_q", POSITIVE, None),
    ("steering", "max_heading_error_deg", POSITIVE, 180.0),
    ("cascade", "design.velocity.kp", POSITIVE, None),
    ("cascade", "design.velocity.ki", 0.0, None),
    ("safety_supervisor", "safety.walk_limits.v_max_forward", POSITIVE, 1.0),
    ("safety_supervisor", "safety.grip.off_threshold", 0.0, None),
    ("safety_supervisor", "safety.supervisor.standstill_samples", 1, None),
    ("encoder_driver", "devices.encoder.counts_per_rev", 2, None),
    ("imu_bridge", "serial.pitch_sign", -1, 1),
    # the table's (0, 60] s; a bridge's own lo 0 hid it (0 s was declared valid)
    ("imu_bridge", "serial.response_timeout_s", POSITIVE, 60.0),
    ("imu_bridge", "serial.read_budget_s", POSITIVE, 60.0),
    ("mcu_bridge", "serial.max_silence_s", POSITIVE, 60.0),
    ("imu_bridge", "serial.reopen_interval_s", 0.0, None),  # no table range: >= 0
])
def test_advertised_ranges_are_what_the_cores_accept(declared, node, name, lo, hi):
    d = declared[node][name]
    r = (d.floating_point_range or d.integer_range)[0]
    assert r.from_value == (lo if lo is not None else -sys.float_info.max)
    top = sys.float_info.max if d.floating_point_range else 2**63 - 1
    assert r.to_value == (hi if hi is not None else top)


def test_the_reviewer_s_values_are_outside_the_ranges():
    # advertised [-360, 360] before, refused by the supervisor
    for v in (-10.0, 300.0, 0.0):
        assert out_of_range("safety.supervisor.fall_angle_deg", v)
    assert out_of_range("safety.supervisor.fall_angle_deg", 45.0) is None
    assert out_of_range("mixer.motor_voltage_limit_v", 0.0)  # the mixer refuses 0 V
    assert out_of_range("plant_sim.motor_voltage_limit_v", 0.0) is None  # the plant does not
    assert out_of_range("plant_sim.imu.angle_noise_deg", -1.0)
    assert out_of_range("plant_sim.hand_push_fraction", 5.0) == (
        "plant_sim.hand_push_fraction=5.0 is outside the range [0.0, 1.0] of this key")
    assert out_of_range("cascade.outer_gate_deg", 90.0) == (
        "cascade.outer_gate_deg=90.0 is outside the range [0.0, 90.0) of this key")
    assert out_of_range("cascade.outer_gate_deg", 89.9) is None


def test_the_table_ranges_agree_with_the_cores():
    """The cores' own checks at the bounds: the range's ends (or just inside an open one) are
    accepted, just outside refused (one key of each core)."""
    from twip_control.safety.limits import WALK_LIMIT_CAPS
    from twip_control.safety.supervisor import MAX_ENGAGE_ANGLE_DEG, MAX_FALL_ANGLE_DEG
    from twip_sim.plant import MIN_INTEGRATION_RATE_HZ
    assert range_for("safety.supervisor.fall_angle_deg")[1] == MAX_FALL_ANGLE_DEG
    assert range_for("safety.supervisor.engage_angle_deg")[1] == MAX_ENGAGE_ANGLE_DEG
    for k, cap in WALK_LIMIT_CAPS.items():
        assert NAME_RANGES[f"safety.walk_limits.{k}"] == (POSITIVE, cap)
    assert range_for("plant_sim.integration_rate_hz")[0] == MIN_INTEGRATION_RATE_HZ
    from twip_control.design.config import SCHEMA
    for loop in ("balance", "steering"):
        for k, kind in SCHEMA[loop].items():
            lo = range_for(f"design.{loop}.{k}")[0]
            if kind == "float+":
                assert lo == POSITIVE, k
            elif kind == "float0":
                assert lo == 0.0, k


def test_plant_sim_refuses_a_hand_push_fraction_above_one_naming_it():
    proc = subprocess.run([sys.executable, "-m", "twip_sim.nodes.plant_sim", "--ros-args",
                           "-p", "hand_push_fraction:=5.0"], capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert "hand_push_fraction" in proc.stderr and "5.0" in proc.stderr, proc.stderr


def test_twip_sim_refuses_a_hand_push_fraction_above_one_naming_it():
    proc = subprocess.run([sys.executable, "-m", "twip_bringup.cli", "sim", "--scenario",
                           "balance", "--set",
                           "plant_sim.hand_push_fraction=5"], capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert "plant_sim.hand_push_fraction=5" in proc.stderr, proc.stderr
