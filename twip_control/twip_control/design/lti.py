"""Minimal state-space objects and operations for the design toolkit.

Why not python-control: the sweeps evaluate thousands of plants on frequency grids and the
toolkit needs raw (A, B, C, D) arrays for Riccati equations, batched eigenvalues and batched
frequency responses; a frozen dataclass of numpy arrays keeps that direct and picklable.
All systems here are SISO unless stated (the TWIP loops are decoupled, Section 5), but the
operations are written for MIMO shapes where it costs nothing.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla

# scipy.signal is imported only where it is used (to_tf): its import costs ~1.3 s of CPU
# (scipy 1.17), and every control node imports this module for the delivered design.


def _as2d(x) -> np.ndarray:
    a = np.atleast_2d(np.asarray(x, dtype=float))
    return a


@dataclass(frozen=True, eq=False)
class LTI:
    """x' = A x + B u, y = C x + D u (dt == 0) or x[k+1] = A x[k] + B u[k] (dt > 0, seconds)."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    dt: float = 0.0
    note: str = field(default="", compare=False)

    def __post_init__(self):
        A = np.asarray(self.A, dtype=float)
        A = A.reshape(0, 0) if A.size == 0 else np.atleast_2d(A)
        n = A.shape[0]
        D = _as2d(self.D)
        B = np.asarray(self.B, dtype=float).reshape(n, D.shape[1])
        C = np.asarray(self.C, dtype=float).reshape(D.shape[0], n)
        if A.shape != (n, n):
            raise ValueError(f"A must be square, got shape {A.shape}")
        if not np.all(np.isfinite(A)) or not np.all(np.isfinite(B)) or not np.all(
                np.isfinite(C)) or not np.all(np.isfinite(D)):
            raise ValueError("state-space matrices contain non-finite values")
        if self.dt < 0:
            raise ValueError(f"dt must be >= 0, got {self.dt}")
        object.__setattr__(self, "A", A)
        object.__setattr__(self, "B", B)
        object.__setattr__(self, "C", C)
        object.__setattr__(self, "D", D)

    @property
    def n(self) -> int:
        return self.A.shape[0]

    @property
    def is_discrete(self) -> bool:
        return self.dt > 0

    def poles(self) -> np.ndarray:
        return np.linalg.eigvals(self.A) if self.n else np.zeros(0, complex)

    def is_stable(self, tol: float = 0.0) -> bool:
        p = self.poles()
        if p.size == 0:
            return True
        if self.is_discrete:
            return bool(np.max(np.abs(p)) < 1.0 - tol)
        return bool(np.max(p.real) < -tol)

    def freqresp(self, w) -> np.ndarray:
        """Frequency response at w (rad/s), shape (len(w), ny, nu); z = exp(j w dt) if discrete."""
        return freqresp(self, w)

    def __call__(self, s):
        """Transfer function value at the complex point(s) s (or z), SISO: scalar/array."""
        s = np.atleast_1d(np.asarray(s, dtype=complex))
        out = _eval(self.A, self.B, self.C, self.D, s)
        return out[..., 0, 0]

    def tf(self):
        """(num, den) polynomial coefficients (highest power first), SISO."""
        return to_tf(self)

    def __neg__(self):
        return LTI(self.A, self.B, -self.C, -self.D, self.dt, self.note)

    def scaled(self, k: float) -> "LTI":
        return LTI(self.A, self.B, k * self.C, k * self.D, self.dt, self.note)


def tf(num, den, dt: float = 0.0) -> LTI:
    """State space of num(s)/den(s) (coefficients highest power first); must be proper."""
    num = np.atleast_1d(np.asarray(num, dtype=float))
    den = np.atleast_1d(np.asarray(den, dtype=float))
    num = np.trim_zeros(num, "f") if np.any(num) else np.zeros(1)
    if len(num) > len(den):
        raise ValueError(f"improper transfer function: num degree {len(num)-1} > den degree {len(den)-1}")
    if den[0] == 0:
        raise ValueError("leading denominator coefficient is zero")
    if len(den) == 1:
        return LTI(np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), [[num[-1] / den[0]]], dt)
    return balance(LTI(*controller_canonical(num, den), dt))


