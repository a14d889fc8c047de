"""Saturated LTI runner: exact controller when unsaturated, bounded state under saturation."""
import numpy as np
import pytest

from twip_control.cores.lti import SaturatedLTI, anti_windup_gain, prepare
from twip_control.cores._util import ParamError
from twip_control.design.delivered import balance_controller, steering_controller


@pytest.fixture(scope="module")
def K_psi():
    return balance_controller()


def _plain(K, e):
    x = np.zeros(K.A.shape[0])
    out = []
    for ek in e:
        out.append(float((K.C @ x)[0] + K.D[0, 0] * ek))
        x = K.A @ x + K.B[:, 0] * ek
    return np.array(out)


def test_unsaturated_equals_the_controller(K_psi):
    e = 1e-3 * np.sin(np.arange(200) * 0.3)
    A, B, C, D, L, k = prepare(K_psi.A, K_psi.B, K_psi.C, K_psi.D, "observer")
    assert k >= 1  # the unstable pole (and any integrator) are frozen under saturation
    run = SaturatedLTI(A, B, C, D, K_psi.dt, 5.0, L, n_freeze=k)
    got = np.array([run.step(x) for x in e])
    assert np.max(np.abs(got)) < 5.0  # never saturated
    np.testing.assert_allclose(got, _plain(K_psi, e), rtol=1e-9, atol=1e-12)


def test_observer_anti_windup_keeps_state_bounded_while_saturated(K_psi):
    """A sustained large error saturates the voltage: with observer anti-windup the controller
    state converges (A - L C is Schur stable); without it the unstable mode winds up."""
    norms = {}
    for method in ("observer", "none"):
        A, B, C, D, L, k = prepare(K_psi.A, K_psi.B, K_psi.C, K_psi.D, method)
        run = SaturatedLTI(A, B, C, D, K_psi.dt, 5.0, L, n_freeze=k)
        trace = []
        for _ in range(4000):  # 100 s of a 0.3 rad error
            assert abs(run.step(0.3)) <= 5.0
            trace.append(float(run.state_norm))
        norms[method] = (trace[1999], trace[-1])
    A, B, C, D, L, k = prepare(K_psi.A, K_psi.B, K_psi.C, K_psi.D, "observer")
    assert max(abs(np.linalg.eigvals(A[k:, k:] - np.outer(L[k:], C[0, k:])))) < 1.0
    half, end = norms["observer"]
    assert end == pytest.approx(half, rel=1e-6)  # converged: bounded
    assert norms["none"][1] > 2 * norms["none"][0]  # growing without anti-windup
    assert norms["none"][1] > 100 * end


def test_hanus_refused_when_controller_zeros_not_stable(K_psi):
    with pytest.raises(ParamError, match="hanus"):
        anti_windup_gain(K_psi.A, K_psi.B, K_psi.C, K_psi.D, "hanus")
    with pytest.raises(ParamError, match="anti_windup='bogus'"):
        anti_windup_gain(K_psi.A, K_psi.B, K_psi.C, K_psi.D, "bogus")


def test_hanus_form_on_a_biproper_minimum_phase_controller():
    # PI-like: (s + 1)/s discretized: x+ = x + dt e, u = x + e -> zero inside the unit circle
    A, B, C, D = np.array([[1.0]]), np.array([[0.025]]), np.array([[1.0]]), np.array([[1.0]])
    L = anti_windup_gain(A, B, C, D, "hanus")
    run = SaturatedLTI(A, B, C, D, 0.025, 1.0, L)
    for _ in range(1000):
        run.step(10.0)
    assert abs(run.x[0]) < 2.0  # conditioned: the integrator does not wind up


def test_batch_is_bit_identical_to_scalar(K_psi):
    A, B, C, D, L, k = prepare(K_psi.A, K_psi.B, K_psi.C, K_psi.D, "observer")
    e = np.random.default_rng(0).standard_normal((300, 3)) * 0.2  # saturates often
    one = [SaturatedLTI(A, B, C, D, K_psi.dt, 5.0, L, n_freeze=k) for _ in range(3)]
    bat = SaturatedLTI(A, B, C, D, K_psi.dt, 5.0, L, batch=3, n_freeze=k)
    for ek in e:
        ub = bat.step(ek)
        us = [r.step(float(x)) for r, x in zip(one, ek)]
        assert ub.tolist() == us


def test_steering_controller_runs_with_anti_windup():
    """The delivered steering controller is stable (every pole inside the unit circle), so
    ``prepare`` freezes nothing (k = 0) and plain clamping does not wind up either: under a
    sustained saturating error both states converge, each to its own fixed point, computed here
    by hand. 'none' keeps the unclamped controller's state, (I - A)^-1 B e; 'observer' runs
    x+ = A x + B e + L (u_sat - u), so its state is the fixed point of the observer driven
    by the applied voltage, (I - A + L C)^-1 ((B - L D) e + L u_sat). Once the error is small
    again the runner is unsaturated and is exactly the linear controller, so its output joins
    that of the unclamped controller (fed the same error) as fast as A's modes decay."""
    K = steering_controller()
    A, B, C, D, L, k = prepare(K.A, K.B, K.C, K.D, "observer")
    run = SaturatedLTI(A, B, C, D, K.dt, 5.0, L, n_freeze=k)
    for _ in range(2000):
        assert abs(run.step(1.0)) <= 5.0
    assert run.state_norm < 1e3
    n = K.A.shape[0]
    assert k == 0 and max(abs(np.linalg.eigvals(K.A))) < 0.75  # stable: nothing to freeze
    big, small, n_big, n_small = 10.0, 0.01, 2000, 400
    e = np.r_[np.full(n_big, big), np.full(n_small, small)]
    plain = _plain(K, e)  # the unclamped controller, never saturated
    dc = float((K.C @ np.linalg.solve(np.eye(n) - K.A, K.B) + K.D)[0, 0])
    assert plain[-1] == pytest.approx(dc * small, rel=1e-9)
    x_end, u_out = {}, {}
    for method in ("observer", "none"):
        A, B, C, D, L, k = prepare(K.A, K.B, K.C, K.D, method)
        run = SaturatedLTI(A, B, C, D, K.dt, 5.0, L, n_freeze=k)
        got, raw = [], []
        for i, ek in enumerate(e):
            got.append(run.step(ek))
            raw.append(run.u)
            if i == n_big - 1:
                x_end[method] = run.x
        got, raw = np.array(got), np.array(raw)
        l, c, b, d = L[:, 0], C[0], B[:, 0], float(D[0, 0])
        if method == "observer":
            # saturated on every sample of the sustained error: u_sat = -5 V throughout
            assert np.all(got[:n_big] == -5.0) and np.all(raw[:n_big] < -5.0)
            want = np.linalg.solve(np.eye(n) - A + np.outer(l, c), (b - l * d) * big + l * -5.0)
        else:
            want = np.linalg.solve(np.eye(n) - A, b * big)
        np.testing.assert_allclose(x_end[method], want, rtol=1e-9, atol=1e-9)
        # error small again: within 2 s (80 samples; A's slowest mode is |z| ~ 0.71) the runner
        # is unsaturated and its output is the unclamped controller's
        tail = slice(n_big + 80, None)
        assert np.all(got[tail] == raw[tail])
        np.testing.assert_allclose(got[tail], plain[tail], rtol=0, atol=1e-9)
        u_out[method] = got[-1]
    # the observer's state is consistent with the applied voltage, not the unclamped one
    assert np.linalg.norm(x_end["observer"] - x_end["none"]) > 1.0
    assert u_out["observer"] == pytest.approx(dc * small, rel=1e-9)
