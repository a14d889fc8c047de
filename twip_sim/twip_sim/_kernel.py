"""Compiled RK4 integration of twip_sim.model (numba), for one plant or a batch.

Why compiled: a 15 s scenario is 15000 RK4 steps at 1 kHz; the numpy model costs tens of
microseconds per call on one plant, the compiled twin well under one. The equations are
``twip_sim.model.Model.deriv`` term by term, on the coefficients that Model precomputes
(``coefficients``); tests/test_sim_plant.py checks the twin against Model.deriv. The floor
contact is not part of the equations of motion: ``_floor`` (the impact, after each substep)
and ``_on_floor`` (the derivative while the floor holds the body) add it (docs/model.md).

Only ``_deriv`` and the two small floor helpers are inlined into their callers (numba's
``inline="always"``); the RK4 step, the floor impact and the per-plant period are compiled
functions of their own, with the RK4 scratch rows allocated once per call of ``advance``, not
per plant. Inlining all of them (until 2026-12-22) made numba compile for 17-19 s (``advance``)
and 30-38 s (``advance_parallel``) against 1-4 s now, for no one-plant speed and a sweep ~7 %
faster: at the commit that cut it, one plant's run 387-414x real time against 381-415x
inlined (``bench.offline_rtf``), the 1331-plant sweep 4.1-4.3 s against 3.8-4.1 s inlined
(docs/simulation.md, "Less inlining, a short compile").
"""
from __future__ import annotations

import math
import time
from typing import Callable, Optional

import numpy as np
from numba import njit, prange

PARALLEL_MIN = 64  # batches of at least this many plants run on every core (advance_parallel)
COEFFS = ("m11", "Ml", "m12c", "m22", "Mgl", "i33", "dI", "inv_r", "half_W", "W_r", "nKt",
          "nKe", "f", "nKt_d", "nKe_d", "f_d", "R", "inv_L", "h_rail")


def coefficients(model, n: int) -> np.ndarray:
    """(n, len(COEFFS)) array of a twip_sim.model.Model's coefficients (broadcast to n plants)."""
    return np.ascontiguousarray(np.stack(
        [np.broadcast_to(np.asarray(getattr(model, k), float), (n,)) for k in COEFFS], axis=1))


@njit(cache=True, fastmath=False, inline="always")
def _deriv(x, c, vl, vr, fp, ty, fe, he, out):
    m11, Ml, m12c, m22, Mgl = c[0], c[1], c[2], c[3], c[4]
    i33, dI, inv_r, half_W, W_r = c[5], c[6], c[7], c[8], c[9]
    nKt, nKe, f, nKt_d, nKe_d, f_d = c[10], c[11], c[12], c[13], c[14], c[15]
    R, inv_L, h_rail = c[16], c[17], c[18]
    psi, phi, v, dpsi, dphi, il, ir = x[1], x[2], x[3], x[4], x[5], x[6], x[7]
    sp, cp = math.sin(psi), math.cos(psi)
    w_c = v * inv_r - dpsi
    w_d = half_W * inv_r * dphi
    i_c, i_d = 0.5 * (il + ir), 0.5 * (ir - il)
    tau_c = nKt * i_c - f * w_c
    tau_d = nKt_d * i_d - f_d * w_d
    e_c, e_d = nKe * w_c, nKe_d * w_d
    m12 = Ml * cp - m12c
    r1 = Ml * sp * (dpsi ** 2 + dphi ** 2) + 2 * tau_c * inv_r + fp + fe
    r2 = (dI * sp * cp * dphi ** 2 + Mgl * sp - 2 * tau_c + cp * (fp * h_rail + fe * he))
    det = m11 * m22 - m12 * m12
    out[0] = v
    out[1] = dpsi
    out[2] = dphi
    out[3] = (m22 * r1 - m12 * r2) / det
    out[4] = (m11 * r2 - m12 * r1) / det
    i33x = i33 + dI * sp * sp
    out[5] = (ty + W_r * tau_d - 2 * dI * sp * cp * dpsi * dphi - Ml * sp * v * dphi) / i33x
    out[6] = (vl - R * il - (e_c - e_d)) * inv_L
    out[7] = (vr - R * ir - (e_c + e_d)) * inv_L
    out[8] = v * math.cos(phi)
    out[9] = v * math.sin(phi)


