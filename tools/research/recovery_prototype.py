"""Research prototype, not part of the product: a full-state start-up recovery for position_hold.

docs/simulation.md ("Table 2 overshoots", "Second prototype") reports what it measured. It wraps
``CascadeCore.step`` of one offline run (``twip_sim.offline``): while the recovery is active it
computes V_psi itself (catch LQR on [psi, v, dpsi, V_psi(k-1)], a lean governor on the
momentum coordinates (Y, w), an estimate of the balance point), then hands over to the
delivered cascade. Three rounds are kept as presets: the first estimates the balance point with
a Kalman filter and governs with the lesser of a linear and a square-root switching curve; the
third adds a state observer under the LQR, the angular-momentum estimate and a proximate
time-optimal servo (``ptos``). Scalar only, not verified on the 1331 plants, not used by any node.

Run from the repository root with the dev PYTHONPATH (docs/running.md):

    python tools/research/recovery_prototype.py PRESET [--seeds N]

PRESET is one of PRESETS below; each prints the Table 2 metrics per seed. ``--delay S`` and
``--balance-point DEG`` change the plant's actuation delay and offset (the sensitivity figures);
``--plant KEY=VALUE`` changes a plant parameter (the grid corners; the recovery keeps the
nominal model); ``--checks`` prints the two model-side figures of the docs (catch-loop spectral radii by delay,
the momentum estimate on the plant's true states).
"""
import argparse
import math

import numpy as np
from scipy.linalg import expm, solve_discrete_are


def reduced(A, B):
    """Pitch-mode (s, psi, v, dpsi, i_c) -> (s, psi, v, dpsi) with the current quasi-static."""
    a4, b4, a44 = A[4, :4], B[4, 0], A[4, 4]
    Ar = A[:4, :4] - np.outer(A[:4, 4], a4) / a44
    Br = -(A[:4, 4] * b4) / a44
    return Ar, Br


def zoh_delay(Ar, Br, dt, tau):
    """ZOH discretization with an input delay tau < dt: x+ = Phi x + G0 u_k + G1 u_(k-1)."""
    n = Ar.shape[0]

    def blk(t):
        M = expm(np.block([[Ar, Br[:, None]], [np.zeros((1, n + 1))]]) * t)
        return M[:n, :n], M[:n, n]
    Phi, _ = blk(dt)
    Pa, Ga = blk(dt - tau)      # the new input over [tau, dt]
    _, Gb = blk(tau)            # the old input over [0, tau]
    return Phi, Ga, Pa @ Gb


def catch_lqr(As, Bs, dt, tau, q, r):
    """Discrete LQR gain on [psi, v, dpsi, u_(k-1)] (the delay carried by the last input)."""
    Phi, G0, G1 = zoh_delay(As, Bs, dt, tau)
    n = Phi.shape[0]
    Ad = np.zeros((n + 1, n + 1))
    Ad[:n, :n], Ad[:n, n] = Phi, G1
    Bd = np.zeros((n + 1, 1))
    Bd[:n, 0], Bd[n, 0] = G0, 1.0
    R = np.array([[r]])
    P = solve_discrete_are(Ad, Bd, np.diag(q), R)
    return -np.linalg.solve(R + Bd.T @ P @ Bd, Bd.T @ P @ Ad).ravel()


