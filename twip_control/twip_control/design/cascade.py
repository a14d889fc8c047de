"""The multi-loop cascade of Sections 4-5 in discrete time: balance, velocity and position loops.

Linear analysis (saturations inactive) of the structure the control cores run
(twip_control.cores): every sample k, with the ZOH plant and the computation delay of
design.discrete,

    v_ref = C_p (p_ref - p)                       C_p = kp_p                         (Eq. 19)
    w = v + lambda dpsi                           the speed the velocity loop regulates
    v_f[k] = v_f[k-1] + alpha (w - v_f[k-1])      speed low-pass, alpha = T/(tc + T)
    psi_ref = kp_v e_v + I,  I[k+1] = I[k] + T ki_v e_v,  e_v = v_ref - v_f          (Eq. 15)
    V_psi = C_psi (psi_ref - psi)                 the delivered DiscreteLTI          (Sec. 3)

(the velocity PI integrates forward, as cores/velocity.py does; lambda is the cascade core's
``momentum_lever_m``, 0 = the wheel speed). The plant is the pitch mode of
the linearized model, x' = A x + B V_psi, with outputs [psi, v, p] (rad, m/s, m), passed in by
the caller (twip_bringup.cmd_design builds it from twip_sim), batched over plants.
"""
from __future__ import annotations

import numpy as np

from .discrete import loop_margins, spectral_radius_batch, zoh_delay_batch

LEVELS = ("balance", "velocity", "position")


def _discrete_plant(A, B, C, dt, tau):
    P, n, _ = A.shape
    D = np.zeros((P, C.shape[1], 1))
    return zoh_delay_batch(A, B, C, D, dt, tau)


def _alpha(dt: float, speed_filter_tc_s: float) -> float:
    """Coefficient of the velocity core's speed low-pass v_f += alpha (w - v_f) (1 = off)."""
    if not speed_filter_tc_s >= 0:
        raise ValueError(f"speed_filter_tc_s={speed_filter_tc_s!r}: must be >= 0")
    return dt / (speed_filter_tc_s + dt)


def _measured_speed(A, C, lever: float):
    """C with its speed row replaced by w = v + lever dpsi. psi is a state of the pitch mode, so
    dpsi = psi' is the psi row of C times A (the model has no feed-through)."""
    if not 0.0 <= lever < 2.0:
        raise ValueError(f"momentum_lever_m={lever!r}: must be in [0, 2) m")
    if lever == 0.0:
        return C
    C = np.array(C, dtype=float, copy=True)
    C[:, 1, :] += lever * (C[:, 0:1, :] @ A)[:, 0, :]
    return C


def _assemble(A, B, C, K, kp_v, ki_v, kp_p, level, tau, alpha, broken=None):
    """State matrix (P, N, N), input (P, N, 1) and output rows (P, 1, N) of the cascade up to
    ``level``, state z = [x_d; x_K; I; f] (f the speed filter's state, the velocity core's v_f).

    broken: None (closed loop), "velocity" (the loop opened at e_v = the injected input, output
    the filtered speed) or "position" (opened at the position error, output p).
    """
    dt = K.dt
    Ad, Bd, Cd, _ = _discrete_plant(A, B, C, dt, tau)
    P, nd, _ = Ad.shape
    nk = K.n
    Dk = K.D[0, 0]
    N = nd + nk + 2
    sx, sk, si, sf = slice(0, nd), slice(nd, nd + nk), nd + nk, nd + nk + 1

    def row():
        return np.zeros((P, 1, N))

    c_psi, c_v, c_p = row(), row(), row()
    c_psi[:, :, sx], c_v[:, :, sx], c_p[:, :, sx] = Cd[:, 0:1, :], Cd[:, 1:2, :], Cd[:, 2:3, :]
    v_used = alpha * c_v                                  # filtered speed the PI sees
    v_used[:, 0, sf] += 1.0 - alpha
    e_v, e_v_w = -v_used, 0.0
    if broken == "velocity":
        e_v, e_v_w = 0.0 * v_used, 1.0
    elif level == "position":
        if broken == "position":
            e_v_w = kp_p
        else:
            e_v = e_v - kp_p * c_p                        # v_ref = C_p (0 - p)
    e_psi, e_psi_w = kp_v * e_v - c_psi, kp_v * e_v_w
    e_psi[:, 0, si] += 1.0                                # psi_ref = kp e + I
    if level == "balance":
        e_psi, e_psi_w = -c_psi, 0.0                      # psi_ref = 0
    M = np.zeros((P, N, N))
    Bw = np.zeros((P, N, 1))
    u = Dk * e_psi
    u[:, 0, sk] += K.C[0]
    M[:, sx, :] = Ad @ np.eye(nd, N)[None] + Bd @ u
    Bw[:, sx] = Bd * Dk * e_psi_w
    M[:, sk, :] = K.A[None] @ np.eye(nk, N, nd)[None] + K.B[None] @ e_psi
    Bw[:, sk] = K.B[None] * e_psi_w
    if level != "balance":
        M[:, si, :] = dt * ki_v * e_v[:, 0]
        M[:, si, si] += 1.0
        Bw[:, si, 0] = dt * ki_v * e_v_w
        M[:, sf, :] = v_used[:, 0]                        # f[k+1] = filtered speed of sample k
    out = v_used if broken == "velocity" else c_p
    return M, Bw, out


