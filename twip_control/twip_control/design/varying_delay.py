"""Stability when the computation delay varies from sample to sample (docs/design.md).

The graph applies each command when it arrives (plant_sim's realtime mode, the robot), so the
delay tau_k of sample k varies in [0, T]. Stability at each constant delay does not imply
stability of the time-varying loop; this module certifies it (numerically) for *every* delay
sequence in a range.

With the delay tau_k, the ZOH plant of design.discrete.zoh_delay_batch is

    x[k+1] = Phi x[k] + Gamma0(tau_k) u[k] + Gamma1(tau_k) u[k-1],   Gamma0 + Gamma1 = Gamma,

Gamma the full-period ZOH input matrix. Its state [x; u[k-1]] is the same for every tau, so a
closed loop of it is z[k+1] = M(tau_k) z[k] with

    M(tau) = M0 + a(tau) b^T,   a(tau) = Gamma1(tau) - Gamma1(tau0) (plant rows),
    b^T z = u[k-1] - u[k],

M0 = M(tau0) the loop at the middle of the range: a nominal loop with a rank-one time-varying
perturbation. As a feedback w = a(tau_k) q, q = b^T z. The small-gain theorem holds for any
time-varying operator, so with M0 stable (checked; else the bound is inf) the loop is
exponentially stable for every delay sequence in [lo, hi] if

    sup_w || b^T (e^{jwT} I - M0)^{-1} S ||  x  max_tau || S^{-1} a(tau) ||  <  1

for some invertible scaling S. Here S = U_r diag(d) on the r = 4 leading directions U_r of
a(tau) (its SVD over the delay grid), d found by a coordinate search (without it the bound is
~100 times worse: a(tau) is long along the motor-current direction, which the loop hardly feeds
back); what a(tau) has outside those directions (~1e-6 of it here) is added with the unscaled
gain (triangle inequality). Numerically, not symbolically: the sup over frequency is taken on
a grid, refined around its peak and evaluated at every pole angle of M0 (as every margin of twip
design is on a grid), the max over tau from ``n_tau`` samples with a slope margin
(``_curve_max``). The model is the linear loop (saturations inactive), and a delay outside
[lo, hi] even once (a missed deadline) is outside what it covers. Sufficient, not necessary: a
bound >= 1 proves nothing either way.
"""
from __future__ import annotations

import numpy as np

TAU_EPS = 1e-12  # a delay of 0 as the limit of the augmented form (Gamma1 -> 0)


def rank_one_structure(M_of_tau, n_plant: int, taus, tau0: float):
    """(M0 (P, N, N), a (P, len(taus), N), b (P, N)) with M(tau) = M0 + a(tau) b^T.

    M_of_tau(tau) -> (P, N, N): closed-loop matrices whose state starts with the plant's
    [x (n_plant); u[k-1]] (the augmented ZOH state), as design.cascade.closed_loop_matrices and
    design.discrete.closed_loop_matrix_batch build them. Raises ValueError if M(tau) - M0 is not
    of that rank-one form (then the loop does not have the structure above)."""
    M0 = np.asarray(M_of_tau(max(float(tau0), TAU_EPS)), float)
    Ms = np.stack([np.asarray(M_of_tau(max(float(t), TAU_EPS)), float) for t in taus], axis=1)
    n = int(n_plant)
    b = -M0[:, n, :].copy()           # row n of M is the command u[k] (it becomes u[k-1])
    b[:, n] += 1.0
    if np.any(np.abs(b[:, n]) < 1e-12):
        raise ValueError("varying delay: u[k-1] - u[k] does not involve u[k-1] (b[n] = 0)")
    dM = Ms - M0[:, None]
    a = dM[..., n] / b[:, None, n:n + 1]
    # per plant, relative to that plant's own change (and its M, for one whose M barely moves)
    resid = np.abs(dM - a[..., :, None] * b[:, None, None, :]).max(axis=(1, 2, 3))
    scale = np.maximum(np.abs(dM).max(axis=(1, 2, 3)), 1e-12 * np.abs(M0).max(axis=(1, 2)))
    bad = resid > 1e-8 * scale
    if np.any(bad):
        i = int(np.argmax(resid / scale))
        raise ValueError(f"varying delay: M(tau) - M(tau0) is not rank one in the command "
                         f"difference (plant {i}: residual {resid[i] / scale[i]:.1e} relative)")
    return M0, a, b


class _Resolvent:
    """b^T (z I - M0)^{-1} X by the eigen-decomposition of M0 (one per plant, any z)."""

    def __init__(self, M0, b):
        lam, V = np.linalg.eig(M0)
        self.lam, self.Vi = lam, np.linalg.inv(V)
        self.bV = np.einsum("pn,pnm->pm", b, V)

    def poles(self, z):
        """(P, W, N): b^T V / (z - lambda); z (W,) or (P, W)."""
        z = np.asarray(z)
        zz = z[None, :, None] if z.ndim == 1 else z[:, :, None]
        return self.bV[:, None, :] / (zz - self.lam[:, None, :])

    def times(self, z, X):
        """b^T (z I - M0)^{-1} X, X (P, N, r) -> (P, W, r)."""
        return self.poles(z) @ (self.Vi @ X)

    def norm_bound(self, z):
        """(P,) an upper bound of max over z of ||b^T (z I - M0)^{-1}|| (triangle inequality)."""
        rows = np.linalg.norm(self.Vi, axis=-1)                          # (P, N)
        return (np.abs(self.poles(z)) * rows[:, None, :]).sum(-1).max(-1)