class MomentumEstimator:
    """Balance point from the angular momentum about the wheel contact, from rest at t = 0.

    Row 1 x r + row 2 of the pitch equations (twip_sim.model) cancels the motor torque:
    H = (m11 r + m12(psi_c)) v + (m12(psi_c) r + m22) dpsi obeys H' = Mgl sin psi_c - Ml sin psi_c
    dpsi v, psi_c = psi - b. Integrated once more, G = (m11 r - m12c) s + Ml int cos psi_c ds +
    Ml r sin psi_c + (m22 - m12c r) psi_c obeys G'' = H', so from rest (H(0) = 0):
    G(t) - G(0) = int int (Mgl - Ml dpsi v) sin psi_c. F0 + b F1 is the residual of that
    equation to first order in b, so b = -F0 / F1. Exact for the model with no hand or external
    force, no yaw rate, no slip and off the floor; the coefficients are the nominal plant's.
    The estimate is regularized towards 0 by ``prior_deg`` (sigma) against the noise of G:
    ``sigma_g`` plus ``age_spread`` times the pitch rate (the IMU's sample age). With ``q_deg``
    it is instead smoothed towards the last estimate (weight 1 / q^2 per sample; the returned
    sigma is then a heuristic, not the estimate's standard deviation: F0, F1 are cumulative).
    """

    def __init__(self, coeffs, dt, prior_deg=2.0, sigma_g=0.003, age_spread=0.0025, q_deg=None,
                 scalar_kf=False, t_gate=0.0):
        c = coeffs
        self.r, self.Ml, self.Mgl = c["r"], c["Ml"], c["Mgl"]
        self.c_s = c["m11"] * c["r"] - c["m12c"]
        self.c_psi = c["m22"] - c["m12c"] * c["r"]
        self.dt = dt
        self.prior = math.radians(prior_deg)
        self.sigma_g = sigma_g
        self.g_psi = (self.c_psi + self.Ml * self.r) * age_spread   # G error per rad/s of dpsi
        self.q = None if q_deg is None else math.radians(q_deg)
        self.scalar_kf, self.t_gate = scalar_kf, t_gate
        self.b = 0.0
        self.P = self.prior ** 2   # the scalar Kalman filter's variance of b
        self.k = None

    def step(self, psi, dpsi, s):
        """psi (IMU pitch, age-compensated), dpsi (gyro), s (path) -> (b, sigma_b)."""
        sp, cp = math.sin(psi), math.cos(psi)
        if self.k is None:
            self.k = 0
            self.psi0, self.s0, self.sp0, self.cp0 = psi, s, sp, cp
            self.prev = (psi, dpsi, s, sp, cp)
            self.A0 = self.A1 = self.I0 = self.I1 = self.J0 = self.J1 = 0.0
            return 0.0, self.prior
        dt, Ml, Mgl = self.dt, self.Ml, self.Mgl
        p0, d0, s0, sp0, cp0 = self.prev
        ds = s - s0
        cm, sm = math.cos(0.5 * (p0 + psi)), math.sin(0.5 * (p0 + psi))
        self.A0 += cm * ds                      # int cos psi ds
        self.A1 += sm * ds                      # int sin psi ds
        # int sin psi dt, int cos psi dt: Hermite with the gyro rates
        isin = dt * (sp0 + sp) / 2 + dt * dt / 12 * (cp0 * d0 - cp * dpsi)
        icos = dt * (cp0 + cp) / 2 - dt * dt / 12 * (sp0 * d0 - sp * dpsi)
        v_mean = ds / dt
        dI0 = Mgl * isin - Ml * v_mean * (cp0 - cp)      # sin part (b = 0)
        dI1 = Mgl * icos - Ml * v_mean * (sp - sp0)      # its derivative in -b
        self.J0 += dt * (self.I0 + 0.5 * dI0)
        self.J1 += dt * (self.I1 + 0.5 * dI1)
        self.I0 += dI0
        self.I1 += dI1
        self.prev = (psi, dpsi, s, sp, cp)
        F0 = (self.c_s * (s - self.s0) + Ml * self.A0 + Ml * self.r * (sp - self.sp0)
              + self.c_psi * (psi - self.psi0) - self.J0)
        F1 = Ml * self.A1 - Ml * self.r * (cp - self.cp0) + self.J1
        sg2 = self.sigma_g ** 2 + (self.g_psi * dpsi) ** 2
        if self.q is None:
            reg = sg2 / self.prior ** 2
            self.b = -F0 * F1 / (F1 * F1 + reg)
            return self.b, math.sqrt(sg2 / (F1 * F1 + reg))
        if self.scalar_kf:   # scalar Kalman filter on b: variance propagated, q per sample
            self.P += self.q ** 2
            self.k += 1
            if self.k * dt < self.t_gate:   # the catch: its integration errors are large
                return self.b, math.sqrt(self.P)
            r = sg2 / (F1 * F1)
            gain = self.P / (self.P + r)
            self.b += gain * (-F0 / F1 - self.b)
            self.P *= 1.0 - gain
            return self.b, math.sqrt(self.P)
        # smoother: this sample's F0 + b F1 = 0 (noise sg2) against the last estimate
        w_prev, w_meas = 1.0 / self.q ** 2, F1 * F1 / sg2
        self.b = (self.b * w_prev - F0 * F1 / sg2) / (w_prev + w_meas)
        return self.b, math.sqrt(sg2 / (F1 * F1 + sg2 * w_prev))