@njit(cache=True)
def deriv_one(x, c, vl, vr, fp, ty, fe, he):
    out = np.empty(10)
    _deriv(x, c, vl, vr, fp, ty, fe, he, out)
    return out


@njit(cache=True, inline="always")
def _m12_over_m11(x, c):
    """The pitch-forward coupling of the mass matrix, m12(psi) / m11 (as in ``_deriv``)."""
    return (c[1] * math.cos(x[1]) - c[2]) / c[0]


@njit(cache=True, inline="always")
def _on_floor(x, c, out):
    """The derivative with the body held by the floor (psi fixed): the floor's reaction acts
    on the pitch coordinate only, so the forward row of the mass matrix gives
    dv = r1 / m11 = dv_free + m12 / m11 * ddpsi_free."""
    out[3] += _m12_over_m11(x, c) * out[4]
    out[4] = 0.0
    out[1] = 0.0


@njit(cache=True)
def _rk4(x, c, vl, vr, fp, ty, fe, he, lo, hi, h, k1, k2, k3, k4, tmp):
    _deriv(x, c, vl, vr, fp, ty, fe, he, k1)
    # lying on the floor (put there by _floor, so dpsi = 0) with the pitch pushed into it
    held = (x[1] >= hi and x[4] >= 0.0 and k1[4] >= 0.0) or \
        (x[1] <= lo and x[4] <= 0.0 and k1[4] <= 0.0)
    if held:
        _on_floor(x, c, k1)
    for j in range(10):
        tmp[j] = x[j] + 0.5 * h * k1[j]
    _deriv(tmp, c, vl, vr, fp, ty, fe, he, k2)
    if held:
        _on_floor(tmp, c, k2)
    for j in range(10):
        tmp[j] = x[j] + 0.5 * h * k2[j]
    _deriv(tmp, c, vl, vr, fp, ty, fe, he, k3)
    if held:
        _on_floor(tmp, c, k3)
    for j in range(10):
        tmp[j] = x[j] + h * k3[j]
    _deriv(tmp, c, vl, vr, fp, ty, fe, he, k4)
    if held:
        _on_floor(tmp, c, k4)
    for j in range(10):
        x[j] = x[j] + h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])


@njit(cache=True)
def _floor(x, c, lo, hi):
    """Floor contact, arriving: the frame meets the floor at pitch state lo or hi.

    After each substep: a pitch past (or on) the floor is put on it, and a pitch rate into the
    floor is lost by an impulse on the pitch coordinate only (an inelastic stop), which keeps
    the generalized momentum of the forward motion, m11 v + m12(psi) dpsi. Lying there is
    ``_on_floor``'s (in ``_rk4``)."""
    side = 0.0
    if x[1] >= hi:
        x[1] = hi
        side = 1.0
    elif x[1] <= lo:
        x[1] = lo
        side = -1.0
    if side != 0.0 and side * x[4] > 0.0:
        x[3] += _m12_over_m11(x, c) * x[4]
        x[4] = 0.0


@njit(cache=True)
def _advance_one(x, c, u0l, u0r, u1l, u1r, fp, ty, fe, he, lo, hi, h, n_sub, t_switch, snap_at,
                 snap, w):
    k1, k2, k3, k4, tmp = w[0], w[1], w[2], w[3], w[4]
    if snap_at == 0:
        for j in range(10):
            snap[j] = x[j]
    for s in range(n_sub):
        t0 = s * h
        t1 = t0 + h
        if t_switch <= t0:
            _rk4(x, c, u1l, u1r, fp, ty, fe, he, lo, hi, h, k1, k2, k3, k4, tmp)
        elif t_switch >= t1:
            _rk4(x, c, u0l, u0r, fp, ty, fe, he, lo, hi, h, k1, k2, k3, k4, tmp)
        else:  # the command changes inside this substep: split it there
            _rk4(x, c, u0l, u0r, fp, ty, fe, he, lo, hi, t_switch - t0, k1, k2, k3, k4, tmp)
            _rk4(x, c, u1l, u1r, fp, ty, fe, he, lo, hi, t1 - t_switch, k1, k2, k3, k4, tmp)
        _floor(x, c, lo, hi)
        if s + 1 == snap_at:
            for j in range(10):
                snap[j] = x[j]