def controller_canonical(num, den) -> tuple:
    """(A, B, C, D) of num/den in controller canonical form, as ``scipy.signal.tf2ss`` gives it
    (tested equal). Written out because importing scipy.signal costs every control node ~1.3 s
    of CPU at start-up (scipy 1.17) for these few lines; ``den[0] != 0``, ``len(num) <=
    len(den)``, ``len(den) >= 2``."""
    num = np.asarray(num, dtype=float) / den[0]
    den = np.asarray(den, dtype=float) / den[0]
    k = len(den)
    num = np.concatenate([np.zeros(k - len(num)), num])
    A = np.vstack([-den[1:], np.eye(k - 2, k - 1)])
    B = np.eye(k - 1, 1)
    C = (num[1:] - num[0] * den[1:])[None, :]
    return A, B, C, np.array([[num[0]]])


def gain(k: float, dt: float = 0.0) -> LTI:
    return LTI(np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), [[float(k)]], dt)


def to_tf(g: LTI):
    if g.n == 0:
        return np.array([g.D[0, 0]]), np.array([1.0])
    import scipy.signal as ss
    num, den = ss.ss2tf(g.A, g.B, g.C, g.D)
    return np.asarray(num[0]), np.asarray(den)


def _check_dt(*gs):
    dts = {g.dt for g in gs}
    if len(dts) > 1:
        raise ValueError(f"cannot combine systems with different sample times {sorted(dts)}")
    return dts.pop()


def series(*gs: LTI) -> LTI:
    """series(g1, g2, ...) = ... g2 g1: the signal passes g1 first."""
    out = gs[0]
    for g in gs[1:]:
        dt = _check_dt(out, g)
        A = np.block([[out.A, np.zeros((out.n, g.n))], [g.B @ out.C, g.A]])
        B = np.vstack([out.B, g.B @ out.D])
        C = np.hstack([g.D @ out.C, g.C])
        D = g.D @ out.D
        out = LTI(A, B, C, D, dt)
    return out


def parallel(g1: LTI, g2: LTI) -> LTI:
    dt = _check_dt(g1, g2)
    A = sla.block_diag(g1.A, g2.A)
    return LTI(A, np.vstack([g1.B, g2.B]), np.hstack([g1.C, g2.C]), g1.D + g2.D, dt)


def stack(g1: LTI, g2: LTI) -> LTI:
    """[g1; g2] with a common input."""
    dt = _check_dt(g1, g2)
    return LTI(sla.block_diag(g1.A, g2.A), np.vstack([g1.B, g2.B]),
               sla.block_diag(g1.C, g2.C), np.vstack([g1.D, g2.D]), dt)


def hstack(g1: LTI, g2: LTI) -> LTI:
    """[g1, g2] with a common output."""
    dt = _check_dt(g1, g2)
    return LTI(sla.block_diag(g1.A, g2.A), sla.block_diag(g1.B, g2.B),
               np.hstack([g1.C, g2.C]), np.hstack([g1.D, g2.D]), dt)


def transpose_conj(g: LTI) -> LTI:
    """Para-Hermitian conjugate g~(s) = g(-s)' (continuous time)."""
    if g.is_discrete:
        raise ValueError("transpose_conj is for continuous-time systems")
    return LTI(-g.A.T, -g.C.T, g.B.T, g.D.T)


def inverse(g: LTI) -> LTI:
    Di = np.linalg.inv(g.D)
    return LTI(g.A - g.B @ Di @ g.C, g.B @ Di, -Di @ g.C, Di, g.dt)


def feedback_poles(g: LTI, k: LTI, sign: float = -1.0) -> np.ndarray:
    """Closed-loop poles of u = k(r + sign*y), y = g u (sign -1: negative feedback)."""
    return closed_loop(g, k, sign).poles()


