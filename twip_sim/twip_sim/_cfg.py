"""Config helpers for twip_sim (config/sim.yaml in ROS 2 parameter-file format)."""
from __future__ import annotations

import math
import pathlib
from typing import Any, Mapping

from twip_msgs_py.config_check import check_keys, load_yaml

SIM_KEYS = ("params", "integration_rate_hz", "actuation_delay_s", "motor_voltage_limit_v",
            "balance_point_deg", "noise", "hand_push_fraction", "floor_contact_deg", "imu",
            "fsr")


SIGNED = {"balance_point_deg"}
STRING_KEYS = {"params"}  # the keys whose value is a name, not a number
BOOL_KEYS = {"noise"}
SECTION_KEYS = {"imu", "fsr"}  # the keys whose value is a mapping of their own keys


class SimConfigError(ValueError):
    """A bad simulation parameter; names the key."""


def check_section(params: Mapping[str, Any], keys, where: str) -> dict:
    check_keys(params, keys, (), where, SimConfigError)
    out = {}
    for k in keys:
        v = params[k]
        if k in BOOL_KEYS and not isinstance(v, bool):
            raise SimConfigError(f"{where}.{k}={v!r}: expected true or false")
        if isinstance(v, str) and k not in STRING_KEYS:
            raise SimConfigError(f"{where}.{k}={v!r}: expected a number (YAML 1.1 reads a "
                                 "mantissa without a dot, like 5e-3, as a string: write 5.0e-3)")
        if isinstance(v, Mapping) != (k in SECTION_KEYS):
            raise SimConfigError(f"{where}.{k}={v!r}: expected "
                                 + ("a mapping of its keys" if k in SECTION_KEYS else "one value"))
        if isinstance(v, bool) and k not in BOOL_KEYS:  # True would read as 1 (a 1 V clamp)
            raise SimConfigError(f"{where}.{k}={v!r}: expected a number, not true or false")
        if isinstance(v, (Mapping, str, bool)):
            out[k] = v
            continue
        if not isinstance(v, (int, float)) or not math.isfinite(v) or (v < 0 and k not in SIGNED):
            raise SimConfigError(f"{where}.{k}={v!r}: expected a finite number >= 0")
        out[k] = float(v)
    return out


def sim_config_path() -> pathlib.Path:
    from twip_msgs_py.paths import config_dir
    return config_dir() / "sim.yaml"


def load_sim_config(path=None, overrides: Mapping[str, Any] | None = None) -> dict:
    """The plant_sim parameters of config/sim.yaml, checked, with overrides merged in."""
    path = path or sim_config_path()
    doc = load_yaml(path)
    try:
        p = dict(doc["plant_sim"]["ros__parameters"])
    except (KeyError, TypeError):
        raise SimConfigError(f"{path}: no 'plant_sim: ros__parameters:' section") from None
    for k, v in (overrides or {}).items():
        if k not in SIM_KEYS:
            raise SimConfigError(f"sim override: unknown key plant_sim.{k}; known: {SIM_KEYS}")
        if isinstance(v, Mapping) and not isinstance(p.get(k), Mapping):
            raise SimConfigError(f"plant_sim.{k}={v!r}: expected one value, not a mapping")
        p[k] = {**p[k], **v} if isinstance(v, Mapping) else v
    out = check_section(p, SIM_KEYS, "plant_sim")
    if not isinstance(out["noise"], bool):
        raise SimConfigError(f"plant_sim.noise={out['noise']!r}: expected true/false")
    return out
