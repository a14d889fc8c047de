"""Discrete state-space runner with output saturation and anti-windup.

    x[k+1] = A x[k] + B e[k] + L (u_sat[k] - u[k]),   u[k] = C x[k] + D e[k],
    u_sat[k] = sat(u[k], u_limit)

Without saturation (u_sat = u) this is exactly the controller (A, B, C, D). While the actuator
saturates, the state must stay consistent with what the actuator really did and bounded
(robust-design-facts, "Anti-windup"). ``prepare`` builds the realization for a method:

- ``observer`` (default for both delivered loops): real Schur form with the slow/unstable modes
  first; those are frozen while saturated (conditional integration) and the fast stable part
  runs in observer form fed with the saturated voltage (L from the dual DARE). Needed because
  the delivered balance controller has an unstable pole (parity interlacing) and an integrator
  of its weight that no observer gain can move (nearly cancelled by a controller zero);
- ``hanus``: L = B D^-1, the self-conditioned form (needs D != 0 and controller zeros strictly
  inside the unit circle; refused otherwise, naming the spectral radius);
- ``none``: plain clamping (the unstable mode winds up: for comparison only).

The runner holds one state (Python floats, an unrolled step) or a batch (N, n) with the same
evaluation order, so batched sweeps are bit-identical to one-plant runs.
"""
from __future__ import annotations

import numpy as np

from ._util import ParamError, is_batch

ANTI_WINDUP = ("observer", "hanus", "none")


def observable_part(A, B, C, D, tol: float = 1e-9):
    """(A, B, C, D) restricted to the observable subspace (same transfer function).

    A realization may carry modes the output never sees (e.g. an integrator the weight and the
    Riccati design leave unobservable): no anti-windup gain can move them, so their states
    would drift unbounded while the voltage saturates. The unobservable subspace N is
    A-invariant and C N = 0, so projecting onto its orthogonal complement (T, orthonormal rows)
    gives (T A T', T B, C T', D) with the identical input-output map.
    """
    A = np.atleast_2d(np.asarray(A, float))
    B = np.asarray(B, float).reshape(A.shape[0], -1)
    C = np.atleast_2d(np.asarray(C, float))
    n = A.shape[0]
    rows, M = [], C.copy()
    for _ in range(n):  # observability matrix, rows normalized to keep powers well scaled
        rows.append(M / max(np.linalg.norm(M), 1e-300))
        M = M @ A
    O = np.vstack(rows)
    _, sv, Vt = np.linalg.svd(O)
    r = int(np.sum(sv > tol * sv[0]))
    if r == n:
        return A, B, C, np.atleast_2d(np.asarray(D, float))
    T = Vt[:r]
    return T @ A @ T.T, T @ B, C @ T.T, np.atleast_2d(np.asarray(D, float))


def observer_gain(A, C, q: float = 1.0, r: float = 1.0) -> np.ndarray:
    """L with A - L C Schur stable: predictor-form Kalman gain from the dual DARE."""
    import scipy.linalg as sla
    A = np.asarray(A, float)
    C = np.atleast_2d(np.asarray(C, float))
    n = A.shape[0]
    P = sla.solve_discrete_are(A.T, C.T, q * np.eye(n), r * np.eye(C.shape[0]))
    return A @ P @ C.T @ np.linalg.inv(C @ P @ C.T + r * np.eye(C.shape[0]))


def anti_windup_gain(A, B, C, D, method: str, q: float = 1.0, r: float = 1.0) -> np.ndarray:
    """The gain L (n, 1) of the chosen anti-windup ``method`` (see module doc)."""
    A, B, C, D = (np.atleast_2d(np.asarray(m, float)) for m in (A, B, C, D))
    n = A.shape[0]
    if method == "none":
        return np.zeros((n, 1))
    if method == "hanus":
        d = float(D[0, 0])
        if d == 0.0:
            raise ParamError("anti_windup='hanus' needs a controller with D != 0 (biproper)")
        L = B / d
        rho = max(abs(np.linalg.eigvals(A - L @ C)))
        if rho >= 1.0:
            raise ParamError(f"anti_windup='hanus': A - B D^-1 C has spectral radius {rho:.6f} "
                             ">= 1 (controller zeros not strictly inside the unit circle); "
                             "use 'observer'")
        return L
    if method == "observer":
        return observer_gain(A, C, q, r)
    raise ParamError(f"anti_windup={method!r}: expected one of {list(ANTI_WINDUP)}")