def closed_loop(g: LTI, k: LTI, sign: float = -1.0) -> LTI:
    """Closed loop r -> y for y = g u, u = k e, e = r + sign*y (state [x_g; x_k])."""
    dt = _check_dt(g, k)
    ny = g.D.shape[0]
    M = np.eye(ny) - sign * g.D @ k.D
    Mi = np.linalg.inv(M)  # algebraic loop y = Cg x + Dg(Ck xk + Dk(r + s y))
    # y = Mi (Cg x + Dg Ck xk + Dg Dk r)
    Cy = Mi @ np.hstack([g.C, g.D @ k.C])
    Dy = Mi @ g.D @ k.D
    # u = Ck xk + Dk (r + s y)
    Cu = np.hstack([np.zeros((k.D.shape[0], g.n)), k.C]) + sign * k.D @ Cy
    Du = k.D + sign * k.D @ Dy
    # e = r + s y
    Ce = sign * Cy
    De = np.eye(ny) + sign * Dy
    A = np.block([[g.A, np.zeros((g.n, k.n))], [np.zeros((k.n, g.n)), k.A]])
    A = A + np.vstack([g.B @ Cu, k.B @ Ce])
    B = np.vstack([g.B @ Du, k.B @ De])
    return LTI(A, B, Cy, Dy, dt)


def _eval(A, B, C, D, s):
    """C (sI - A)^-1 B + D at the points s: shape (len(s), ny, nu)."""
    n = A.shape[0]
    if n == 0:
        return np.broadcast_to(D.astype(complex), (len(s),) + D.shape).copy()
    M = s[:, None, None] * np.eye(n) - A[None]
    X = np.linalg.solve(M, np.broadcast_to(B.astype(complex), (len(s),) + B.shape))
    return C[None] @ X + D[None]


def freqresp(g: LTI, w) -> np.ndarray:
    w = np.atleast_1d(np.asarray(w, dtype=float))
    s = np.exp(1j * w * g.dt) if g.is_discrete else 1j * w
    return _eval(g.A, g.B, g.C, g.D, s)


def balance(g: LTI) -> LTI:
    """Diagonal similarity scaling (LAPACK gebal on A, then B/C equalization) for conditioning.

    Pure diagonal scaling changes no transfer function; it keeps coefficients of very different
    magnitude (poles at -464 rad/s next to gains of 1e4) within a sane range.
    """
    if g.n == 0:
        return g
    _, (sca, _perm) = sla.matrix_balance(g.A, permute=False, separate=True)
    T = sca.astype(float)
    A = g.A * (1 / T)[:, None] * T[None, :]
    B = g.B / T[:, None]
    C = g.C * T[None, :]
    # equalize input and output coupling without disturbing the balance of A much
    bn = np.linalg.norm(B)
    cn = np.linalg.norm(C)
    if bn > 0 and cn > 0:
        k = np.sqrt(cn / bn)
        # x' = x * k  =>  B' = B k, C' = C / k  (A unchanged)
        k = 2.0 ** np.round(np.log2(k))
        B, C = B * k, C / k
    return LTI(A, B, C, g.D, g.dt, g.note)


def stable_antistable(g: LTI):
    """Split g = g_s + g_a (g_s strictly stable + D, g_a anti-stable, strictly proper).

    Ordered real Schur form then a Sylvester equation decouples the two blocks. Poles on the
    imaginary axis are not allowed (the split is meaningless there).
    """
    if g.n == 0:
        return g, LTI(np.zeros((0, 0)), np.zeros((0, g.B.shape[1])), np.zeros((g.C.shape[0], 0)),
                      np.zeros_like(g.D))
    T, U, k = sla.schur(g.A, output="real", sort="lhp")
    ev = np.linalg.eigvals(g.A)
    if np.any(np.abs(ev.real) < 1e-12 * max(1.0, np.max(np.abs(ev)))):
        raise ValueError("stable/anti-stable split: pole on the imaginary axis")
    B = U.T @ g.B
    C = g.C @ U
    A11, A12, A22 = T[:k, :k], T[:k, k:], T[k:, k:]
    # A11 X - X A22 + A12 = 0
    X = sla.solve_sylvester(A11, -A22, -A12)
    B1 = B[:k] - X @ B[k:]
    B2 = B[k:]
    C1 = C[:, :k]
    C2 = C[:, :k] @ X + C[:, k:]
    gs = LTI(A11, B1, C1, g.D)
    ga = LTI(A22, B2, C2, np.zeros_like(g.D))
    return gs, ga