def closed_loop_matrices(A, B, C, K, kp_v, ki_v, kp_p, level: str, tau: float,
                         speed_filter_tc_s: float = 0.0, momentum_lever_m: float = 0.0):
    """Closed-loop state matrices (P, N, N) of the cascade up to ``level``.

    A (P, n, n), B (P, n, 1), C (P, 3, n) rows [psi, v, p]; K the discrete balance controller.
    State [x_d; x_K; I; f] (the velocity PI's integrator and the speed low-pass, both inert for
    ``balance``: eigenvalues 0). For ``balance`` and ``velocity`` the position state must not be
    part of A (it would stay an integrator at z = 1): pass the reduced model (plant_for_level).
    """
    if level not in LEVELS:
        raise ValueError(f"level must be one of {LEVELS}, got {level!r}")
    alpha = _alpha(K.dt, speed_filter_tc_s)
    M, _, _ = _assemble(A, B, _measured_speed(A, C, momentum_lever_m), K, kp_v, ki_v, kp_p,
                        level, tau, alpha)
    if level == "balance":                                # drop the inert outer-loop states
        return M[:, :-2, :-2]
    return M


def outer_loop_response(A, B, C, K, kp_v, ki_v, kp_p, level: str, tau: float, w,
                        speed_filter_tc_s: float = 0.0, momentum_lever_m: float = 0.0):
    """Open-loop frequency response (P, F) of the outer loop ``level`` broken at its error.

    velocity: L_v = (v_f / e_v) with the balance loop closed (C_v included, v_f the low-passed
    speed), position: L_p = (p / e_p) with the velocity and balance loops closed (C_p included);
    negative-feedback convention (closed loop 1/(1 + L)).
    """
    if level not in ("velocity", "position"):
        raise ValueError(f"outer loop must be 'velocity' or 'position', got {level!r}")
    alpha = _alpha(K.dt, speed_filter_tc_s)
    M, Bw, Cw = _assemble(A, B, _measured_speed(A, C, momentum_lever_m), K, kp_v, ki_v, kp_p,
                          level, tau, alpha, broken=level)
    P, N, _ = M.shape
    z = np.exp(1j * np.asarray(w) * K.dt)
    Z = z[None, :, None, None] * np.eye(N)[None, None] - M[:, None]
    X = np.linalg.solve(Z, np.broadcast_to(Bw[:, None].astype(complex), (P, len(z), N, 1)))
    return (Cw[:, None] @ X)[..., 0, 0]


def cascade_check(models: dict, K, kp_v, ki_v, kp_p, taus, w=None, margins: bool = True,
                  speed_filter_tc_s: float = 0.0, momentum_lever_m: float = 0.0) -> dict:
    """Stability of each cascade level on every plant and delay, and outer-loop margins.

    models: {level: (A, B, C)} (the position level needs the model with p; the others the model
    without it). Returns per level {all_stable, unstable_count, max_spectral_radius} and for the
    outer loops (margins=True; costly on many plants) the worst gain/phase margins over plants
    and delays.
    """
    if w is None:
        wn = np.pi / K.dt
        w = np.concatenate([np.logspace(-3, np.log10(wn), 600)[:-1], [wn * (1 - 1e-6)]])
    out = {}
    for level in LEVELS:
        A, B, C = models[level]
        rho = np.stack([spectral_radius_batch(
            closed_loop_matrices(A, B, C, K, kp_v, ki_v, kp_p, level, t, speed_filter_tc_s,
                                 momentum_lever_m))
            for t in taus])
        res = {"all_stable": bool(np.all(rho < 1.0)),
               "unstable_count": int(np.sum(np.any(rho >= 1.0, axis=0))),
               "max_spectral_radius": float(np.max(rho))}
        if level != "balance" and margins:
            gm, pm, wc = [], [], []
            for t in taus:
                L = outer_loop_response(A, B, C, K, kp_v, ki_v, kp_p, level, t, w,
                                        speed_filter_tc_s, momentum_lever_m)
                m = loop_margins(L, w)
                gm.append(m["gain_margin_up"]); pm.append(m["phase_margin_deg"])
                wc.append(m["crossover_max_rad_s"])
            gm, pm, wc = np.stack(gm), np.stack(pm), np.stack(wc)
            res.update({"worst_gain_margin_db": float(20 * np.log10(np.min(gm))),
                        "worst_phase_margin_deg": float(np.min(pm)),
                        "crossover_rad_s_range": [float(np.nanmin(wc)), float(np.nanmax(wc))]})
        out[level] = res
    return out