def prepare(A, B, C, D, method: str, q: float = 1.0, r: float = 1.0,
            slow_radius: float = 0.99):
    """(A, B, C, D, L, n_freeze) for ``SaturatedLTI``: the realization the runner uses.

    ``observer``: the controller is restricted to its observable part and brought to a real
    Schur form (an orthogonal similarity: the same transfer function) with its slow and
    unstable modes (|z| >= ``slow_radius``: the weight's integrator, the unstable pole forced
    by the plant's zeros) first, then block-diagonalized (Sylvester equation) so that
    A = [[A_ss, 0], [0, A_ff]]. While the voltage saturates the slow states are frozen (conditional integration, Astrom & Rundqwist 1989) and the fast,
    stable part runs in observer form, corrected by L_f (u_sat - u) with L_f from the dual
    DARE of (A_ff, C_f); so every state stays bounded however long the saturation lasts, and
    the state is consistent with the applied voltage. ``hanus`` / ``none``: as given, no
    freezing.
    """
    A, B, C, D = observable_part(A, B, C, D)
    if method != "observer":
        return A, B, C, D, anti_windup_gain(A, B, C, D, method, q, r), 0
    import scipy.linalg as sla
    T, Z, k = sla.schur(A, output="real",
                        sort=lambda re, im: abs(complex(re, im)) >= slow_radius)
    A2, B2, C2 = T, Z.T @ B, C @ Z
    n = A.shape[0]
    if 0 < k < n:
        # decouple: S = [[I, X], [0, I]] with A_ss X - X A_ff = -A_sf makes A block diagonal,
        # so the slow modes are driven by e alone (freezing them leaves the fast part intact)
        X = sla.solve_sylvester(A2[:k, :k], -A2[k:, k:], -A2[:k, k:])
        S = np.eye(n)
        S[:k, k:] = X
        Si = np.eye(n)
        Si[:k, k:] = -X
        A2, B2, C2 = Si @ A2 @ S, Si @ B2, C2 @ S
        A2[:k, k:] = 0.0
        A2[k:, :k] = 0.0
    L = np.zeros((n, 1))
    if k < n:
        L[k:] = observer_gain(A2[k:, k:], C2[:, k:], q, r)
    return A2, B2, C2, D, L, int(k)


def _scalar_step_source(A, b, c, d, l, k: int = 0) -> str:
    """Source of an unrolled one-plant step with the matrices as exact float literals.

    Evaluation order (left to right) is the same as the batch path's, so a batch of plants gives
    the same results as one-plant runs:
      u      = d e + c_0 x_0 + c_1 x_1 + ...
      x_j'   = b_j e + l_j (u_sat - u) + A_j0 x_0 + A_j1 x_1 + ...
    Terms whose coefficient is exactly 0 are left out, and so are the l_j terms while the output
    does not saturate (u_sat - u = 0): adding an exact zero leaves a finite sum unchanged (up to
    the sign of a zero result), so the values are those of the full sums. The realization of
    ``prepare`` is block diagonal and quasi-triangular: the delivered balance controller's A has
    33 non-zero entries of 81, so its unsaturated state update runs 42 products instead of 99
    (plus the output's 10; docs/simulation.md, "Speed").
    """
    n = len(b)
    A, b, c, l = (np.asarray(m, float).tolist() for m in (A, b, c, l))
    d = float(d)

    def total(terms):
        return " + ".join(terms) if terms else "0.0"

    def row(j, with_w):
        terms = [f"{b[j]!r} * e"] if b[j] != 0.0 else []
        if with_w and l[j] != 0.0:
            terms.append(f"{l[j]!r} * w")
        return total(terms + [f"{A[j][i]!r} * x{i}" for i in range(n) if A[j][i] != 0.0])

    def state(rows):
        return "(" + ", ".join(rows) + ("," if n == 1 else "") + ")"

    xs = ", ".join(f"x{i}" for i in range(n))
    u_terms = ([f"{d!r} * e"] if d != 0.0 else []) + [f"{c[i]!r} * x{i}" for i in range(n)
                                                        if c[i] != 0.0]
    lines = [f"def step(x, e, lim):", f"    {xs}{',' if n == 1 else ''} = x",
             "    u = " + total(u_terms),
             "    us = -lim if u < -lim else (lim if u > lim else u)", "    w = us - u",
             "    if w != 0.0:"]
    saturated = [row(j, True) for j in range(n)]
    if k:  # saturated: the first k (slow) states hold their values
        saturated[:k] = [f"x{i}" for i in range(k)]
    lines.append(f"        return {state(saturated)}, u, us")
    lines.append(f"    return {state([row(j, False) for j in range(n)])}, u, us")
    return "\n".join(lines) + "\n"


