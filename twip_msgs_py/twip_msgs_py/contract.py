"""The interface contract: every topic of the TWIP graph, in one table.

Why one table: a topic name, its message type, QoS, units and frame are a promise between two
processes. Spelling them in one place (and nowhere else) is what keeps the graph, the offline
simulator, the recorder, the analysis tools and the docs from drifting apart. ``docs/topics.md``
is generated from this table (``twip topics --markdown``).

Conventions:
- Units: REP 103 (SI, radians, seconds). Motor voltages travel in ``JointState.effort`` in volts
  (documented deviation: ROS has no stamped voltage message; effort is the actuation channel).
- Frames: REP 105 (``odom`` -> ``base_link``); sensors in their own links.
- Angles: pitch psi is the rotation about ``base_link`` +y (positive = leaning forward, REP 103
  right-handed, x forward, z up); yaw phi about +z (positive = counter-clockwise, turning left).
- Every message on the control path is stamped with the stamp of the *sample* it derives from,
  so staleness can be checked and lockstep nodes can pair messages of the same sample.
"""
from __future__ import annotations

import dataclasses
import importlib
from typing import Optional

SENSOR = "sensor_data"  # best effort, keep last, small depth: latest sample wins
COMMAND = "reliable"  # reliable, keep last: commands and lockstep traffic must not be lost
LATCHED = "latched"  # reliable + transient local: configuration-like, late joiners get it

# Frame ids (REP 105 / REP 103)
FRAME_ODOM = "odom"
# the emulated-hardware graph (twip_drivers.emulated_graph) remaps the plant's /device/* topics
# under this namespace, so that the real drivers sit between it and the controllers
EMULATION_NAMESPACE = "/emu"
FRAME_BASE = "base_link"
FRAME_IMU = "imu_link"
FRAME_HANDRAIL_LEFT = "handrail_left_link"
FRAME_HANDRAIL_RIGHT = "handrail_right_link"

# Joint names of the two wheels (sensor_msgs/JointState order is always left, right)
WHEEL_JOINTS = ("left_wheel_joint", "right_wheel_joint")


@dataclasses.dataclass(frozen=True)
class Topic:
    """One topic of the graph: the complete promise between publisher and subscribers."""

    key: str  # Python-side identifier used by code (``TOPICS[key]``)
    name: str  # ROS name
    msg_type: str  # "pkg/msg/Type"
    qos: str  # SENSOR | COMMAND | LATCHED
    frame_id: str  # expected header.frame_id ("" when the type has no header or frame is n/a)
    units: str  # what the fields mean, with SI units
    rate_hz: Optional[float]  # nominal rate; None when event-driven
    publisher: str  # node that publishes it
    description: str
    depth: int = 10

    def msg_class(self):
        """The rclpy message class (imported lazily: the contract itself needs no ROS import)."""
        pkg, _, typ = self.msg_type.split("/")
        return getattr(importlib.import_module(f"{pkg}.msg"), typ)


CONTROL_RATE_HZ = 40.0  # Section 2: the paper's Arduino Due ran every 0.025 s; a parameter.