class StateObserver:
    """Kalman filter on the quasi-static pitch model [s, psi_c, v, dpsi] with the input delay.

    The IMU sample is 0 or 5 ms old (100 Hz output read at 40 Hz): measured as psi_c - age dpsi
    and dpsi - age ddpsi (the mean age) with a noise of ``age_spread`` times the rates, so the
    filter leans on the model while the pitch moves fast."""

    def __init__(self, Ar, Br, dt, tau, age=0.0025, age_spread=0.0025, sig_s=3e-4,
                 sig_psi=8e-4, sig_g=2e-3, q_v=0.05, q_dpsi=0.5):
        self.Phi, self.G0, self.G1 = zoh_delay(Ar, Br, dt, tau)
        self.a3, self.b3 = Ar[3].copy(), float(Br[3])
        self.age, self.spread = age, age_spread
        self.sig = (sig_s, sig_psi, sig_g)
        self.Q = np.diag([0.0, 0.0, q_v ** 2, q_dpsi ** 2]) * dt
        self.x = None

    def step(self, s_m, psi_c_m, dpsi_m, u1, u2, age=None):
        """Measurements of sample k and the inputs u_(k-1), u_(k-2) -> estimate at t_k."""
        if age is not None:
            self.age, self.spread = age, 0.0
        if self.x is None:
            self.x = np.array([s_m, psi_c_m, 0.0, dpsi_m])
            self.P = np.diag([1e-8, 1e-6, 1e-6, 1e-4])
            return self.x
        x = self.Phi @ self.x + self.G0 * u1 + self.G1 * u2
        P = self.Phi @ self.P @ self.Phi.T + self.Q
        acc = float(self.a3 @ x + self.b3 * u1)
        H = np.zeros((3, 4))
        H[0, 0] = 1.0
        H[1, 1], H[1, 3] = 1.0, -self.age
        H[2] = -self.age * self.a3
        H[2, 3] += 1.0
        y = np.array([s_m, psi_c_m, dpsi_m + self.age * self.b3 * u1])
        ss, sp, sg = self.sig
        R = np.diag([ss ** 2, sp ** 2 + (self.spread * x[3]) ** 2, sg ** 2 + (self.spread * acc) ** 2])
        S = H @ P @ H.T + R
        K = P @ H.T @ np.linalg.inv(S)
        self.x = x + K @ (y - H @ x)
        self.P = (np.eye(4) - K @ H) @ P
        return self.x


