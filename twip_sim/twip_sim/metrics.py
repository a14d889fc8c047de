"""Closed-loop metrics of Section 4.2: Table 2 and Eq. (20)-(21). One module for every caller.

``table2(t, psi, position)`` takes plain arrays (s, rad, m) -- from the offline simulator, the
sweep or a recorded bag -- and returns the ``metrics`` object of ``twip sim --json``:

    psi:      rise_time_s, settling_time_s, overshoot_deg, mae_deg, rmse_deg
    position: overshoot_mm, mae_mm, rmse_mm

Definitions (Section 4.2 defines the settling band and Eq. 20-21 the MAE/RMSE over T = 15 s;
rise time and overshoot are not defined in the paper: ours, checked against Table 2's figures,
docs/simulation.md "Table 2 overshoots"):
- target: psi settles to the balance point (``psi_target``; default: the mean of psi over the
  last ``tail_fraction`` of the record, the balance point the loops found); P to ``p_target``
  (default 0, the start).
- rise time: 10 % -> 90 % of the step from psi(0) to the target;
- settling time t_s: from then on |psi - target| <= ``band`` (0.475 deg = 5 % of the 9.5 deg
  step of Table 2) until the end;
- overshoot: the largest excursion beyond the target on the side opposite to where the signal
  starts from: for psi the side opposite psi(0); for P (which starts at the target) the side
  opposite its first departure, i.e. how far the robot overshoots the hold point when it comes
  back from the recovery roll-back (0 if it never crosses it). The largest |P - p_target| over
  the run is reported separately (``position_max_excursion_mm``). Why this reading of Table 2's
  "overshoot maximum" for P (docs/simulation.md, "Table 2 overshoots"): Place 1 gives 11 mm with
  an MAE of 8.9 mm after settling, but no recovery from psi(0) = -9.5 deg can keep |P| within
  11 mm (the wheels must roll >= ~107 mm back, with |V_psi| <= 5 V), and Place 2's 52 mm cannot
  lie after its settling time (RMSE 5.0 mm there); an overshoot past the hold point fits both;
- MAE, RMSE after settling: (1/(T - t_s)) int_{t_s}^{T} |e| dt and its RMS counterpart
  (Eq. 20-21), trapezoidal rule, for psi and for P.
Unavailable values (no step, never settles) are None (JSON null). Batched inputs (shape
(n_samples, N)) give arrays: ``table2_batch``.
"""
from __future__ import annotations

import math

import numpy as np

BAND_DEG = 0.475  # 5 % of the 9.5 deg step (Section 4.2)
FALL_DEG = 30.0  # |psi| beyond this (or a non-finite psi): the robot fell (sweep, analyze)


def fall_figures(psi) -> dict:
    """``balanced`` (finite and within FALL_DEG all along) and ``max_abs_psi_deg`` of a run's
    pitch (rad): a fallen run's Table 2 figures against a tail-mean target would read it as
    settled on the floor."""
    psi = np.asarray(psi, float)
    finite = psi[np.isfinite(psi)]
    peak = float(np.degrees(np.max(np.abs(finite)))) if finite.size else math.nan  # of those seen
    return {"balanced": bool(psi.size and np.all(np.isfinite(psi)) and peak < FALL_DEG),
            "max_abs_psi_deg": peak}


def _trapz_mean(t, e):
    if len(t) < 2 or t[-1] <= t[0]:
        return float(abs(e[-1])) if len(e) else None, float(abs(e[-1])) if len(e) else None
    dt = np.diff(t)
    a = np.abs(e)
    mae = float(np.sum(0.5 * (a[1:] + a[:-1]) * dt) / (t[-1] - t[0]))
    rmse = float(math.sqrt(np.sum(0.5 * (a[1:] ** 2 + a[:-1] ** 2) * dt) / (t[-1] - t[0])))
    return mae, rmse


def settling_time(t, err, band) -> float | None:
    """First time after which |err| <= band until the end (None if the end is outside); a
    non-finite sample is outside (NaN compared False, so it counted as settled)."""
    err = np.asarray(err, float)
    out = ~(np.abs(err) <= band)
    if out[-1]:
        return None
    idx = np.nonzero(out)[0]
    return float(t[0]) if idx.size == 0 else float(t[min(idx[-1] + 1, len(t) - 1)])


def rise_time(t, y, y0, target) -> float | None:
    step = target - y0
    if abs(step) < 1e-12:
        return None
    frac = (np.asarray(y) - y0) / step
    i10 = np.nonzero(frac >= 0.1)[0]
    i90 = np.nonzero(frac >= 0.9)[0]
    if i10.size == 0 or i90.size == 0:
        return None
    return float(t[i90[0]] - t[i10[0]])


