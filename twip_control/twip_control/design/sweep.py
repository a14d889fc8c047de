"""The 11^3 plant sweep of Section 3, batched: gaps to the nominal and discrete-loop checks.

Plants come in as polynomial coefficient arrays (num (P, k), den (P, n+1), highest power first),
which is what twip_sim.model.pitch_channel_coeffs / yaw_channel_coeffs return for a batch of
parameter sets; twip_control never imports twip_sim (the glue is twip_bringup.cmd_design).
"""
from __future__ import annotations

import sys
import time

import numpy as np

from .discrete import closed_loop_matrix_batch, spectral_radius_batch, zoh_delay_batch
from .gap import chordal_sup_batch, directed_gap, winding_ok_batch
from .lti import tf


def grid(sweep_cfg: dict) -> dict:
    """The parameter grid: arrays f_bw, l, M of length (sections+1)^3 (ij order, f_bw slowest)."""
    k = sweep_cfg["sections"] + 1
    axes = [np.linspace(*sweep_cfg[name], k) for name in ("f_bw", "l", "M")]
    F, L, M = np.meshgrid(*axes, indexing="ij")
    return {"f_bw": F.ravel(), "l": L.ravel(), "M": M.ravel()}


def _rows(x):
    return np.atleast_2d(np.asarray(x, dtype=float))


def shape_coeffs(num, den, weight_num, weight_den):
    """Coefficients of W G for rows of G and one weight W."""
    num, den = _rows(num), _rows(den)
    sn = np.stack([np.polymul(weight_num, r) for r in num])
    sd = np.stack([np.polymul(weight_den, r) for r in den])
    return sn, sd


def ss_batch(num, den):
    """Stacked state-space (A, B, C, D) of rows of strictly proper or proper SISO TFs (same n)."""
    num, den = _rows(num), _rows(den)
    A, B, C, D = [], [], [], []
    for i in range(max(len(num), len(den))):
        g = tf(num[min(i, len(num) - 1)], den[min(i, len(den) - 1)])
        A.append(g.A); B.append(g.B); C.append(g.C); D.append(g.D)
    return np.stack(A), np.stack(B), np.stack(C), np.stack(D)


def gap_sweep(nom_num, nom_den, num, den, exact: bool = True, tol: float = 1e-3,
              progress: str | None = None) -> dict:
    """nu-gap (all plants, vectorized) and gap (per plant) between the nominal and each plant.

    The gap is the directed gap delta->(nominal, P_i), started at the nu-gap lower bound; by
    Georgiou's theorem both directed gaps are equal when one is below 1, so one direction is the
    gap whenever the result is < 1.
    """
    num, den = _rows(num), _rows(den)
    P = len(den)
    nn = np.broadcast_to(_rows(nom_num), (P, _rows(nom_num).shape[1]))
    nd = np.broadcast_to(_rows(nom_den), (P, _rows(nom_den).shape[1]))
    ok = winding_ok_batch(nn, nd, num, den)
    kap = chordal_sup_batch(nn, nd, num, den)
    nu = np.where(ok, kap, 1.0)
    out = {"plants": P, "nugap": nu, "winding_ok": ok}
    if exact:
        g0 = tf(_rows(nom_num)[0], _rows(nom_den)[0])
        gaps = np.empty(P)
        t0 = time.perf_counter()
        for i in range(P):
            gaps[i] = directed_gap(g0, tf(num[i], den[i]), tol=tol, lower=float(nu[i]),
                                   tnorm=float(kap[i]))
            if progress and (i + 1) % 200 == 0:
                print(f"  {progress}: gap {i + 1}/{P} ({time.perf_counter() - t0:.1f} s)",
                      file=sys.stderr, flush=True)
        out["gap"] = np.maximum(gaps, nu)
    return out


def _eig_freqresp(A, B, C, D, z):
    """SISO responses of stacked systems at the points z (F,), by eigen-decomposition: (P, F)."""
    lam, V = np.linalg.eig(A)
    cr = (C.astype(complex) @ V)[:, 0, :]                         # (P, n)
    bl = np.linalg.solve(V, B.astype(complex))[:, :, 0]          # (P, n)
    r = cr * bl
    return np.einsum("pn,pfn->pf", r, 1.0 / (z[None, :, None] - lam[:, None, :])) + D[:, None, 0, 0]