class Recovery:
    """Catch (LQR ``q``, ``r`` designed for delay ``tau``; after ``catch_s`` the gain of ``q2``,
    ``tau2``), lean governor (lean limits ``theta_f_deg`` forward, ``theta_b_deg`` braking; the
    forward limit is ``th_catch_deg`` for the first ``th_catch_s``; linear zone k1, k2; braking
    share ``alpha``; slew ``slew_dps``), balance-point Kalman filter (``b_given`` replaces its
    estimate: the feasibility check), hand-over when |Y|, |w|, |lean| stay below ``calm`` for
    ``calm_s`` or after ``max_s``. ``age``: IMU sample age compensated with the gyro rate."""

    def __init__(self, A, B, dt, tau=0.003, q=(1e4, 0.01, 3.0, 0.0), r=0.01,
                 theta_f_deg=0.9, theta_b_deg=2.0, k1=4.0, k2=3.6, alpha=0.8, age=0.0025,
                 vmax=5.0, q2=None, tau2=None, catch_s=0.5, vtc=0.1, th_catch_deg=0.9,
                 th_catch_s=0.3, ffv_gain=0.0, qbig=0.5, rw_sd=1.0, slew_dps=30.0,
                 b_given=None, calm=(0.003, 0.005, 0.3), calm_s=0.5, max_s=6.0,
                 coeffs=None, est="kf",
                 k_sigma=0.0, prior_deg=2.0, sigma_g=0.003, age_spread=0.0025,
                 q_deg=None, obs=False, obs_kw=None, ptos=False, scalar_kf=False,
                 t_gate=0.0, q_slow_deg=0.2):
        Ar, Br = reduced(A, B)
        self.lam = -A[2, 4] / A[3, 4]                 # w = v + lam dpsi: the torque cancels
        self.kappa = A[2, 1] + self.lam * A[3, 1]     # w' = kappa (psi - balance point)
        idx = [1, 2, 3]                               # psi, v, dpsi
        As, Bs = Ar[np.ix_(idx, idx)], Br[idx]
        self.K1 = catch_lqr(As, Bs, dt, tau, q, r)
        self.K2 = self.K1 if q2 is None else catch_lqr(As, Bs, dt, tau2 or tau, q2, r)
        self.catch_s = catch_s
        self.v_alpha = dt / (vtc + dt)   # speed low-pass factor for the back-EMF feed-forward
        self.th_catch, self.th_catch_s = math.radians(th_catch_deg), th_catch_s
        # steady lean: psi'' = 0 at psi = th, dpsi = 0, speed v:  a31 th + a32 v + b3 u = 0
        self.ff_psi, self.ff_v = -As[2, 0] / Bs[2], -As[2, 1] / Bs[2]
        self.dt, self.vmax = dt, vmax
        self.th_f, self.th_b = math.radians(theta_f_deg), math.radians(theta_b_deg)
        self.k1, self.k2, self.alpha, self.age = k1, k2, alpha, age
        self.calm, self.calm_s, self.max_s = calm, calm_s, max_s
        self.qbig, self.b_given, self.ffv_gain = qbig, b_given, ffv_gain
        self.rw_sd, self.slew = rw_sd, math.radians(slew_dps) * dt
        self.est, self.coeffs, self.k_sigma = est, coeffs, k_sigma
        self.prior_deg, self.sigma_g = prior_deg, sigma_g
        self.age_spread, self.q_deg, self.scalar_kf = age_spread, q_deg, scalar_kf
        self.t_gate, self.q_slow_deg = t_gate, q_slow_deg
        self.ptos = ptos
        self.use_obs, self.obs_kw, self.Ar, self.Br, self.tau = obs, obs_kw or {}, Ar, Br, tau
        if est not in ("kf", "momentum", "momentum_min"):
            raise ValueError(f"est={est!r}: expected 'kf', 'momentum' or 'momentum_min'")
        self.reset()

    def reset(self):
        self.active = True
        self.t_handover = None
        self.u_prev2 = 0.0
        if self.use_obs:
            self.obs = StateObserver(self.Ar, self.Br, self.dt, self.tau,
                                     **{k: v for k, v in self.obs_kw.items() if k != "age_known"})
        self.sigma_b = 0.0
        def mom(q_deg, scalar_kf):
            return MomentumEstimator(self.coeffs, self.dt, self.prior_deg, self.sigma_g,
                                     self.age_spread, q_deg, scalar_kf, self.t_gate)
        if self.est == "momentum_min":   # the lesser of the fast and the smoothed estimates
            self.mom_fast, self.mom_slow = mom(self.q_deg, True), mom(self.q_slow_deg, False)
        if self.est == "momentum":
            self.mom = mom(self.q_deg, self.scalar_kf)
        self.u_prev = 0.0
        self.t = 0.0
        self.calm_t = 0.0
        self.kf = None
        self.psi_prev = None
        self.th_prev = 0.0
        self.v_f = 0.0

    # ---- balance-point Kalman filter on (Z, w, b), Z = s + lam psi
    def _kf(self, psi, dpsi, v, s, u):
        dt, k, lam = self.dt, self.kappa, self.lam
        z = s + lam * psi
        wm = v + lam * dpsi
        if self.kf is None:
            x = np.array([z, 0.0, 0.0])
            P = np.diag([1e-6, 1e-6, math.radians(self.prior_deg) ** 2])
            self.kf = [x, P]
            self.psi_prev = psi
            return x
        x, P = self.kf
        p0 = self.psi_prev
        F = np.array([[1, dt, -k * dt * dt / 2], [0, 1, -k * dt], [0, 0, 1]])
        g = np.array([k * dt * dt * (2 * p0 + psi) / 6, k * dt * (p0 + psi) / 2, 0.0])
        x = F @ x + g
        big = abs(u) / self.vmax
        qw = (0.002 + self.qbig * big) ** 2 * dt   # model error while the torque is large
        Qn = np.diag([qw * dt * dt / 3, qw, (math.radians(0.01)) ** 2 * dt])
        P = F @ P @ F.T + Qn
        Hm = np.array([[1.0, 0, 0], [0, 1.0, 0]])
        rz = (0.0003) ** 2 + (lam * 0.0025 * abs(dpsi)) ** 2 + (lam * math.radians(0.04)) ** 2
        rw = self.rw_sd ** 2
        Rm = np.diag([rz, rw])
        yv = np.array([z, wm]) - Hm @ x
        S = Hm @ P @ Hm.T + Rm
        Kg = P @ Hm.T @ np.linalg.inv(S)
        x = x + Kg @ yv
        P = (np.eye(3) - Kg @ Hm) @ P
        self.kf = [x, P]
        self.psi_prev = psi
        return x

    def step(self, psi_m, dpsi_m, v, s):
        age_k = None   # the sample's true age (sim only: 100 Hz IMU ticks aligned with t = 0)
        if self.use_obs and self.obs_kw.get("age_known"):
            age_k = 0.005 if int(round(self.t / self.dt)) % 2 else 0.0
        psi = psi_m + (self.age if age_k is None else age_k) * dpsi_m
        if self.est == "momentum_min":
            bf, self.sigma_b = self.mom_fast.step(psi, dpsi_m, s)
            bs, _ = self.mom_slow.step(psi, dpsi_m, s)
            bm = min(bf, bs)
        if self.est == "momentum":
            bm, self.sigma_b = self.mom.step(psi, dpsi_m, s)
        if self.est in ("momentum", "momentum_min"):
            if self.kf is not None:   # the filter's b follows the momentum estimate
                x, P = self.kf
                x[2] = bm
                P[2, :] = P[:, 2] = 0.0
                P[2, 2] = 1e-12
        z, w, b = self._kf(psi, dpsi_m, v, s, self.u_prev)
        if self.est in ("momentum", "momentum_min"):
            b = bm
        if self.b_given is not None:
            b = math.radians(self.b_given)
        Y = z - self.lam * b          # s + lam (psi - b)
        if self.use_obs:
            xo = self.obs.step(s, psi_m - b, dpsi_m, self.u_prev, self.u_prev2, age_k)
            psi, dpsi_m = xo[1] + b, xo[3]
            v = xo[2]
        e = -Y
        if self.ptos:   # proximate time-optimal servo (Workman 1987): k1 = alpha k2^2 / 2,
            # so the ``k1`` parameter is not used
            a = self.kappa * self.th_b
            k1 = self.alpha * self.k2 ** 2 / 2
            if abs(e) <= a / k1:
                f = k1 / self.k2 * e
            else:
                f = math.copysign(math.sqrt(2 * self.alpha * a * abs(e)) - a / self.k2, e)
        else:
            ab = self.alpha * self.kappa * self.th_b
            lin = self.k1 / self.k2 * e
            sq = math.copysign(math.sqrt(2 * ab * abs(e)), e)
            f = lin if abs(lin) < abs(sq) else sq
        th = self.k2 * (f - w) / self.kappa
        thf = (self.th_catch if self.t < self.th_catch_s else self.th_f) - self.k_sigma * self.sigma_b
        th = min(max(th, -self.th_b), thf)
        th = min(max(th, self.th_prev - self.slew), self.th_prev + self.slew)
        self.th_prev = th
        self.theta_c, self.b_hat, self.Y, self.w = th, b, Y, w
        tgt = b + th
        self.v_f += (v - self.v_f) * self.v_alpha   # vtc = 0: alpha = 1, no filter
        ff = self.ff_psi * th + self.ffv_gain * self.ff_v * self.v_f
        # the LQR's speed gain is not used (speed 0 in its state): the governor owns the speed,
        # the back-EMF is in ff
        x = np.array([psi - tgt, 0.0, dpsi_m, self.u_prev - ff])
        K = self.K1 if self.t < self.catch_s else self.K2
        u = ff + float(K @ x)
        u = min(max(u, -self.vmax), self.vmax)
        self.u_prev2, self.u_prev = self.u_prev, u
        self.t += self.dt
        cy, cw, cth = self.calm
        if abs(Y) < cy and abs(w) < cw and abs(psi - b) < math.radians(cth):
            self.calm_t += self.dt
        else:
            self.calm_t = 0.0
        if self.calm_t >= self.calm_s or self.t >= self.max_s:
            self.active = False
            self.t_handover = self.t
        return u


