"""Validated parameters of the safety cores.

Why validated here: a supervisor that starts with a threshold of NaN, a negative timeout or a
re-arm angle above the fall angle is worse than none. Every check raises :class:`ParamError`
naming the key and the offending value, so a config error stops start-up with a reason (and a
node can refuse a bad runtime parameter change with the same text).
"""
from __future__ import annotations

import dataclasses
import math
from typing import Any, Mapping


class ParamError(ValueError):
    """A parameter value that would make a safety core unsafe or meaningless; names the key."""


def _num(prefix: str, key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParamError(f"{prefix}{key}={value!r}: expected a number")
    v = float(value)
    if not math.isfinite(v):
        raise ParamError(f"{prefix}{key}={value!r}: must be finite")
    return v


def positive(prefix: str, key: str, value: Any) -> float:
    v = _num(prefix, key, value)
    if v <= 0.0:
        raise ParamError(f"{prefix}{key}={value!r}: must be > 0")
    return v


def at_most(prefix: str, key: str, value: float, hi: float, why: str) -> float:
    """Refuse a safety threshold set beyond what keeps the rule meaningful (``why``)."""
    if value > hi:
        raise ParamError(f"{prefix}{key}={value!r}: must be <= {hi:g} ({why})")
    return value


def non_negative(prefix: str, key: str, value: Any) -> float:
    v = _num(prefix, key, value)
    if v < 0.0:
        raise ParamError(f"{prefix}{key}={value!r}: must be >= 0")
    return v


def count(prefix: str, key: str, value: Any, minimum: int = 1) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ParamError(f"{prefix}{key}={value!r}: expected an integer >= {minimum}")
    return value


def from_mapping(cls, values: Mapping[str, Any], prefix: str = ""):
    """Build dataclass ``cls`` from a mapping, refusing unknown keys (a typo is an error)."""
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - names)
    if unknown:
        raise ParamError(f"{prefix}{unknown[0]}: unknown parameter; known: {sorted(names)}")
    try:
        return cls(**dict(values))
    except TypeError as e:  # a required key is missing
        raise ParamError(f"{prefix}{cls.__name__}: {e}") from None