def hinf_norm_grid(g: LTI, w=None, refine: bool = True) -> tuple[float, float]:
    """Peak of the largest singular value over frequency, (value, w_peak); grid + local refine."""
    if w is None:
        w = np.logspace(-4, 6, 2000)
    if g.is_discrete:
        w = w[w <= np.pi / g.dt]
        w = np.concatenate([w, [np.pi / g.dt]])
    def f(ww):
        H = freqresp(g, ww)
        return np.linalg.norm(H, ord=2, axis=(1, 2)) if H.shape[1] * H.shape[2] > 1 else np.abs(
            H[:, 0, 0])
    vals = f(w)
    i = int(np.argmax(vals))
    best, wb = float(vals[i]), float(w[i])
    # also the value at infinity (D) for continuous systems
    if not g.is_discrete:
        dinf = float(np.linalg.norm(g.D, 2)) if g.D.size else 0.0
        if dinf > best:
            return dinf, np.inf
    if refine and 0 < i < len(w) - 1:
        lo, hi = w[i - 1], w[i + 1]
        for _ in range(4):
            ww = np.linspace(lo, hi, 41)
            v = f(ww)
            j = int(np.argmax(v))
            if v[j] > best:
                best, wb = float(v[j]), float(ww[j])
            lo, hi = ww[max(j - 1, 0)], ww[min(j + 1, 40)]
    return best, wb


@dataclass(frozen=True, eq=False)
class DiscreteLTI(LTI):
    """A discrete-time controller x[k+1] = A x[k] + B e[k], u[k] = C x[k] + D e[k], period dt.

    For the delivered loops (design.delivered): e = reference - measurement (rad), u = voltage
    (V), used in negative feedback around the plant channel as the nominal plant gives it
    (Eq. 3 / Eq. 29, negative high-frequency gain). ``step`` is the reference implementation of
    one period; the state x starts at zeros(n).
    """

    def __post_init__(self):
        super().__post_init__()
        if not self.dt > 0:
            raise ValueError(f"DiscreteLTI needs dt > 0, got {self.dt}")

    def step(self, x: np.ndarray, e: float):
        """(x_next, u) for one sample with error e (SISO)."""
        u = float(self.C[0] @ x + self.D[0, 0] * e)
        return self.A @ x + self.B[:, 0] * e, u

    def dc_gain(self) -> float:
        """u/e at z = 1 (inf if the controller has a pole at 1)."""
        M = np.eye(self.n) - self.A
        if self.n and abs(np.linalg.det(M)) < 1e-14:
            return float("inf")
        return float((self.C @ np.linalg.solve(M, self.B) + self.D)[0, 0]) if self.n else float(
            self.D[0, 0])


def care(A, B, Q, R, S=None) -> np.ndarray:
    """Stabilizing X of A'X + XA - (XB + S) R^-1 (B'X + S') + Q = 0 (Hamiltonian Schur method).

    A lean replacement for scipy.linalg.solve_continuous_are on the small, well-scaled problems
    of the gap computation (about 5x faster); raises LinAlgError when no stabilizing solution
    exists (eigenvalues on the imaginary axis or a singular U1).
    """
    n = A.shape[0]
    if S is None:
        S = np.zeros((n, B.shape[1]))
    Ri = np.linalg.inv(R)
    Ar = A - B @ Ri @ S.T
    H = np.block([[Ar, -B @ Ri @ B.T], [-(Q - S @ Ri @ S.T), -Ar.T]])
    T, U, k = sla.schur(H, output="real", sort="lhp")
    if k != n:
        raise np.linalg.LinAlgError("Hamiltonian has eigenvalues on the imaginary axis")
    U1, U2 = U[:n, :n], U[n:, :n]
    if np.linalg.cond(U1) > 1e12:
        raise np.linalg.LinAlgError("no stabilizing Riccati solution (U1 singular)")
    X = np.linalg.solve(U1.T, U2.T).T
    return 0.5 * (X + X.T)


def zeros(g: LTI) -> np.ndarray:
    """Finite transmission zeros of a SISO system (Rosenbrock pencil; infinite ones dropped)."""
    n = g.n
    if n == 0:
        return np.zeros(0, complex)
    M = np.block([[g.A, g.B], [g.C, g.D]])
    N = np.zeros_like(M)
    N[:n, :n] = np.eye(n)
    ev = sla.eig(M, N, right=False)
    ev = ev[np.isfinite(ev)]
    return ev[np.abs(ev) < 1e12]