def _model(params="paper"):
    from twip_bringup.cmd_design import pitch_mode_models
    from twip_sim.model import Model
    from twip_sim.params import load_plant_params
    pp = load_plant_params(params)
    A, B, _ = pitch_mode_models(pp)["position"]
    mdl = Model(pp)
    coeffs = {k: float(np.asarray(getattr(mdl, k))) for k in ("m11", "Ml", "m12c", "m22", "Mgl")}
    coeffs["r"] = 1.0 / float(np.asarray(mdl.inv_r))
    return A[0], B[0], coeffs


def catch_loop_radii(q, tau_design, delays, dt=0.025, r=0.01):
    """|eigenvalues| of the catch LQR's linear closed loop with the motor current, per constant
    delay (states psi, v, dpsi, i_c, u_(k-1); the speed gain unused, as in ``Recovery.step``)."""
    A, B, _ = _model()
    Ar, Br = reduced(A, B)
    idx = [1, 2, 3]
    K = catch_lqr(Ar[np.ix_(idx, idx)], Br[idx], dt, tau_design, q, r)
    full = [1, 2, 3, 4]
    Af, Bf = A[np.ix_(full, full)], B[full, 0]
    out = {}
    for tau in delays:
        Phi, G0, G1 = zoh_delay(Af, Bf, dt, tau)
        Ad = np.zeros((5, 5))
        Ad[:4, :4], Ad[:4, 4] = Phi, G1
        Bd = np.zeros(5)
        Bd[:4], Bd[4] = G0, 1.0
        Kf = np.array([K[0], 0.0, K[2], 0.0, K[3]])
        out[tau] = np.sort(np.abs(np.linalg.eigvals(Ad + np.outer(Bd, Kf))))
    return K, out