def _bound(Q, C2, th):
    """sqrt(max_w Q d^2) * sqrt(max_tau C2 d^-2), d = e^th: the scaled small-gain product for
    Q = |GU|^2 (P, W, r) and C2 = |C|^2 (P, nt, r), th (P, K, r) -> (P, K)."""
    d2 = np.exp(2.0 * th)
    return np.sqrt(np.einsum("pwr,pkr->pkw", Q, d2).max(-1) *
                   np.einsum("ptr,pkr->pkt", C2, 1.0 / d2).max(-1))


def small_gain_bound(M0, a, b, dt: float, w=None, directions: int = 4):
    """Per plant (P,) the scaled small-gain product above (< 1: stable for every delay
    sequence whose perturbations a(tau) are the rows of ``a``, samples of a uniform delay grid),
    and the frequency (rad/s) of its peak. ``w``: the frequencies of the scaling search."""
    P, nt, N = a.shape
    wn = np.pi / dt
    if w is None:
        w = np.concatenate([np.logspace(-4, np.log10(wn), 120)[:-1], [wn]])
    U = np.linalg.svd(np.swapaxes(a, 1, 2))[0]                         # (P, N, N)
    r = min(int(directions), N)
    Ur = U[:, :, :r]
    C = a @ Ur                                                         # (P, nt, r)
    # what the r directions leave of a(tau), bounded with the unscaled gain (triangle inequality)
    rest = _curve_max(a - C @ np.swapaxes(Ur, 1, 2))
    res = _Resolvent(M0, b)
    Q = np.abs(res.times(np.exp(1j * w * dt), Ur)) ** 2
    C2 = np.abs(C) ** 2
    th = np.zeros((P, 1, r))
    offs = np.linspace(-2.0, 2.0, 9)
    for step in (2.0, 1.0, 0.5, 0.25, 0.125, 0.0625):
        for _ in range(2):
            for j in range(1, r):
                cand = np.repeat(th, len(offs), axis=1)                  # (P, K, r)
                cand[:, :, j] += step * offs
                th = cand[np.arange(P), np.argmin(_bound(Q, C2, cand), axis=1)][:, None]
    d = np.exp(th[:, 0])
    VX = res.Vi @ (Ur * d[:, None, :])                 # the scaled directions, once for all z

    def scaled(z):
        return np.linalg.norm(res.poles(z) @ VX, axis=-1)
    # final: a dense grid, refined around each plant's peak
    wf = np.concatenate([[0.0], np.logspace(-4, np.log10(wn), 800)[:-1], [wn]])
    zf = np.exp(1j * wf * dt)
    mag = scaled(zf)                                                   # (P, W)
    k = np.argmax(mag, axis=1)
    wl = np.linspace(wf[np.maximum(k - 1, 0)], wf[np.minimum(k + 1, len(wf) - 1)], 41).T
    ml = scaled(np.exp(1j * wl * dt))
    kl = np.argmax(ml, axis=1)
    ix = np.arange(P)
    peak = np.maximum(mag[ix, k], ml[ix, kl])
    at = np.where(ml[ix, kl] > mag[ix, k], wl[ix, kl], wf[k])
    # and at the angle of every pole of M0: a sharp resonance between grid points peaks there
    wp = np.abs(np.angle(res.lam)) / dt                                   # (P, N)
    mp = scaled(np.exp(1j * wp * dt))
    kp = np.argmax(mp, axis=1)
    at = np.where(mp[ix, kp] > peak, wp[ix, kp], at)
    peak = np.maximum(peak, mp[ix, kp])
    # max over the delay interval, not only its samples (_curve_max)
    gain_c = _curve_max(C / d[:, None, :])
    bound = peak * gain_c + res.norm_bound(zf) * rest
    # the small-gain theorem needs the nominal loop itself stable
    bound = np.where(np.max(np.abs(res.lam), axis=-1) < 1.0, bound, np.inf)
    return bound, at


def _curve_max(Y):
    """max ||y(tau)|| over the interval from samples Y (P, nt, r) of a smooth curve on a uniform
    grid: the largest sample plus the largest step between neighbours. Any tau is within half a
    step of a sample, so this allows the slope twice the largest chord slope (a(tau) is smooth:
    da/dtau = e^{A (T - tau)} B on the plant rows): a margin for curvature, not a proof of it."""
    return np.linalg.norm(Y, axis=-1).max(-1) + np.linalg.norm(np.diff(Y, axis=1), axis=-1).max(-1)


def varying_delay_check(M_of_tau, n_plant: int, lo: float, hi: float, dt: float,
                        n_tau: int = 41) -> dict:
    """Every delay sequence in [lo, hi] s (0 <= lo < hi <= dt): certified plants and the worst
    small-gain product (< 1 certifies)."""
    if not 0.0 <= lo < hi <= dt + 1e-15:
        raise ValueError(f"delay range [{lo!r}, {hi!r}] s: need 0 <= lo < hi <= T = {dt:g} s")
    taus = np.linspace(lo, hi, int(n_tau))
    M0, a, b = rank_one_structure(M_of_tau, n_plant, taus, 0.5 * (lo + hi))
    bound, at = small_gain_bound(M0, a, b, dt)
    i = int(np.argmax(bound))
    return {"delay_range_s": [float(lo), float(hi)], "plants": int(len(bound)),
            "certified": int(np.sum(bound < 1.0)), "all_certified": bool(np.all(bound < 1.0)),
            "worst_bound": float(bound[i]), "worst_plant_index": i,
            "worst_peak_rad_s": float(at[i]), "bound": bound}
