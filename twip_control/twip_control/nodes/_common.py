"""What the controller nodes share: their config trees, the design tree, join diagnostics."""
from __future__ import annotations

from twip_msgs_py.node_tools import ConfigError, declare_tree


def control_section(node_name: str) -> dict:
    """The node's section of config/control.yaml (with ``/**`` merged in), without devices."""
    from twip_control.cores.config import load_control_config
    try:
        sec = dict(load_control_config()[node_name])
    except ValueError as e:  # the file's error names file and key: the node exits 2 with it
        raise ConfigError(f"{node_name}: {e}") from None
    sec.pop("devices", None)
    return sec


def declare_design(node) -> dict:
    """Declare ``design.*`` (config/design.yaml) and return the tree the design functions take.

    ``design.rate_hz`` is declared by every node already (ShellNode); the sweep is not needed.
    """
    from twip_control.design.config import read_design_tree
    tree = declare_tree(node, {"design": read_design_tree()}, "", "design",
                        skip=("design.rate_hz", "design.sweep"))["design"]
    tree["rate_hz"] = node.p["design.rate_hz"]
    return tree


def join_values(prefix: str, j) -> dict:
    return {f"{prefix}.fired": j.fired, f"{prefix}.dropped": j.dropped,
            f"{prefix}.late": j.late, f"{prefix}.pending": j.pending}