def momentum_on_truth(seed=0, times=(0.1, 0.2, 0.3, 0.5, 1.0)):
    """The balance point from the plant's true states of a ``high_then_gentle`` run (1 deg):
    MomentumEstimator, and the linear form b = (kappa int int psi - (Z - Z0)) / (kappa t^2 / 2),
    Z = s + lambda psi. Returns {t: (momentum deg, linear deg)}."""
    A, B, coeffs = _model()
    _, res, _ = run(seed, **PRESETS["high_then_gentle"])
    r, dt = res.rec, res.dt
    lam = -A[2, 4] / A[3, 4]
    kap = A[2, 1] + lam * A[3, 1]
    est = MomentumEstimator(coeffs, dt, age_spread=0.0)
    mom = [est.step(p, d, s)[0] for p, d, s in zip(r["psi"], r["dpsi"], r["p"])]
    t, psi = r["t"], r["psi"]
    i1 = np.concatenate([[0.0], np.cumsum((psi[1:] + psi[:-1]) / 2 * dt)])
    i2 = np.concatenate([[0.0], np.cumsum((i1[1:] + i1[:-1]) / 2 * dt)])
    z = r["p"] + lam * psi
    out = {}
    for tt in times:
        k = int(round(tt / dt))
        lin = (kap * i2[k] - (z[k] - z[0])) / (kap * t[k] ** 2 / 2)
        out[tt] = (math.degrees(mom[k]), math.degrees(lin))
    return out