def position_overshoot(ep, departure_fraction: float = 0.01) -> float:
    """Largest excursion of ep (P - target, starting at the target) on the side opposite its
    first departure; the first departure is where |ep| first exceeds ``departure_fraction`` of
    its maximum (so sensor-level wiggles at the start do not pick the side)."""
    a = np.abs(ep)
    peak = float(np.max(a)) if a.size else 0.0
    if peak == 0.0:
        return 0.0
    first = int(np.argmax(a > departure_fraction * peak))
    side = 1.0 if ep[first] > 0 else -1.0
    return max(0.0, float(np.max(-side * ep)))


def roll_back(p, v0=1.0):
    """Largest roll back after letting go: the drop of the path length p (m; (n,) or (n, N),
    time first) below its running maximum, in the direction of v0 (the speed when let go)."""
    p = np.asarray(p, dtype=float)
    ahead = np.where(np.asarray(v0) >= 0.0, 1.0, -1.0) * (p - p[0])
    return (np.maximum.accumulate(ahead, axis=0) - ahead).max(axis=0)


def table2(t, psi, position, psi_target=None, p_target=0.0, band_deg=BAND_DEG,
           tail_fraction=0.25) -> dict:
    """The metrics object for one run (see module doc). t s, psi rad, position m."""
    t = np.asarray(t, float)
    psi = np.asarray(psi, float)
    pos = np.asarray(position, float)
    if not (t.shape == psi.shape == pos.shape) or t.ndim != 1 or t.size < 2:
        raise ValueError(f"table2: t, psi, position must be 1-D of one length, got "
                         f"{t.shape}, {psi.shape}, {pos.shape}")
    if psi_target is None:
        n_tail = max(1, int(len(psi) * tail_fraction))
        psi_target = float(np.mean(psi[-n_tail:]))
    band = math.radians(band_deg)
    e = psi - psi_target
    ts = settling_time(t, e, band)
    y0 = psi[0]
    sgn = 1.0 if psi_target >= y0 else -1.0
    peak = float(np.max(sgn * e))
    over = peak if peak != peak else max(0.0, peak)  # NaN stays NaN (max(0, nan) gives 0)
    ep = pos - p_target
    out_psi = {"rise_time_s": rise_time(t, psi, y0, psi_target), "settling_time_s": ts,
               "overshoot_deg": math.degrees(over), "mae_deg": None, "rmse_deg": None}
    out_p = {"overshoot_mm": 1e3 * position_overshoot(ep), "mae_mm": None, "rmse_mm": None}
    if ts is not None:
        m = t >= ts
        mae, rmse = _trapz_mean(t[m], e[m])
        out_psi["mae_deg"], out_psi["rmse_deg"] = math.degrees(mae), math.degrees(rmse)
        mae, rmse = _trapz_mean(t[m], ep[m])
        out_p["mae_mm"], out_p["rmse_mm"] = 1e3 * mae, 1e3 * rmse
    return {"psi": out_psi, "position": out_p, "psi_target_deg": math.degrees(psi_target),
            "position_max_excursion_mm": 1e3 * float(np.max(np.abs(ep)))}


def table2_batch(t, psi, position, psi_target=None, p_target=0.0, band_deg=BAND_DEG) -> list:
    """table2 for each column of (n_samples, N) arrays; psi_target scalar, (N,) or None."""
    psi = np.asarray(psi)
    n = psi.shape[1]
    tg = [None] * n if psi_target is None else np.broadcast_to(psi_target, (n,))
    return [table2(t, psi[:, i], position[:, i], None if tg[i] is None else float(tg[i]),
                   p_target, band_deg) for i in range(n)]


WORST = {"rise_time_s": max, "settling_time_s": max, "overshoot_deg": max, "mae_deg": max,
         "rmse_deg": max, "overshoot_mm": max, "mae_mm": max, "rmse_mm": max}


def worst_case(metrics: list) -> dict:
    """Element-wise worst of a list of ``table2`` results (None counts as worst, then NaN)."""
    out = {"psi": {}, "position": {}}
    for grp in ("psi", "position"):
        for k in metrics[0][grp]:
            vals = [m[grp][k] for m in metrics]
            # None counts as worst, then NaN (Python's max of [1, nan] is 1, of [nan, 1] nan)
            out[grp][k] = None if any(v is None for v in vals) else (
                math.nan if any(v != v for v in vals) else max(vals))
    return out
