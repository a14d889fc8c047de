"""Where the project's config/ folder is, in a source checkout, a venv or a colcon install."""
from __future__ import annotations

import os
import pathlib
import sys


def _checkout_of_venv() -> list:
    """The source checkout whose ``.venv`` runs this interpreter (``make setup`` creates it
    there), if it is one: its config/ is what the user edits. Why: the venv holds a copy
    installed by ``make setup``, and an edit to config/ was silently ignored by ``.venv/bin/twip``
    and the nodes until the next install."""
    root = pathlib.Path(sys.prefix).resolve().parent
    if (root / "twip_bringup" / "setup.py").is_file() and (root / "config").is_dir():
        return [root / "config"]
    return []


def config_dir() -> pathlib.Path:
    """The config/ folder: $TWIP_CONFIG_DIR, else the source checkout's (the one this module
    runs from, or the one whose .venv runs it), else the installed one.

    Installed copies live in ``<prefix>/share/twip_bringup/config`` (venv or colcon install).
    """
    env = os.environ.get("TWIP_CONFIG_DIR")
    if env:
        path = pathlib.Path(env)
        if not (path.is_dir() and any(path.glob("*.yaml"))):
            raise FileNotFoundError(
                f"TWIP_CONFIG_DIR={env!r} is not a folder with ROS 2 parameter files (*.yaml)")
        return path
    candidates = []
    candidates.append(pathlib.Path(__file__).resolve().parents[2] / "config")
    candidates += _checkout_of_venv()
    prefixes = [sys.prefix] + os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep)
    candidates += [pathlib.Path(p) / "share" / "twip_bringup" / "config" for p in prefixes if p]
    for c in candidates:
        if c.is_dir() and any(c.glob("*.yaml")):
            return c
    raise FileNotFoundError(
        "config/ not found; looked in: " + ", ".join(str(c) for c in candidates)
        + " (set TWIP_CONFIG_DIR)")


def read_param_key(path, key: str):
    """The value of top-level ``key`` in the first ``<node>: ros__parameters:`` section of the
    ROS 2 parameter file ``path`` that has it (``/**`` or a node name); names file and key."""
    from twip_msgs_py.config_check import load_yaml
    doc = load_yaml(path) or {}
    for body in (doc.values() if isinstance(doc, dict) else ()):
        params = body.get("ros__parameters") if isinstance(body, dict) else None
        if isinstance(params, dict) and key in params:
            return params[key]
    raise ValueError(f"{path}: no '<node>: ros__parameters: {key}:' section")