def run(seed=0, bp=1.0, noise=None, sim=None, plant=None, **kw):
    """One position_hold run with the recovery; returns (metrics, offline.Result, recovery).
    ``plant``: overrides of the plant's parameters (the recovery keeps the nominal model's)."""
    from twip_control.cores.cascade import CascadeOutput
    from twip_sim import offline
    # the cascade the recovery hands over to, as every figure in docs/simulation.md was measured:
    # the delivered outer loops on the wheel speed (the delivered design until 2026-12-13),
    # without the balance loop's catch (2026-12-22; the recovery does the catch itself)
    _, control, _ = offline.parse_sets(offline.WHEEL_SPEED_LOOP +
                                       ("cascade.balance.catch_offset_deg=0.0",))
    sc, st, bpv = offline.build("position_hold", "paper", seed, bp, noise, sim_overrides=sim,
                                plant_overrides=plant, control_overrides=control)
    A, B, coeffs = _model()
    rec = Recovery(A, B, st.dt, coeffs=coeffs, **kw)
    cas, delivered = st.cascade, st.cascade.step

    def step(v_ff=0.0, e_p=0.0):
        od = cas._od
        if not rec.active:
            return delivered(v_ff, e_p)
        u = rec.step(od.pitch, od.pitch_rate, od.v, od.s)
        if not rec.active:  # hand-over: the velocity integrator starts at the estimate
            cas.velocity.integ = cas.velocity.psi_ref = rec.b_hat
            cas.velocity.v_f = None
            cas.balance.reset()
        cas._od = None
        return CascadeOutput(u, 0.0, 0.0, 0.0, od.s, od.v, od.v + cas.lever * od.pitch_rate)

    cas.step = step
    res = offline.run("position_hold", stack=(sc, st, bpv))
    return res.metrics, res, rec


HIGH_THEN_GENTLE = {"b_given": 1.0, "q2": [1000, 0.01, 3, 0], "tau2": 0.0055}
OBSERVER = {"obs": True, "ptos": True, "q2": [1000, 0.01, 3, 0], "tau2": 0.0055, "vtc": 0.0,
            "ffv_gain": 1.0, "alpha": 0.4, "k2": 4.0, "theta_b_deg": 3.0}