_TOPICS = [
    Topic("clock", "/clock", "rosgraph_msgs/msg/Clock", SENSOR, "", "sim time, ns", None,
          "plant_sim", "Simulation clock; every node runs with use_sim_time.", depth=1),
    # --- device boundary: the simulated hardware as the drivers see it (backend: sim) -------
    Topic("device_imu", "/device/imu", "sensor_msgs/msg/Imu", SENSOR, FRAME_IMU,
          "BNO055 output after quantization: orientation quaternion, angular_velocity rad/s, "
          "linear_acceleration m/s^2", CONTROL_RATE_HZ, "plant_sim",
          "What the IMU hands the driver (noise, bias and quantization applied)."),
    Topic("device_encoders", "/device/encoders", "sensor_msgs/msg/JointState", SENSOR, FRAME_BASE,
          "position = absolute encoder counts (integers as float64)", CONTROL_RATE_HZ,
          "plant_sim", "Raw absolute wheel-encoder counts, left then right."),
    Topic("device_handrail", "/device/handrail", "sensor_msgs/msg/JointState", SENSOR, FRAME_BASE,
          "effort = FSR ADC counts (left, right)", CONTROL_RATE_HZ, "plant_sim",
          "Raw handrail force-sensor readings."),
    Topic("device_motor_cmd", "/device/motor_cmd", "sensor_msgs/msg/JointState", COMMAND,
          FRAME_BASE, "effort = terminal voltage V (left, right)", CONTROL_RATE_HZ, "mixer",
          "Motor voltages to the motor driver, stamped with the sample they answer."),
    # --- the user's hands in simulation ---------------------------------------------------
    Topic("hands_left", "/sim/hands/left", "geometry_msgs/msg/WrenchStamped", COMMAND,
          FRAME_HANDRAIL_LEFT, "force.x = push on the left grip, N (forward positive)", None,
          "teleop / ros2 topic pub", "Force the user applies to the left grip (simulation input; "
          "read by plant_sim in the interactive scenario only: scripted scenarios apply their "
          "forces inside plant_sim)."),
    Topic("hands_right", "/sim/hands/right", "geometry_msgs/msg/WrenchStamped", COMMAND,
          FRAME_HANDRAIL_RIGHT, "force.x = push on the right grip, N (forward positive)", None,
          "teleop / ros2 topic pub", "Force the user applies to the right grip (simulation input; "
          "read by plant_sim in the interactive scenario only: scripted scenarios apply their "
          "forces inside plant_sim)."),
    Topic("ground_truth", "/sim/ground_truth", "nav_msgs/msg/Odometry", SENSOR, FRAME_ODOM,
          "pose: position m, orientation (pitch, yaw); twist: m/s, rad/s", CONTROL_RATE_HZ,
          "plant_sim", "True plant state, for analysis only (never fed to a controller)."),
    # --- driver outputs ---------------------------------------------------------------------
    Topic("imu", "/imu/data", "sensor_msgs/msg/Imu", SENSOR, FRAME_IMU,
          "orientation quaternion (pitch psi, yaw phi); angular_velocity rad/s, body rates in "
          "imu_link (REP 145): (-sin psi dphi, dpsi, cos psi dphi)", CONTROL_RATE_HZ,
          "imu_driver", "Body attitude and rates."),
    Topic("joint_states", "/joint_states", "sensor_msgs/msg/JointState", SENSOR, FRAME_BASE,
          "position rad, velocity rad/s (wheel angles relative to the body)", CONTROL_RATE_HZ,
          "encoder_driver", "Wheel angles and rates, left then right."),
    Topic("handrail_left", "/handrail/left/wrench", "geometry_msgs/msg/WrenchStamped", SENSOR,
          FRAME_HANDRAIL_LEFT, "force.x N", CONTROL_RATE_HZ, "force_driver",
          "Measured left grip force F_l (Eq. 32)."),
    Topic("handrail_right", "/handrail/right/wrench", "geometry_msgs/msg/WrenchStamped", SENSOR,
          FRAME_HANDRAIL_RIGHT, "force.x N", CONTROL_RATE_HZ, "force_driver",
          "Measured right grip force F_r (Eq. 32)."),
    # --- controller path --------------------------------------------------------------------
    Topic("intent", "/handrail/intent", "geometry_msgs/msg/TwistStamped", COMMAND, FRAME_BASE,
          "linear.x walk speed command m/s, angular.z yaw-rate command rad/s; linear.y and "
          "angular.x are not velocities: the position offset e_p m and the heading offset "
          "phi_cmd rad (0 from handrail_intent; for a caller that commands a step)",
          CONTROL_RATE_HZ,
          "handrail_intent", "The walker's intent: F and T of Eq. (32)-(33) as speed and yaw-rate commands (the paper's M_p, M_phi of Section 5 / Fig. 13b replaced: docs/simulation.md)."),
    Topic("goal", "/goal_pose", "geometry_msgs/msg/PoseStamped", COMMAND, FRAME_ODOM,
          "position m, orientation (yaw) in odom", None, "user / scenario",
          "Go-to-target goal (Fig. 12)."),
    Topic("balance_voltage", "/balance/voltage", "sensor_msgs/msg/JointState", COMMAND,
          FRAME_BASE, "effort[0] = V_psi, V", CONTROL_RATE_HZ, "cascade",
          "Pitch-channel voltage of the balance -> velocity -> position cascade."),
    Topic("steering_voltage", "/steering/voltage", "sensor_msgs/msg/JointState", COMMAND,
          FRAME_BASE, "effort[0] = V_phi, V", CONTROL_RATE_HZ, "steering",
          "Yaw-channel voltage of the steering loop."),
    Topic("cascade_state", "/cascade/state", "sensor_msgs/msg/JointState", COMMAND, FRAME_BASE,
          "position by name: psi_ref rad, v_ref m/s, p_ref m, p m, v m/s, w m/s",
          CONTROL_RATE_HZ, "cascade", "References inside the cascade (Fig. 11) and w = v + "
          "lambda dpsi, the momentum speed the velocity loop regulates (before its low-pass); "
          "for analysis and the run record, never an input of a controller."),
    # reliable, as nav2 and most consumers subscribe to odometry (SystemDefaultsQoS): a
    # best-effort /odom gave their default subscriptions nothing (incompatible QoS)
    Topic("odom", "/odom", "nav_msgs/msg/Odometry", COMMAND, FRAME_ODOM,
          "pose m / rad, twist m/s, rad/s; child_frame_id base_link", CONTROL_RATE_HZ, "cascade",
          "Dead-reckoned odometry from encoders and IMU yaw."),
    # --- safety (twip_control.safety, docs/safety.md) ----------------------------------------
    # DiagnosticArray: a standard stamped key/value type (no custom message package), recorded
    # like every topic; one status named after the supervisor, values = SupervisorOutput.as_dict
    Topic("safety_state", "/safety/state", "diagnostic_msgs/msg/DiagnosticArray", COMMAND, "",
          "status.message = state; values: state, motors_enabled, outer_loops_enabled, "
          "stop_request, stop_category, reason, transitions, refused, v_ff m/s, yaw_rate_ff "
          "rad/s, imu/encoder/force ages s, estop (any), estop_topic, estop_latch, "
          "estop_hardware, requests (the service requests this decision took)",
          CONTROL_RATE_HZ, "safety_supervisor",
          "The supervisor's decision for sample k, stamped t_k."),
    Topic("estop", "/safety/estop", "std_msgs/msg/Bool", COMMAND, "",
          "data: true = e-stop asserted (a level, held until false)", None,
          "operator / teleop", "Software e-stop: a controlled stop (category 2) while asserted; "
          "reset refused until released."),
    Topic("hardware_estop", "/safety/hardware_estop", "std_msgs/msg/Bool", LATCHED, "",
          "data: true = the motor controller's e-stop input asserted (its outputs are zero)",
          None, "mcu_bridge (plant_sim in simulation)", "The MCU's hardware e-stop input (status bit 2, docs/protocol.md), "
          "published when it changes: a motors-off protective stop (category 0) while asserted; "
          "reset and arm refused until released."),
    Topic("diagnostics", "/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", COMMAND, "",
          "key/value status", 1.0, "every node", "Input rates, ages, rejections, misses."),
]