@njit(cache=True)
def advance(X, C, IN, LIM, h, n_sub, t_switch, snap_at, SNAP):
    """Integrate every plant i over one control period of n_sub RK4 steps of h seconds.

    IN[i] = (u0_l, u0_r, u1_l, u1_r, f_push, t_yaw, f_ext, h_ext): the previous command u0 holds
    until t_switch (s after the period start), u1 after it; forces are held over the period.
    LIM[i] = (lo, hi): the pitch states at which the body lies on the floor (``_floor``).
    SNAP[i] receives the state after substep ``snap_at`` (0 = at the start; -1 = none).
    """
    W = np.empty((X.shape[0], 5, 10))
    for i in range(X.shape[0]):
        u = IN[i]
        _advance_one(X[i], C[i], u[0], u[1], u[2], u[3], u[4], u[5], u[6], u[7], LIM[i, 0],
                     LIM[i, 1], h, n_sub, t_switch, snap_at, SNAP[i], W[i])


@njit(cache=True, parallel=True)
def advance_parallel(X, C, IN, LIM, h, n_sub, t_switch, snap_at, SNAP):
    """``advance`` with the plants spread over the CPU cores (large batches: the sweep)."""
    W = np.empty((X.shape[0], 5, 10))
    for i in prange(X.shape[0]):
        u = IN[i]
        _advance_one(X[i], C[i], u[0], u[1], u[2], u[3], u[4], u[5], u[6], u[7], LIM[i, 0],
                     LIM[i, 1], h, n_sub, t_switch, snap_at, SNAP[i], W[i])


def kernel(parallel: bool):
    """``advance_parallel`` or ``advance`` (the one choice PlantSimCore, ``load`` and
    ``is_cached`` make)."""
    return advance_parallel if parallel else advance


def uses_parallel(n_plants: int) -> bool:
    """Whether a batch of ``n_plants`` runs on ``advance_parallel`` (PlantSimCore's default, and
    what the sweep loads)."""
    return n_plants >= PARALLEL_MIN


def is_cached(parallel: bool = False):
    """Whether numba's on-disk cache holds a current compile of the kernel (its index exists and
    matches the source file's stamp): False means the next ``load`` compiles (1-4 s). None
    when it cannot tell (this reads numba's cache index through a private attribute; numba is
    pinned in requirements.txt)."""
    try:
        return bool(kernel(parallel)._cache._cache_file._load_index())
    except Exception:
        return None


def load(parallel: bool = False, announce: Optional[Callable[[], None]] = None) -> float:
    """Load a kernel now; the seconds it took. The first call in a new venv, or after this file
    changed, compiles it (here 1-3 s for ``advance``, 1-4 s for ``advance_parallel``; numba
    caches the result next to this file, keyed by its content), later processes load it in
    well under a second; ``announce()`` is called first when ``is_cached`` says it will compile.
    Callers that time a run call this first, so that the figure is the run's, not the
    compiler's (`twip bench`, `twip sweep`). One substep of two resting dummy plants with unit
    coefficients (the same argument types as PlantSimCore's calls, so the same compiled
    version)."""
    if announce is not None and is_cached(parallel) is False:
        announce()
    kern = kernel(parallel)
    n = 2
    X = np.zeros((n, 10))
    C = np.ones((n, len(COEFFS)))  # m12 = Ml - m12c = 0: the mass matrix's determinant is 1
    IN = np.zeros((n, 8))
    LIM = np.ascontiguousarray(np.tile([-1.0, 1.0], (n, 1)))
    t0 = time.perf_counter()
    kern(X, C, IN, LIM, 1e-3, 1, 0.0, -1, X.copy())
    return time.perf_counter() - t0


def main() -> None:
    """``python -m twip_sim._kernel`` (make setup): load plant_sim's kernel now, compiling it
    first when numba's cache lacks it, and say which."""
    took = load(parallel=False, announce=lambda: print(
        "compiling the plant kernel for plant_sim (a few seconds) ...", flush=True))
    print(f"plant kernel loaded in {took:.1f} s")


if __name__ == "__main__":
    main()
