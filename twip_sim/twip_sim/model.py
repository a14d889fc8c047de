"""Nonlinear TWIP dynamics with two geared DC motors (Lagrange; derivation in docs/model.md).

Conventions (REP 103, base_link: x forward, y left, z up):
- pitch ``psi`` > 0 leans the body forward (rotation about +y); the wheels' rolling angles are
  positive about +y too, so a wheel rolling forward turns positively;
- yaw ``phi`` > 0 is counter-clockwise seen from above (about +z);
- a positive motor voltage drives its wheel forward relative to the body.
These are the paper's signs as well: they reproduce Eq. (3) G_s = -9106 s / (...) and
Eq. (29) G_phi = -2.117e4 / (...) including the sign (``pitch_channel``/``yaw_channel``).

State vector (index constants below), all SI:
  S     path length travelled by the axle centre (m)      = r (theta_l + theta_r) / 2
  PSI   pitch (rad)
  PHI   yaw (rad)                                          = r (theta_r - theta_l) / W
  V     forward speed ds/dt (m/s)
  DPSI  pitch rate (rad/s)
  DPHI  yaw rate (rad/s)
  I_L, I_R   motor currents (A)
  X, Y  planar position of the axle centre in the odom frame (m), integrated along the heading
On flat ground without slip the wheel rolling angles follow from S and PHI (``outputs``).

Inputs: motor voltages v_left, v_right (V); ``f_push``: the user's horizontal push on the
handrail (F_l + F_r, N, forward positive) at ``h_handrail`` along the body axis; ``t_yaw``: the
yaw torque of the grip forces, (F_r - F_l) d (N m, Eq. 33, counter-clockwise positive);
``f_ext`` at height ``h_ext``: any other horizontal push on the body (fault tests).

Every function takes one state (shape (10,)) or a batch (N, 10); parameters may be scalars or
arrays of shape (N,). Numpy only, no loops over plants.
"""
from __future__ import annotations

import numpy as np

from .params import PlantParams

S, PSI, PHI, V, DPSI, DPHI, I_L, I_R, X, Y = range(10)
N_STATES = 10
STATE_NAMES = ("s", "psi", "phi", "v", "dpsi", "dphi", "i_l", "i_r", "x", "y")
INPUT_NAMES = ("v_left", "v_right")


class Model:
    """Coefficients of the equations of motion precomputed from one (batched) PlantParams."""

    def __init__(self, p: PlantParams):
        self.p = p
        a = {k: np.asarray(v, dtype=float) for k, v in p.as_dict().items()}
        n2Jm = a["n1"] ** 2 * a["J_m"]
        r, W, M, l = a["r"], a["W"], a["M"], a["l"]
        # Mass matrix of (v, psi) [[m11, m12 cos-part], [., m22]]; Eq. (2) terms.
        self.m11 = M + 2 * a["m"] + 2 * (a["J_w"] + n2Jm) / r ** 2
        self.Ml = M * l
        self.m12c = 2 * n2Jm / r
        self.m22 = M * l ** 2 + a["J_psi"] + 2 * n2Jm
        self.Mgl = M * a["g"] * l
        # Yaw inertia at upright, and the pitch-dependent part (Ml^2 + J_roll - J_phi) sin^2 psi.
        self.i33 = a["J_phi"] + a["m"] * W ** 2 / 2 + W ** 2 / (2 * r ** 2) * (a["J_w"] + n2Jm)
        self.dI = M * l ** 2 + a["J_roll"] - a["J_phi"]
        self.inv_r = 1.0 / r
        self.half_W = W / 2
        self.W_r = W / r
        # Motor/gear constants of the common (sum) and differential (yaw) modes.
        self.nKt, self.nKe, self.f = a["n1"] * a["K_t"], a["n1"] * a["K_e"], a["f_bw"]
        self.nKt_d, self.nKe_d = a["n1"] * a["K_t_yaw"], a["n1"] * a["K_e_yaw"]
        self.f_d = a["f_bw_yaw"]
        self.R, self.inv_L = a["R"], 1.0 / a["L"]
        self.h_rail = a["h_handrail"]

    def deriv(self, x, v_left, v_right, f_push=0.0, t_yaw=0.0, f_ext=0.0, h_ext=0.0):
        """dx/dt for state(s) x (shape (10,) or (N, 10))."""
        x = np.asarray(x, dtype=float)
        psi, phi, v = x[..., PSI], x[..., PHI], x[..., V]
        dpsi, dphi, il, ir = x[..., DPSI], x[..., DPHI], x[..., I_L], x[..., I_R]
        sp, cp = np.sin(psi), np.cos(psi)
        # Wheel rates relative to the body: common mode and differential mode.
        w_c = v * self.inv_r - dpsi
        w_d = self.half_W * self.inv_r * dphi
        i_c, i_d = 0.5 * (il + ir), 0.5 * (ir - il)
        tau_c = self.nKt * i_c - self.f * w_c        # per-wheel common torque on the wheel
        tau_d = self.nKt_d * i_d - self.f_d * w_d    # per-wheel differential torque
        e_c, e_d = self.nKe * w_c, self.nKe_d * w_d  # back-EMF, common and differential
        # Forward and pitch equations: [[m11, m12], [m12, m22]] [dv, ddpsi] = [r1, r2].
        m12 = self.Ml * cp - self.m12c
        r1 = self.Ml * sp * (dpsi ** 2 + dphi ** 2) + 2 * tau_c * self.inv_r + f_push + f_ext
        r2 = (self.dI * sp * cp * dphi ** 2 + self.Mgl * sp - 2 * tau_c
              + cp * (f_push * self.h_rail + f_ext * h_ext))
        det = self.m11 * self.m22 - m12 * m12
        dv = (self.m22 * r1 - m12 * r2) / det
        ddpsi = (self.m11 * r2 - m12 * r1) / det
        # Yaw equation.
        i33 = self.i33 + self.dI * sp * sp
        ddphi = (t_yaw + self.W_r * tau_d - 2 * self.dI * sp * cp * dpsi * dphi
                 - self.Ml * sp * v * dphi) / i33
        out = np.empty(np.broadcast_shapes(x.shape, np.shape(dv) + (N_STATES,)))
        out[..., S], out[..., PSI], out[..., PHI] = v, dpsi, dphi
        out[..., V], out[..., DPSI], out[..., DPHI] = dv, ddpsi, ddphi
        out[..., I_L] = (v_left - self.R * il - (e_c - e_d)) * self.inv_L
        out[..., I_R] = (v_right - self.R * ir - (e_c + e_d)) * self.inv_L
        out[..., X] = v * np.cos(phi)
        out[..., Y] = v * np.sin(phi)
        return out

    def energy(self, x):
        """Mechanical energy T + V (J): conserved without friction and motor torque (a test)."""
        x = np.asarray(x, dtype=float)
        psi, v, dpsi, dphi = x[..., PSI], x[..., V], x[..., DPSI], x[..., DPHI]
        sp, cp = np.sin(psi), np.cos(psi)
        m12 = self.Ml * cp - self.m12c
        i33 = self.i33 + self.dI * sp * sp
        T = 0.5 * (self.m11 * v ** 2 + 2 * m12 * v * dpsi + self.m22 * dpsi ** 2 + i33 * dphi ** 2)
        return T + self.Mgl * cp


