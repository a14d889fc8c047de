"""Load and check config/design.yaml (ROS 2 parameter-file format, ``design:`` namespace).

Every key is required; unknown keys and wrong types are reported by their dotted name
(``design.balance.weight_gain``) so a typo never silently falls back to a default.
"""
from __future__ import annotations

import copy
import pathlib
from typing import Any, Mapping

import numpy as np

from twip_msgs_py.config_check import check_keys

# key -> type checker ("float+" > 0, "float0" >= 0, "int+", "bool", "interval", tuple of choices)
SCHEMA: dict = {
    "rate_hz": "float+",
    "delay_budget_s": "float0",
    "varying_delay_max_s": "float+",
    "suboptimality": "float>=1",
    "discretization": ("tustin", "tustin_prewarp"),
    "include_sampling_delay": "bool",
    "balance": {"weight_gain": "float+", "weight_tc_s": "float+", "weight_zero_rad_s": "float0",
                "weight_pole_rad_s": "float", "origin_pair": ("keep", "reflect", "remove"),
                "origin_pair_rad_s": "float0"},
    "steering": {"weight_gain": "float+", "weight_tc_s": "float+", "weight_zero_rad_s": "float0",
                 "weight_pole_rad_s": "float", "origin_pair": ("keep", "reflect", "remove"),
                 "origin_pair_rad_s": "float0"},
    "velocity": {"kp": "float+", "ki": "float0"},
    "position": {"kp": "float+"},
    "paper_outer_loops": {"velocity": {"kp": "float+", "ki": "float0"},
                          "position": {"kp": "float+"}},
    "sweep": {"f_bw": "interval", "l": "interval", "M": "interval", "sections": "int+"},
}


def default_path() -> pathlib.Path:
    from twip_msgs_py.paths import config_dir
    return config_dir() / "design.yaml"


def _num(v, key):
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ValueError(f"config key {key}={v!r}: expected a number")
    return float(v)


def _check(tree: Mapping, schema: Mapping, prefix: str) -> dict:
    check_keys(tree, schema, (), prefix, ValueError)
    out = {}
    for k, kind in schema.items():
        key, v = f"{prefix}.{k}", tree[k]
        if isinstance(kind, Mapping):
            out[k] = _check(v, kind, key)
        elif isinstance(kind, tuple):
            if v not in kind:
                raise ValueError(f"config key {key}={v!r}: expected one of {list(kind)}")
            out[k] = v
        elif kind == "bool":
            if not isinstance(v, bool):
                raise ValueError(f"config key {key}={v!r}: expected true or false")
            out[k] = v
        elif kind == "int+":
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"config key {key}={v!r}: expected an integer >= 1")
            out[k] = v
        elif kind == "interval":
            if not isinstance(v, (list, tuple)) or len(v) != 2:
                raise ValueError(f"config key {key}={v!r}: expected [low, high]")
            lo, hi = _num(v[0], key), _num(v[1], key)
            if not lo <= hi:
                raise ValueError(f"config key {key}={v!r}: low > high")
            out[k] = (lo, hi)
        else:
            x = _num(v, key)
            bad = ((kind == "float+" and not x > 0) or (kind == "float" and not np.isfinite(x)) or (kind == "float0" and not x >= 0)
                   or (kind == "float>=1" and not x >= 1))
            if bad or x != x:
                need = {"float": "finite", "float+": "> 0", "float0": ">= 0", "float>=1": ">= 1"}[kind]
                raise ValueError(f"config key {key}={v!r}: must be {need}")
            out[k] = x
    return out


def _merge(base: dict, over: Mapping) -> dict:
    out = copy.deepcopy(base)
    for k, v in over.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), dict):
            out[k] = _merge(out[k], v)
        else:
            out[k] = v
    return out


def read_design_tree(path: str | pathlib.Path | None = None) -> dict:
    """The raw ``design`` mapping of a parameter file (``/**`` or a node-name section)."""
    from twip_msgs_py.paths import read_param_key
    return read_param_key(pathlib.Path(path) if path else default_path(), "design")


def load_design_config(cfg: Any = None) -> dict:
    """Checked design config. cfg: None (config/design.yaml), a path, or a mapping of
    overrides merged over config/design.yaml (e.g. ``{"rate_hz": 100.0}``)."""
    if cfg is None or isinstance(cfg, (str, pathlib.Path)):
        return _cross_check(_check(read_design_tree(cfg), SCHEMA, "design"))
    if isinstance(cfg, Mapping):
        if "design" in cfg and isinstance(cfg["design"], Mapping) and set(cfg) == {"design"}:
            cfg = cfg["design"]
        return _cross_check(_check(_merge(read_design_tree(None), cfg), SCHEMA, "design"))
    raise TypeError(f"design config must be None, a path or a mapping, got {type(cfg).__name__}")


def _cross_check(c: dict) -> dict:
    """Keys that bound each other: a varying delay of more than one period is a missed deadline
    (both loops run at rate_hz)."""
    period = 1.0 / c["rate_hz"]
    if c["varying_delay_max_s"] > period:
        raise ValueError(f"config key design.varying_delay_max_s={c['varying_delay_max_s']!r}: "
                         f"longer than one control period ({period:g} s at design.rate_hz)")
    return c