TOPICS: dict[str, Topic] = {t.key: t for t in _TOPICS}
assert len(TOPICS) == len(_TOPICS), "duplicate topic key"


# --- services (std_srvs/srv/Trigger): the safety supervisor's requests ------------------------
SUPERVISOR_NODE = "safety_supervisor"
#: request -> the supervisor's service name (its private ~/name): arm, disarm, reset, and the
#: e-stop latch set / cleared by a service (docs/safety.md)
SUPERVISOR_SERVICES = {"arm": "arm", "disarm": "disarm", "reset": "reset", "estop": "estop",
                       "release_estop": "release_estop"}
SERVICE_TYPE = "std_srvs/srv/Trigger"


def supervisor_service(request: str) -> str:
    """The full name of the supervisor's service for ``request`` (/safety_supervisor/arm)."""
    try:
        return f"/{SUPERVISOR_NODE}/{SUPERVISOR_SERVICES[request]}"
    except KeyError:
        raise KeyError(f"no supervisor service {request!r}; known: "
                       f"{sorted(SUPERVISOR_SERVICES)}") from None


def topic(key: str) -> Topic:
    """The contract entry for ``key``; a KeyError names the unknown key and the known ones."""
    try:
        return TOPICS[key]
    except KeyError:
        raise KeyError(f"no topic {key!r} in the contract; known: {sorted(TOPICS)}") from None


def markdown_table() -> str:
    """The topic table for docs/topics.md, generated from the contract."""
    rows = ["| topic | type | QoS | frame | rate | publisher | units | purpose |",
            "|---|---|---|---|---|---|---|---|"]
    for t in _TOPICS:
        rate = f"{t.rate_hz:g} Hz" if t.rate_hz else "event"
        rows.append(f"| `{t.name}` | `{t.msg_type}` | {t.qos} | {t.frame_id or '-'} | {rate} | "
                    f"{t.publisher} | {t.units} | {t.description} |")
    return "\n".join(rows) + "\n"