def derivatives(params: PlantParams, x, v_left, v_right, f_push=0.0, t_yaw=0.0,
                f_ext=0.0, h_ext=0.0):
    """dx/dt; convenience wrapper (build a ``Model`` once when calling it in a loop)."""
    return Model(params).deriv(x, v_left, v_right, f_push, t_yaw, f_ext, h_ext)


def upright_state(batch: int | None = None, psi0: float = 0.0) -> np.ndarray:
    """The upright equilibrium (optionally tilted by psi0), shape (10,) or (batch, 10)."""
    x = np.zeros(N_STATES if batch is None else (batch, N_STATES))
    x[..., PSI] = psi0
    return x


def outputs(params: PlantParams, x) -> dict:
    """Measurable and derived quantities of state(s) x.

    ``theta_l``/``theta_r`` are the wheels' rolling angles (w.r.t. the vertical, zero at start);
    ``enc_l``/``enc_r`` = theta - psi are the wheel angles relative to the body, what absolute
    encoders on the wheel (output) shafts mounted on the body measure (the motor shaft turns
    n1 times as far); ``denc_*`` their rates.
    """
    x = np.asarray(x, dtype=float)
    r, W = np.asarray(params.r, float), np.asarray(params.W, float)
    s, phi, psi = x[..., S], x[..., PHI], x[..., PSI]
    v, dphi, dpsi = x[..., V], x[..., DPHI], x[..., DPSI]
    th_l, th_r = (s - W / 2 * phi) / r, (s + W / 2 * phi) / r
    dth_l, dth_r = (v - W / 2 * dphi) / r, (v + W / 2 * dphi) / r
    return {
        "psi": psi, "dpsi": dpsi, "phi": phi, "dphi": dphi, "s": s, "v": v,
        "theta_l": th_l, "theta_r": th_r, "dtheta_l": dth_l, "dtheta_r": dth_r,
        "enc_l": th_l - psi, "enc_r": th_r - psi, "denc_l": dth_l - dpsi, "denc_r": dth_r - dpsi,
        "x": x[..., X], "y": x[..., Y], "i_l": x[..., I_L], "i_r": x[..., I_R],
    }


# --------------------------------------------------------------------------- linearization

def jacobians(params: PlantParams, x0=None, eps: float = 1e-6):
    """A (.., 10, 10) and B (.., 10, 2) at x0 (default upright), central differences, batched."""
    mdl = Model(params)
    n = params.batch_size()
    if x0 is None:
        x0 = upright_state(n)
    x0 = np.asarray(x0, dtype=float)
    lead = x0.shape[:-1]
    A = np.empty(lead + (N_STATES, N_STATES))
    B = np.empty(lead + (N_STATES, 2))
    for j in range(N_STATES):
        dx = np.zeros(N_STATES)
        dx[j] = eps
        A[..., :, j] = (mdl.deriv(x0 + dx, 0.0, 0.0) - mdl.deriv(x0 - dx, 0.0, 0.0)) / (2 * eps)
    for j in range(2):
        u = np.zeros(2)
        u[j] = 1.0
        B[..., :, j] = mdl.deriv(x0, u[0], u[1]) - mdl.deriv(x0, 0.0, 0.0)  # exactly linear in u
    return A, B


