"""Physical ranges by unit suffix of a parameter name (``_s``, ``_deg``, ``_rad_s``, ...).

Why: the nodes declare every config leaf with a range taken from its unit (the descriptors then
say what is physical), and ``twip sim --set`` must refuse what a node would refuse, so both read
this one table. The cores check the semantics again and name the key.
"""
from __future__ import annotations

import math
from typing import Optional

SUFFIX_RANGES = (
    ("_v", 0.0, 48.0), ("_deg", -360.0, 360.0), ("_dps", 0.0, 2000.0), ("_s", 0.0, 60.0),
    ("_hz", 0.0, 1e6), ("_n", 0.0, 1000.0), ("_nm", 0.0, 100.0), ("_m", 0.0, 1000.0),
    ("_mps", 0.0, 10.0), ("_mps2", 0.0, 100.0), ("_ohm", 0.0, 1e9), ("_rad_s", -1e6, 1e6),
)


def range_for(name: str):
    """(lo, hi) of the longest unit suffix ``name`` ends with (``_rad_s`` before ``_s``), or
    (None, None)."""
    found = [r for r in SUFFIX_RANGES if name.endswith(r[0])]
    if not found:
        return None, None
    _, lo, hi = max(found, key=lambda r: len(r[0]))
    return lo, hi


def out_of_range(name: str, value) -> Optional[str]:
    """Why a float ``value`` of ``name`` is outside its unit's range, or None (also for values
    that are not floats, and names without a unit suffix)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    lo, hi = range_for(name)
    if lo is None or (math.isfinite(value) and lo <= value <= hi):
        return None
    return f"{name}={value!r} is outside the range [{lo}, {hi}] of its unit"
