"""The emulated-device graph as data: which processes to add to the simulated graph, their
remapping arguments and their parameters (docs/devices.md). No launcher import: `twip launch
--backend emulated` (twip_bringup) and the tests build their process lists from this.

plant_sim --/emu/device/{imu,encoders,handrail}--> device_emulator --pty--> imu_bridge,
mcu_bridge --/device/*--> the unchanged drivers and controllers --/device/motor_cmd-->
mcu_bridge --pty--> device_emulator --/emu/device/motor_cmd--> plant_sim.
"""
from __future__ import annotations

import os

from twip_msgs_py.contract import EMULATION_NAMESPACE

# (node name, package, executable, module), started in this order before the rest of the graph
NODES = (
    ("device_emulator", "twip_drivers", "device_emulator", "twip_drivers.nodes.device_emulator"),
    ("imu_bridge", "twip_drivers", "imu_bridge", "twip_drivers.nodes.imu_bridge"),
    ("mcu_bridge", "twip_drivers", "mcu_bridge", "twip_drivers.nodes.mcu_bridge"),
)
NAMES = tuple(n[0] for n in NODES)
DEVICE_TOPICS = ("device_imu", "device_encoders", "device_handrail", "device_motor_cmd")
REMAPPED_NODES = ("plant_sim", "device_emulator")  # they talk on /emu/device/*
PREFIX = EMULATION_NAMESPACE
PARAM_FILE = "devices.yaml"  # config/devices.yaml: pass it to every node with the others


def remap_args(node: str) -> list:
    """The ``-r from:=to`` arguments (after --ros-args) of ``node`` in the emulated graph."""
    if node not in REMAPPED_NODES:
        return []
    from twip_msgs_py import contract
    out = []
    for key in DEVICE_TOPICS:
        name = contract.topic(key).name
        out += ["-r", f"{name}:={PREFIX}{name}"]
    return out


def overrides(link_dir: str, mode: str = "lockstep") -> dict:
    """{node: {parameter: value}} of the emulated graph (put them in the run's parameter file:
    rcl lets a --params-file value win over -p). plant_sim must also wait for NAMES.

    Both modes: the MCU silence limit exceeds plant_sim's 1 s step_deadline (the emulated MCU
    streams at the plant's pace and an unplug shows as an I/O error), so a slow sample or a
    loaded machine never looks like a silently rebooted MCU. lockstep: the IMU timeouts are
    relaxed too (the graph's pace, not the 40 Hz budget, bounds a sample); realtime keeps the
    25 ms budget of config/devices.yaml.
    """
    if mode not in ("lockstep", "realtime"):
        raise ValueError(f"mode={mode!r}: lockstep or realtime")
    imu = {"serial.port": os.path.join(link_dir, "bno055")}
    mcu = {"serial.port": os.path.join(link_dir, "mcu"), "stamp_source": "mcu_time",
           "serial.max_silence_s": 2.0}
    emu = {"link_dir": link_dir}
    if mode == "lockstep":
        imu.update({"serial.response_timeout_s": 0.05, "serial.read_budget_s": 0.2})
        emu.update({"imu_hold_s": 0.02})
    return {"device_emulator": emu, "imu_bridge": imu, "mcu_bridge": mcu}
