"""Research prototype, not part of the product: a full-state start-up recovery for position_hold.

docs/simulation.md ("Table 2 overshoots", "Second prototype") reports what it measured. It wraps
``CascadeCore.step`` of one offline run (``twip_sim.offline``): while the recovery is active it
computes V_psi itself (catch LQR on [psi, v, dpsi, V_psi(k-1)], a PTOS lean governor on the
momentum coordinates (Y, w), a Kalman filter for the balance point), then hands over to the
delivered cascade. Scalar only, not verified on the 1331 plants, not used by any node.

Run from the repository root with the dev PYTHONPATH (docs/running.md):

    python tools/research/recovery_prototype.py PRESET [--seeds N]

PRESET is one of PRESETS below; each prints the Table 2 metrics per seed.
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
                 b_given=None, calm=(0.003, 0.005, 0.3), calm_s=0.5, max_s=6.0):
        Ar, Br = reduced(A, B)
        self.lam = -A[2, 4] / A[3, 4]                 # w = v + lam dpsi: the torque cancels
        self.kappa = A[2, 1] + self.lam * A[3, 1]     # w' = kappa (psi - balance point)
        idx = [1, 2, 3]                               # psi, v, dpsi
        As, Bs = Ar[np.ix_(idx, idx)], Br[idx]
        self.K1 = catch_lqr(As, Bs, dt, tau, q, r)
        self.K2 = self.K1 if q2 is None else catch_lqr(As, Bs, dt, tau2 or tau, q2, r)
        self.catch_s = catch_s
        self.vtc = vtc
        self.th_catch, self.th_catch_s = math.radians(th_catch_deg), th_catch_s
        # steady lean: psi'' = 0 at psi = th, dpsi = 0, speed v:  a31 th + a32 v + b3 u = 0
        self.ff_psi, self.ff_v = -As[2, 0] / Bs[2], -As[2, 1] / Bs[2]
        self.dt, self.vmax = dt, vmax
        self.th_f, self.th_b = math.radians(theta_f_deg), math.radians(theta_b_deg)
        self.k1, self.k2, self.alpha, self.age = k1, k2, alpha, age
        self.calm, self.calm_s, self.max_s = calm, calm_s, max_s
        self.qbig, self.b_given, self.ffv_gain = qbig, b_given, ffv_gain
        self.rw_sd, self.slew = rw_sd, math.radians(slew_dps) * dt
        self.reset()

    def reset(self):
        self.active = True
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
            P = np.diag([1e-6, 1e-6, math.radians(2.0) ** 2])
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
        psi = psi_m + self.age * dpsi_m
        z, w, b = self._kf(psi, dpsi_m, v, s, self.u_prev)
        if self.b_given is not None:
            b = math.radians(self.b_given)
        Y = z - self.lam * b          # s + lam (psi - b)
        e = -Y
        ab = self.alpha * self.kappa * self.th_b
        lin = self.k1 / self.k2 * e
        sq = math.copysign(math.sqrt(2 * ab * abs(e)), e)
        f = lin if abs(lin) < abs(sq) else sq
        th = self.k2 * (f - w) / self.kappa
        thf = self.th_catch if self.t < self.th_catch_s else self.th_f
        th = min(max(th, -self.th_b), thf)
        th = min(max(th, self.th_prev - self.slew), self.th_prev + self.slew)
        self.th_prev = th
        self.theta_c, self.b_hat, self.Y, self.w = th, b, Y, w
        tgt = b + th
        self.v_f += (v - self.v_f) * self.dt / (self.vtc + self.dt)
        ff = self.ff_psi * th + self.ffv_gain * self.ff_v * self.v_f
        x = np.array([psi - tgt, 0.0, dpsi_m, self.u_prev - ff])
        K = self.K1 if self.t < self.catch_s else self.K2
        u = ff + float(K @ x)
        u = min(max(u, -self.vmax), self.vmax)
        self.u_prev = u
        self.t += self.dt
        cy, cw, cth = self.calm
        if abs(Y) < cy and abs(w) < cw and abs(psi - b) < math.radians(cth):
            self.calm_t += self.dt
        else:
            self.calm_t = 0.0
        if self.calm_t >= self.calm_s or self.t >= self.max_s:
            self.active = False
        return u


def run(seed=0, bp=1.0, noise=None, sim=None, **kw):
    """One position_hold run with the recovery; returns (metrics, offline.Result, recovery)."""
    from twip_bringup.cmd_design import pitch_mode_models
    from twip_control.cores.cascade import CascadeOutput
    from twip_sim import offline
    from twip_sim.params import load_plant_params
    sc, st, bpv = offline.build("position_hold", "paper", seed, bp, noise, sim_overrides=sim)
    A, B, _ = pitch_mode_models(load_plant_params("paper"))["position"]
    rec = Recovery(A[0], B[0], st.dt, **kw)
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
        return CascadeOutput(u, 0.0, 0.0, 0.0, od.s, od.v)

    cas.step = step
    res = offline.run("position_hold", stack=(sc, st, bpv))
    return res.metrics, res, rec


HIGH_THEN_GENTLE = {"b_given": 1.0, "q2": [1000, 0.01, 3, 0], "tau2": 0.0055}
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
}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("preset", choices=sorted(PRESETS))
    ap.add_argument("--seeds", type=int, default=5)
    a = ap.parse_args(argv)
    for seed in range(a.seeds):
        m, res, rec = run(seed, **PRESETS[a.preset])
        p, q = m["psi"], m["position"]
        rb = 1000 * float(np.min(res.rec["p"]))
        print(f"seed {seed}: psi overshoot {_f(p['overshoot_deg'], 2)} deg, settling "
              f"{_f(p['settling_time_s'], 3)} s, psi MAE/RMSE {_f(p['mae_deg'], 3)} / "
              f"{_f(p['rmse_deg'], 3)} deg, P past hold {_f(q['overshoot_mm'], 1)} mm, P MAE/RMSE "
              f"{_f(q['mae_mm'], 1)} / {_f(q['rmse_mm'], 1)} mm, roll-back {rb:.0f} mm")


def _f(x, digits):
    return "-" if x is None else f"{x:.{digits}f}"

if __name__ == "__main__":
    main()