class SaturatedLTI:
    """Runs a discrete SISO controller (A, B, C, D) with |u| <= u_limit and anti-windup gain L."""

    def __init__(self, A, B, C, D, dt: float, u_limit: float, L=None, batch: int | None = None,
                 n_freeze: int = 0):
        """(A, B, C, D) should come from ``prepare`` (observable; slow modes first when
        ``n_freeze`` > 0: those states hold while the output saturates)."""
        self.k = int(n_freeze)
        self.A = np.atleast_2d(np.asarray(A, float))
        n = self.A.shape[0]
        self.n = n
        self.At = np.ascontiguousarray(self.A.T)
        self.b = np.asarray(B, float).reshape(n)
        self.c = np.asarray(C, float).reshape(n)
        self.d = float(np.asarray(D, float).reshape(-1)[0])
        self.l = np.zeros(n) if L is None else np.asarray(L, float).reshape(n)
        if not (np.all(np.isfinite(self.A)) and np.all(np.isfinite(self.b))
                and np.all(np.isfinite(self.c)) and np.isfinite(self.d)):
            raise ParamError("controller matrices contain non-finite values")
        if not dt > 0:
            raise ParamError(f"controller dt={dt!r}: must be > 0 (a discrete controller)")
        if not u_limit > 0:
            raise ParamError(f"u_limit={u_limit!r}: must be > 0")
        self.dt = float(dt)
        self.u_limit = float(u_limit)
        self.batch = batch
        ns: dict = {}
        exec(compile(_scalar_step_source(self.A, self.b, self.c, self.d, self.l, self.k),
                     "<SaturatedLTI>", "exec"), ns)
        self._step1 = ns["step"]
        self.reset()

    def reset(self, batch: int | None = "keep") -> None:
        if batch != "keep":
            self.batch = batch
        self._x = (0.0,) * self.n if self.batch is None else np.zeros((self.batch, self.n))
        self.u = 0.0  # last unsaturated output
        self.u_sat = 0.0

    @property
    def x(self) -> np.ndarray:
        """The controller state, (n,) or (N, n)."""
        return np.array(self._x, dtype=float)

    def step(self, e):
        """One sample: error e (scalar or (N,)) -> saturated output u_sat."""
        lim = self.u_limit
        if is_batch(e):
            X = self._x
            u = self.d * e
            for i in range(self.n):
                u = u + self.c[i] * X[:, i]
            us = np.clip(u, -lim, lim)
            w = us - u
            xn = np.multiply.outer(e, self.b) + np.multiply.outer(w, self.l)
            for i in range(self.n):
                xn = xn + X[:, i:i + 1] * self.At[i]
            if self.k:
                xn[:, :self.k] = np.where((w != 0.0)[:, None], X[:, :self.k], xn[:, :self.k])
            self._x = xn
        else:
            self._x, u, us = self._step1(self._x, float(e), lim)
        self.u, self.u_sat = u, us
        return us

    @property
    def state_norm(self):
        x = self.x
        return np.sqrt(np.sum(x * x, axis=-1))