def zpk(z, p, k: float, dt: float = 0.0) -> LTI:
    """Proper SISO system k prod(s - z)/prod(s - p) as a series of first/second-order sections
    (balanced): a realization that stays well conditioned where expanded polynomials do not."""
    zf, pf = _pair_conjugates(z), _pair_conjugates(p)
    if sum(len(c) - 1 for c in zf) > sum(len(c) - 1 for c in pf):
        raise ValueError("zpk: more zeros than poles (improper)")
    for merge in (False, True):
        dens = list(pf)
        if merge:  # combine real poles pairwise so complex zero pairs find a quadratic section
            real = [c for c in dens if len(c) == 2]
            dens = [c for c in dens if len(c) == 3]
            while len(real) >= 2:
                dens.append(np.polymul(real.pop(), real.pop()))
            dens += real
        quad_z = [c for c in zf if len(c) == 3]
        lin_z = [c for c in zf if len(c) == 2]
        secs = []
        for den in sorted(dens, key=len, reverse=True):
            if len(den) == 3 and quad_z:
                num = quad_z.pop()
            elif len(den) == 3 and len(lin_z) >= 2:
                num = np.polymul(lin_z.pop(), lin_z.pop())
            elif lin_z:
                num = lin_z.pop()
            else:
                num = np.array([1.0])
            secs.append((num, den))
        if not quad_z and not lin_z:
            break
    else:
        raise ValueError("zpk: could not arrange the zeros into proper sections")
    g = gain(k, dt)
    for num, den in secs:
        g = series(g, tf(num, den, dt))
    return balance(g)


def _pair_conjugates(roots) -> list:
    """Real polynomial factors (first or second order) of a self-conjugate root list."""
    r = list(np.asarray(roots, dtype=complex))
    out = []
    while r:
        x = r.pop(0)
        if abs(x.imag) <= 1e-9 * max(1.0, abs(x)):
            out.append(np.array([1.0, -x.real]))
        else:
            j = int(np.argmin([abs(y - np.conj(x)) for y in r]))
            y = r.pop(j)
            out.append(np.real(np.poly([x, y])))
    return out


def remove_real_pair(g: LTI, radius: float, where: str = "", mode: str = "remove") -> LTI:
    """g with its one real pole and one real zero inside |s| < radius removed (same high-
    frequency gain): g (s - p0)/(s - z0), rebuilt from its zeros, poles and gain.

    mode="reflect" keeps both and moves the zero to -|z0| instead (g (s + |z0|)/(s - z0): the
    magnitude response is unchanged at every frequency, only the phase below ~10 |z0| moves).
    """
    p = g.poles()
    z = zeros(g)
    near = lambda r: np.nonzero((np.abs(r) < radius) & (np.abs(r.imag) <= 1e-9 * np.maximum(
        1.0, np.abs(r))))[0]
    ip, iz = near(p), near(z)
    if len(ip) != 1 or len(iz) != 1:
        raise ValueError(f"{where or 'remove_real_pair'}: expected one real pole and one real "
                         f"zero within {radius} rad/s, found poles {p[ip]} and zeros {z[iz]}")
    w0 = np.array([10.0 * radius + 1.0])
    if mode == "remove":
        p2, z2 = np.delete(p, ip), np.delete(z, iz)
        ref = freqresp(g, w0)[0, 0, 0] * (1j * w0[0] - p[ip[0]]) / (1j * w0[0] - z[iz[0]])
    elif mode == "reflect":
        z0 = z[iz[0]]
        p2, z2 = p, np.concatenate([np.delete(z, iz), [-abs(z0.real) + 0j]])
        ref = freqresp(g, w0)[0, 0, 0] * (1j * w0[0] + abs(z0.real)) / (1j * w0[0] - z0)
    else:
        raise ValueError(f"mode must be 'remove' or 'reflect', got {mode!r}")
    unit = freqresp(zpk(z2, p2, 1.0, g.dt), w0)[0, 0, 0]
    k = ref / unit
    if abs(k.imag) > 1e-6 * abs(k):
        raise ValueError(f"remove_real_pair: inconsistent gain {k}")
    return zpk(z2, p2, float(k.real), g.dt)
