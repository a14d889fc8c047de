"""Read config/control.yaml (ROS 2 parameter-file format) into one dict per node.

``load_control_config()`` returns {node: params} with the ``/**`` section merged under every node
(what a node would see after declaring its parameters), e.g. cfg["cascade"]["balance"] and
cfg["cascade"]["devices"]. The ``build_*`` helpers construct the cores the offline simulator runs;
the nodes build the same cores from their declared parameters with each core's ``from_params``.
"""
from __future__ import annotations

import copy
import pathlib
from typing import Any, Mapping

from twip_msgs_py.config_check import load_yaml

from ._util import ParamError

NODES = ("cascade", "steering", "mixer", "handrail_intent", "imu_driver", "encoder_driver",
         "force_driver")


def default_path() -> pathlib.Path:
    from twip_msgs_py.paths import config_dir
    return config_dir() / "control.yaml"


def read_param_file(path) -> dict:
    """{node_key: ros__parameters} of a ROS 2 parameter file."""
    doc = load_yaml(path)
    if not isinstance(doc, dict):
        raise ParamError(f"{path}: not a ROS 2 parameter file")
    out = {}
    for node, body in doc.items():
        if not isinstance(body, dict) or "ros__parameters" not in body:
            raise ParamError(f"{path}: section {node!r} has no ros__parameters")
        out[node] = body["ros__parameters"] or {}
    return out


def load_control_config(path=None, overrides: Mapping[str, Any] | None = None) -> dict:
    """{node: params} for every node of NODES; ``overrides`` = {node: {key: value}} merged in."""
    raw = read_param_file(path or default_path())
    shared = raw.pop("/**", {})
    unknown = sorted(set(raw) - set(NODES))
    if unknown:
        raise ParamError(f"control config: unknown node section(s) {unknown}; known: {NODES}")
    cfg = {n: {**copy.deepcopy(shared), **copy.deepcopy(raw.get(n, {}))} for n in NODES}
    for node, over in (overrides or {}).items():
        if node not in cfg:
            raise ParamError(f"control override: unknown node {node!r}; known: {NODES}")
        _merge(cfg[node], over, node)
    check_across_nodes(cfg)
    return cfg


def check_across_nodes(cfg: dict) -> None:
    """Bounds that tie one node's parameters to another's (each node checks its own alone).

    The balance loop's voltage limit must not exceed what the mixer applies of V_psi,
    2 x ``motor_voltage_limit_v`` (Eq. 23-26 with per-motor saturation): beyond it the balance
    loop's anti-windup sees an output that the motors never get, and its unstable mode winds
    up. Values that are not numbers are left to the cores' own checks."""
    v_bal = cfg.get("cascade", {}).get("balance", {}).get("voltage_limit_v")
    v_mot = cfg.get("mixer", {}).get("motor_voltage_limit_v")
    nums = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in (v_bal, v_mot))
    if nums and v_bal > 2.0 * v_mot:
        raise ParamError(f"cascade.balance.voltage_limit_v={v_bal!r}: beyond what the mixer "
                         f"applies of V_psi, 2 x mixer.motor_voltage_limit_v={v_mot!r}")


def _merge(base: dict, over: Mapping, where: str) -> None:
    for k, v in over.items():
        if isinstance(v, Mapping) and isinstance(base.get(k), dict):
            _merge(base[k], v, f"{where}.{k}")
        else:
            base[k] = v


def _strip(params: dict, *drop) -> dict:
    return {k: v for k, v in params.items() if k not in drop}


def build_cascade(cfg: dict, design_cfg=None, batch=None, balance_controller=None):
    from .cascade import CascadeCore
    return CascadeCore.from_params(_strip(cfg["cascade"], "devices"), design_cfg,
                                   balance_controller, batch)


def build_steering(cfg: dict, design_cfg=None, batch=None, controller=None):
    from .steering import SteeringLoop
    return SteeringLoop.from_params(_strip(cfg["steering"], "devices"), controller, design_cfg,
                                    batch)


def build_mixer(cfg: dict):
    from .mixer import Mixer
    return Mixer.from_params(_strip(cfg["mixer"], "devices"))


def build_intent(cfg: dict):
    from .intent import IntentCore
    return IntentCore.from_params(cfg["handrail_intent"]["intent"])
