"""The TWIP node graph as a ROS 2 Python launch file (for a full ROS 2 Jazzy install).

    ros2 launch twip_bringup twip.launch.py scenario:=walk_assist mode:=lockstep seed:=0 \
        record_dir:=runs/demo

The same graph `twip launch` starts (twip_bringup.launcher.GRAPH): one process per node, every
node gets the parameter files of config/ (control, design, sim, nodes) and use_sim_time (except
plant_sim, which owns /clock), and the scenario's settings (plant_sim's scenario, mode and seed,
cascade's ``loops``, handrail_intent's ``intent.mode``, the mixer's ``auto_arm``; plant_sim
waits for every node, the safety supervisor included). The launch ends when plant_sim ends.
The arguments are checked by `twip launch`'s rules (``launch_arguments``) before any node starts:
a bad one ends the launch with one line naming it and its value.
The ``launch`` packages are imported inside ``generate_launch_description`` only, so this file can
be imported (and its tables checked) where they are not installed.
"""
import os

# (package, executable, node name, use_sim_time) -- keep equal to twip_bringup.launcher.GRAPH
NODES = (
    ("twip_sim", "plant_sim", "plant_sim", False),
    ("twip_drivers", "imu_driver", "imu_driver", True),
    ("twip_drivers", "encoder_driver", "encoder_driver", True),
    ("twip_drivers", "force_driver", "force_driver", True),
    ("twip_control", "handrail_intent", "handrail_intent", True),
    ("twip_control", "cascade", "cascade", True),
    ("twip_control", "steering", "steering", True),
    ("twip_control", "mixer", "mixer", True),
    ("twip_control", "safety_supervisor", "safety_supervisor", True),
)
RECORDER = ("twip_bringup", "recorder", "recorder", False)
CONFIG_FILES = ("control.yaml", "design.yaml", "sim.yaml", "nodes.yaml")
ARGUMENTS = {
    "scenario": ("walk_assist", "a twip_sim scenario (`twip sim --help`) or interactive"),
    "mode": ("", "lockstep | realtime ('' = realtime for interactive, else lockstep)"),
    "seed": ("0", "sensor-noise seed, 0..2147483647"),
    "duration_s": ("0.0", "run length in simulated s: 0 (the scenario's) or at least one "
                          "control period (0.025 s at 40 Hz)"),
    "record_dir": ("", "bag folder for the MCAP recorder ('' = no recording; it is the bag "
                       "itself, where `twip launch --record DIR` writes DIR/bag)"),
}


def scenario_parameters(scenario, mode, seed, duration_s, record_dir=""):
    """{node name: {parameter: value}} the scenario sets: `twip launch`'s own
    (twip_bringup.launcher.scenario_overrides), so the two cannot drift apart."""
    from twip_bringup.launcher import scenario_overrides
    over = scenario_overrides(scenario, mode, int(seed), "", float(duration_s),
                              recorder_node=RECORDER[2] if record_dir else "")
    over["plant_sim"].pop("record_path")  # the per-sample record is `twip launch`'s
    return over


class LaunchArgumentError(ValueError):
    """A launch argument refused before any node starts; the text names it and its value."""


def _check(name: str, text: str, conv):
    import argparse
    try:
        return conv(text)
    except (argparse.ArgumentTypeError, ValueError) as e:
        raise LaunchArgumentError(f"twip.launch.py: {name}:={text}: {e}") from None


def launch_arguments(given) -> dict:
    """The launch arguments with their defaults, checked by `twip launch`'s rules
    (twip_bringup.cli_types: seed 0..2**31-1, duration 0 or at least one control period, a
    known scenario and mode, a bag folder that can be created) so that a bad value is refused
    (LaunchArgumentError) before any node starts; seed an int, duration_s a float. Mode ''
    becomes twip launch's default for the scenario (realtime for interactive, else lockstep)."""
    import pathlib

    from twip_bringup import cli_types as T
    from twip_bringup.launcher import SCENARIOS, default_mode
    arg = {k: str(given.get(k, v[0])) for k, v in ARGUMENTS.items()}
    if arg["scenario"] not in SCENARIOS:
        raise LaunchArgumentError(f"twip.launch.py: scenario:={arg['scenario']}: unknown "
                                  f"scenario; one of {', '.join(SCENARIOS)}")
    if arg["mode"] not in ("", "lockstep", "realtime"):
        raise LaunchArgumentError(f"twip.launch.py: mode:={arg['mode']}: one of lockstep, "
                                  "realtime ('' = the scenario's default)")
    arg["mode"] = arg["mode"] or default_mode(arg["scenario"])
    arg["seed"] = _check("seed", arg["seed"], T.seed)
    arg["duration_s"] = _check("duration_s", arg["duration_s"], T.run_duration)
    if arg["record_dir"]:
        d = pathlib.Path(_check("record_dir", arg["record_dir"], T.output_dir))
        if d.exists() and (not d.is_dir() or any(d.iterdir())):
            # the recorder would refuse it (BagWriter) after the other nodes started
            raise LaunchArgumentError(
                f"twip.launch.py: record_dir:={arg['record_dir']}: exists and is not an empty "
                "folder; the bag needs a new or empty one")
    return arg


def _config_files():
    from twip_msgs_py.paths import config_dir
    d = config_dir()
    return [os.path.join(str(d), f) for f in CONFIG_FILES if os.path.isfile(os.path.join(d, f))]


def _nodes(context):
    arg = launch_arguments(context.launch_configurations)  # first: refused before any node

    from launch.actions import EmitEvent, RegisterEventHandler
    from launch.event_handlers import OnProcessExit
    from launch.events import Shutdown
    from launch_ros.actions import Node

    over = scenario_parameters(arg["scenario"], arg["mode"], arg["seed"], arg["duration_s"],
                               arg["record_dir"])
    files = _config_files()
    actions = []
    if arg["record_dir"]:
        pkg, exe, name, _ = RECORDER
        actions.append(Node(package=pkg, executable=exe, name=name, output="screen",
                            parameters=[{"output_dir": arg["record_dir"],
                                         "run_info": f"scenario={arg['scenario']} "
                                                     f"mode={arg['mode']} seed={arg['seed']}"}]))
    plant = None
    for pkg, exe, name, sim_time in NODES:
        node = Node(package=pkg, executable=exe, name=name, output="screen",
                    parameters=files + [{"use_sim_time": sim_time, **over.get(name, {})}])
        if name == "plant_sim":
            plant = node
        actions.append(node)
    actions.append(RegisterEventHandler(OnProcessExit(
        target_action=plant, on_exit=[EmitEvent(event=Shutdown(reason="scenario finished"))])))
    return actions


def generate_launch_description():
    from launch import LaunchDescription
    from launch.actions import DeclareLaunchArgument, OpaqueFunction, SetEnvironmentVariable

    ld = LaunchDescription()
    if "ROS_AUTOMATIC_DISCOVERY_RANGE" not in os.environ:  # stay on this machine by default
        ld.add_action(SetEnvironmentVariable("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST"))
    for k, (default, doc) in ARGUMENTS.items():
        ld.add_action(DeclareLaunchArgument(k, default_value=default, description=doc))
    ld.add_action(OpaqueFunction(function=_nodes))
    return ld
