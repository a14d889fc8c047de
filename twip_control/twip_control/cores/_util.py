"""Small helpers shared by the control cores: validated parameters, saturation, angle wrapping.

Every core works on a scalar (float) or on a batch (numpy array of shape (N,)): the same code runs
the robot, the offline simulator and the vectorized 1331-plant sweep. Scalars stay Python floats
on the fast path (numpy calls on 0-d values cost microseconds).
"""
from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np

from twip_msgs_py.config_check import check_keys as _check_keys


class ParamError(ValueError):
    """A bad core parameter; the text names the key and the offending value."""


def check_keys(params: Mapping[str, Any], required, optional=(), where: str = "") -> None:
    """Refuse unknown and missing keys, naming them (a typo never falls back to a default)."""
    _check_keys(params, required, optional, where, ParamError)


def number(params: Mapping[str, Any], key: str, where: str, lo: float | None = None,
           hi: float | None = None, lo_open: bool = False, hi_open: bool = False) -> float:
    """params[key] as a finite float within [lo, hi] (lo_open / hi_open exclude the bound)."""
    v = params[key]
    name = f"{where}.{key}" if where else key
    if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)):
        raise ParamError(f"{name}={v!r}: expected a number")
    x = float(v)
    if not math.isfinite(x):
        raise ParamError(f"{name}={v!r}: not finite")
    if lo is not None and (x < lo or (lo_open and x == lo)):
        raise ParamError(f"{name}={v!r}: must be {'>' if lo_open else '>='} {lo}")
    if hi is not None and (x > hi or (hi_open and x == hi)):
        raise ParamError(f"{name}={v!r}: must be {'<' if hi_open else '<='} {hi}")
    return x


def choice(params: Mapping[str, Any], key: str, options, where: str):
    v = params[key]
    if v not in options:
        raise ParamError(f"{where}.{key}={v!r}: expected one of {list(options)}")
    return v


_ND = np.ndarray


def is_batch(x) -> bool:
    return isinstance(x, _ND) and x.ndim > 0


# sat and where test isinstance before calling is_batch: on one plant (floats, the offline run
# and the nodes) that skips three function calls per use, ~0.2 us each time


def sat(x, limit, lower=None):
    """Saturation to [lower, limit] (lower = -limit: symmetric |x| <= limit), scalar or batch."""
    lo = -limit if lower is None else lower
    if (isinstance(x, _ND) or isinstance(limit, _ND) or isinstance(lo, _ND)) and \
            (is_batch(x) or is_batch(limit) or is_batch(lo)):
        return np.clip(x, lo, limit)
    return lo if x < lo else (limit if x > limit else x)


def wrap_pi(a):
    """Angle wrapped to [-pi, pi) (the same expression for a float and a batch)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def where(cond, a, b):
    if (isinstance(cond, _ND) or isinstance(a, _ND) or isinstance(b, _ND)) and \
            (is_batch(cond) or is_batch(a) or is_batch(b)):
        return np.where(cond, a, b)
    return a if cond else b


def as_state(x0, batch: int | None):
    """A scalar initial value or a (batch,) array of it."""
    if batch is None:
        return float(x0)
    return np.full(batch, float(x0)) if np.ndim(x0) == 0 else np.array(x0, dtype=float)