PRESETS = {
    # the high catch gain alone: Nyquist limit cycle from ~2 s (balance point given)
    "high_gain": {"b_given": 1.0},
    # the same with the IMU at 1000 Hz (no sample age) and noise off: calm
    "high_gain_imu1000": {"b_given": 1.0, "noise": False, "age": 0.0,
                          "sim": {"imu": {"output_rate_hz": 1000.0}}},
    # the gain designed for 5.5 ms only: calm, slower catch, larger roll-back
    "gentle_gain": {"b_given": 1.0, "q": [1000, 0.01, 3, 0], "tau": 0.0055},
    # high gain for 0.5 s, then the gentle one (balance point given)
    "high_then_gentle": HIGH_THEN_GENTLE,
    "high_then_gentle_catch065": dict(HIGH_THEN_GENTLE, th_catch_deg=0.65, theta_b_deg=3.0,
                                      alpha=0.9, k1=9, k2=5),
    "high_then_gentle_catch065_slow": dict(HIGH_THEN_GENTLE, th_catch_deg=0.65,
                                           theta_b_deg=3.0, alpha=0.9),
    # the balance point estimated by the Kalman filter (the allowed case)
    "estimated": {k: v for k, v in HIGH_THEN_GENTLE.items() if k != "b_given"},
    # third round: a state observer under the LQR (the IMU's sample age as noise), the
    # angular-momentum estimate of the balance point, a PTOS lean governor, the speed
    # feed-forward; the best of two random searches (140 configurations, worst case over
    # seeds 0-3; docs/simulation.md)
    "observer_given": dict(OBSERVER, b_given=1.0, theta_f_deg=0.9, slew_dps=30),
    "observer_estimated": dict(OBSERVER, est="momentum", theta_f_deg=0.85, th_catch_deg=0.9,
                               th_catch_s=0.5, k_sigma=1.0, q_deg=0.2, slew_dps=60,
                               catch_s=0.8),
    # fourth round: the momentum estimate through a scalar Kalman filter (variance propagated)
    "observer_estimated_kf": dict(OBSERVER, est="momentum", theta_f_deg=0.9, th_catch_deg=0.9,
                                  th_catch_s=0.5, scalar_kf=True, q_deg=0.05,
                                  age_spread=0.005, slew_dps=60, catch_s=0.8),
}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("preset", nargs="?", choices=sorted(PRESETS))
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--delay", type=float, help="plant actuation delay, s (default 0.003)")
    ap.add_argument("--balance-point", type=float, default=1.0, help="deg (default 1)")
    ap.add_argument("--checks", action="store_true", help="print the model-side figures")
    ap.add_argument("--plant", action="append", default=[], metavar="KEY=VALUE",
                    help="a plant parameter override, e.g. l=0.4 (repeatable; the grid corners)")
    a = ap.parse_args(argv)
    if a.checks:
        for q, tau in (((1e4, 0.01, 3.0, 0.0), 0.003), ((1e3, 0.01, 3.0, 0.0), 0.0055)):
            K, radii = catch_loop_radii(q, tau, (0.0, 0.003, 0.005, 0.008, 0.013, 0.018))
            print(f"catch LQR Q = diag{q}, designed for {tau * 1e3:g} ms: K = {np.round(K, 2)}")
            for d, z in radii.items():
                print(f"  delay {d * 1e3:4.1f} ms: |z| = {np.round(z, 3)}")
        for t, (mom, lin) in momentum_on_truth().items():
            print(f"true states, t = {t:.2f} s: momentum estimate {mom:.3f} deg, "
                  f"linear lambda form {lin:.3f} deg (truth 1)")
    if a.preset is None:
        if not a.checks:
            ap.error("a PRESET or --checks is needed")
        return
    kw = dict(PRESETS[a.preset])
    if a.delay is not None:
        kw["sim"] = dict(kw.get("sim", {}), actuation_delay_s=a.delay)
    plant = {}
    for item in a.plant:
        key, sep, value = item.partition("=")
        if not sep:
            ap.error(f"--plant {item!r}: expected KEY=VALUE")
        plant[key] = float(value)
    for seed in range(a.seeds):
        m, res, rec = run(seed, a.balance_point, plant=plant or None, **kw)
        p, q = m["psi"], m["position"]
        rb = 1000 * float(np.min(res.rec["p"]))
        print(f"seed {seed}: psi overshoot {_f(p['overshoot_deg'], 2)} deg, settling "
              f"{_f(p['settling_time_s'], 3)} s, psi MAE/RMSE {_f(p['mae_deg'], 3)} / "
              f"{_f(p['rmse_deg'], 3)} deg, P past hold {_f(q['overshoot_mm'], 1)} mm, P MAE/RMSE "
              f"{_f(q['mae_mm'], 1)} / {_f(q['rmse_mm'], 1)} mm, roll-back {rb:.0f} mm, "
              f"balanced {m['balanced']}")


def _f(x, digits):
    return "-" if x is None else f"{x:.{digits}f}"


if __name__ == "__main__":
    main()