def discrete_sweep(num, den, design, taus, w=None) -> dict:
    """Delivered discrete loop on every plant (rows of num/den) and every delay in taus.

    design: a delivered.LoopDesign (K_disc, its weight and Tustin constant). For each plant the
    continuous plant is ZOH-discretized with the computation delay (design.discrete), closed with
    K_disc in negative feedback, and checked: spectral radius, and margins of the discrete loop:
    b of the shaped discrete loop b(W_d G_d, Ks_d) (directly comparable to b_max and the gap),
    symmetric disk margin, gain margin factors and phase margin.
    """
    K = design.K_disc
    dt = K.dt
    A, B, C, D = ss_batch(num, den)
    P = A.shape[0]
    if w is None:
        wn = np.pi / dt
        w = np.concatenate([np.logspace(-3, np.log10(wn), 700)[:-1], [wn * (1 - 1e-6)]])
    z = np.exp(1j * w * dt)
    Kz = K.freqresp(w)[:, 0, 0]
    Wz = design.weight_disc_response(w)
    res = {"plants": P, "delays_s": list(map(float, taus))}
    rho_all, b_all, disk_all, gmu_all, pm_all = [], [], [], [], []
    for tau in taus:
        Ad, Bd, Cd, Dd = zoh_delay_batch(A, B, C, D, dt, float(tau))
        rho = spectral_radius_batch(closed_loop_matrix_batch(Ad, Bd, Cd, Dd, K))
        Gz = _eig_freqresp(Ad, Bd, Cd, Dd, z)
        L = Gz * Kz[None, :]
        with np.errstate(divide="ignore", invalid="ignore"):
            WG = Gz * Wz[None, :]
            Ks = Kz[None, :] / Wz[None, :]
            bpeak = np.sqrt(1 + np.abs(WG) ** 2) * np.sqrt(1 + np.abs(Ks) ** 2) / np.abs(1 + L)
            b = 1.0 / np.nanmax(bpeak, axis=1)
            S = 1 / (1 + L)
            disk = 2.0 / np.nanmax(np.abs(2 * S - 1), axis=1)   # 1 / max|(S - T)/2|, = S - 1/2
        stable = rho < 1.0
        b = np.where(stable, b, 0.0)
        disk = np.where(stable, disk, 0.0)
        gmu, pm = _gm_pm(L, w)
        rho_all.append(rho); b_all.append(b); disk_all.append(disk); gmu_all.append(gmu)
        pm_all.append(pm)
    rho = np.stack(rho_all); b = np.stack(b_all); disk = np.stack(disk_all)
    gmu = np.stack(gmu_all); pm = np.stack(pm_all)
    res.update({
        "all_stable": bool(np.all(rho < 1.0)),
        "unstable_count": int(np.sum(np.any(rho >= 1.0, axis=0))),
        "max_spectral_radius": float(np.max(rho)),
        "worst_margin": float(np.min(b)),            # b of the shaped discrete loop
        "worst_disk_margin": float(np.min(disk)),
        "worst_gain_margin_db": float(20 * np.log10(np.min(gmu))),
        "worst_phase_margin_deg": float(np.min(pm)),
        "worst_plant_index": int(np.unravel_index(np.argmin(b), b.shape)[1]),
        "worst_delay_s": float(taus[int(np.unravel_index(np.argmin(b), b.shape)[0])]),
        "nominal_margin": None,
        "spectral_radius": rho, "b": b,
        # the same worst cases for each delay on its own (row i of the stacked arrays)
        "by_delay": [{"delay_s": float(tau), "all_stable": bool(np.all(rho[i] < 1.0)),
                      "unstable_count": int(np.sum(rho[i] >= 1.0)),
                      "max_spectral_radius": float(np.max(rho[i])),
                      "worst_margin": float(np.min(b[i])),
                      "worst_disk_margin": float(np.min(disk[i])),
                      "worst_gain_margin_db": float(20 * np.log10(np.min(gmu[i]))),
                      "worst_phase_margin_deg": float(np.min(pm[i]))}
                     for i, tau in enumerate(taus)],
    })
    return res


def _gm_pm(L, w):
    """Upper gain-margin factor (nearest -180 deg crossing above 1) and smallest phase margin (deg)
    per row of L (P, F); inf when there is no crossing."""
    P = L.shape[0]
    im, re = L.imag, L.real
    cross = (np.sign(im[:, :-1]) != np.sign(im[:, 1:])) & (re[:, :-1] < 0)
    f = im[:, :-1] / np.where(im[:, :-1] - im[:, 1:] == 0, 1, im[:, :-1] - im[:, 1:])
    rx = re[:, :-1] + f * (re[:, 1:] - re[:, :-1])
    with np.errstate(divide="ignore"):
        g = np.where(cross, 1.0 / np.abs(rx), np.inf)
    g_up = np.where(g > 1, g, np.inf).min(axis=1)
    mag = np.abs(L)
    c = np.sign(mag[:, :-1] - 1) != np.sign(mag[:, 1:] - 1)
    # the phase at the crossing, interpolated in log |L| between the grid points around it
    # (the point left of it read the margins 0.06-0.45 deg high: 29.52 deg for 29.31 on a fine
    # grid, python-control's loop_margins 29.3)
    lm = np.log(np.maximum(mag, 1e-300))
    frac = np.clip(lm[:, :-1] / np.where(lm[:, :-1] == lm[:, 1:], 1.0,
                                         lm[:, :-1] - lm[:, 1:]), 0.0, 1.0)
    ph0 = np.angle(L[:, :-1])
    dph = np.angle(L[:, 1:] / np.where(L[:, :-1] == 0, 1.0, L[:, :-1]))  # unwrapped step
    ph = ph0 + frac * dph
    pm = np.where(c, 180.0 - np.abs(np.degrees(np.angle(np.exp(1j * ph)))), np.inf).min(axis=1)
    return g_up, pm