def linearize(params: PlantParams):
    """control.StateSpace at the upright equilibrium; inputs [V_l, V_r], outputs = all states."""
    import control
    A, B = jacobians(params)
    if A.ndim != 2:
        raise ValueError("linearize takes one plant (scalar parameters); use jacobians() for a batch")
    return control.ss(A, B, np.eye(N_STATES), np.zeros((N_STATES, 2)),
                      inputs=list(INPUT_NAMES), outputs=list(STATE_NAMES),
                      states=list(STATE_NAMES))


def pitch_channel_coeffs(params: PlantParams):
    """Closed-form psi/V_psi (mixer V_l = V_r = V_psi / 2): (num, den), descending powers.

    num has shape (..., 2) = [b1, 0] (zero at s = 0), den (..., 5) monic; batched over plants.
    Derived from the linearized equations of ``Model`` (docs/model.md, "Pitch channel").
    """
    m = Model(params)
    r = 1.0 / m.inv_r
    m12 = m.Ml - m.m12c
    a = m.m11 * m.m22 - m12 ** 2
    b = m.m11 * m.Mgl
    c = m.m22 / r ** 2 + 2 * m12 / r + m.m11
    e = m.Mgl / r ** 2
    k = m.m11 + m12 / r
    L = 1.0 / m.inv_L
    R, f, kk = m.R, m.f, 2 * m.nKt * m.nKe
    d4 = L * a
    d3 = R * a + 2 * L * f * c
    d2 = 2 * R * f * c - L * b + kk * c
    d1 = -R * b - 2 * L * f * e
    d0 = -(2 * R * f + kk) * e
    b1 = -m.nKt * k
    den = np.stack(np.broadcast_arrays(d4, d3, d2, d1, d0), axis=-1) / d4[..., None]
    num = np.stack(np.broadcast_arrays(b1, 0.0 * b1), axis=-1) / d4[..., None]
    return num, den


def momentum_speed_coeffs(params: PlantParams):
    """(lambda, kappa) of the momentum speed w = v + lambda dpsi at psi = 0 (batched).

    r (M1) + (M2): the wheel torques, and with them the motor current, back-EMF and friction,
    cancel, leaving (m11 r + m12) v' + (m12 r + m22) psi'' = M g l sin psi + pushes. Divided by
    (m11 r + m12): w' = kappa sin psi, lambda = (m12 r + m22) / (m11 r + m12), kappa = M g l /
    (m11 r + m12) (docs/model.md, "The momentum speed"). config/control.yaml carries the paper
    set's values as cascade.momentum_lever_m and cascade.pitch_to_accel_mps2.
    """
    m = Model(params)
    r = 1.0 / m.inv_r
    m12 = m.Ml - m.m12c
    den = m.m11 * r + m12
    return (m12 * r + m.m22) / den, m.Mgl / den


def yaw_channel_coeffs(params: PlantParams):
    """Closed-form phi/V_phi (mixer V_l = +V_phi/2, V_r = -V_phi/2): (num (..., 1), den (..., 4))."""
    m = Model(params)
    L = 1.0 / m.inv_L
    q = m.half_W * m.inv_r            # W / (2 r)
    fd = 2 * q ** 2 * m.f_d           # W^2 f / (2 r^2)
    d3 = L * m.i33
    d2 = m.R * m.i33 + L * fd
    d1 = m.R * fd + 2 * q ** 2 * m.nKt_d * m.nKe_d
    g0 = -q * m.nKt_d
    den = np.stack(np.broadcast_arrays(d3, d2, d1, 0.0 * d1), axis=-1) / d3[..., None]
    num = (g0 / d3)[..., None]
    return num, den


def _tf(num, den):
    import control
    if np.ndim(den) != 1:
        raise ValueError("one plant expected (scalar parameters); use *_channel_coeffs for a batch")
    return control.tf(np.trim_zeros(np.asarray(num), "f") if np.any(num) else [0.0], den)


def pitch_channel(params: PlantParams):
    """G_psi = psi / V_psi (control.TransferFunction, minimal): Eq. (3)'s form and sign."""
    return _tf(*pitch_channel_coeffs(params))


def yaw_channel(params: PlantParams):
    """G_phi = phi / V_phi (control.TransferFunction, minimal): Eq. (29)'s form and sign."""
    return _tf(*yaw_channel_coeffs(params))


def mixer(v_psi, v_phi):
    """(V_l, V_r) from (V_psi, V_phi), Section 5 (D11 = D21 = 0.5, D12 = -D22 = -0.5)."""
    return 0.5 * v_psi + 0.5 * v_phi, 0.5 * v_psi - 0.5 * v_phi
