"""Stability for a delay that varies from sample to sample (twip_control.design.varying_delay).

The check is a sufficient condition (scaled small gain). These tests show that it refuses loops
that a varying delay really destabilizes, certifies loops that stay stable, that the structure it
rests on (a rank-one perturbation in u[k-1] - u[k]) holds for the delivered loops, and that the
delivered design is certified over the configured range.
"""
import itertools

import numpy as np
import pytest

from twip_control.design.discrete import zoh_delay_batch
from twip_control.design.varying_delay import _Resolvent, rank_one_structure, varying_delay_check


def _state_feedback(A, B, Kx, T):
    """M(tau) of x' = A x + B u, u = -Kx x(t_k), applied after tau: state [x; u[k-1]]."""
    n = A.shape[0]

    def M(tau):
        Ad, Bd, _, _ = zoh_delay_batch(A[None], B[None], np.eye(n)[None], np.zeros((1, n, 1)),
                                       T, max(tau, 1e-12))
        U = np.zeros((1, 1, n + 1))
        U[0, 0, :n] = -np.asarray(Kx)
        return Ad + Bd @ U
    return M


def _rho(M):
    return float(np.max(np.abs(np.linalg.eigvals(M))))


def test_a_delay_switching_between_stable_values_can_destabilize_and_is_refused():
    # an unstable second-order plant (like the pendulum) under state feedback, T = 0.1 s:
    # every constant delay in [0, T] is stable, alternating 0 and T is not
    T = 0.1
    A, B = np.array([[0.0, 1.0], [15.25, -8.5]]), np.array([[0.0], [1.0]])
    M = _state_feedback(A, B, [52.74, 12.21], T)
    assert max(_rho(M(t)[0]) for t in np.linspace(0, T, 41)) < 0.95
    assert _rho(M(T)[0] @ M(0.0)[0]) ** 0.5 > 1.05
    res = varying_delay_check(M, 2, 0.0, T, T)
    assert not res["all_certified"] and res["worst_bound"] > 1.0
    # over a narrower range the same loop is certified, and there neither periodic switching
    # among 11 delays (length <= 3) nor random delays make it grow
    res = varying_delay_check(M, 2, 0.0, 0.3 * T, T)
    assert res["all_certified"], res["worst_bound"]
    Ms = [M(t)[0] for t in np.linspace(0, 0.3 * T, 11)]
    assert max(_rho(np.linalg.multi_dot(q) if len(q) > 1 else q[0]) ** (1 / len(q))
               for L in (1, 2, 3) for q in itertools.product(Ms, repeat=L)) < 1.0
    x = np.array([1.0, 0.0, 0.0])
    for t in np.random.default_rng(3).uniform(0, 0.3 * T, 400):
        x = M(t)[0] @ x
    assert np.linalg.norm(x) < 1e-6


def test_directions_left_out_of_the_scaling_still_count():
    # with one scaled direction the rest of a(tau) enters with the unscaled gain: the bound can
    # only grow, and it stays a valid (if weaker) certificate
    from twip_control.design.varying_delay import small_gain_bound
    T = 0.1
    A, B = np.array([[0.0, 1.0], [15.25, -8.5]]), np.array([[0.0], [1.0]])
    M = _state_feedback(A, B, [52.74, 12.21], T)
    M0, a, b = rank_one_structure(M, 2, np.linspace(0, 0.3 * T, 41), 0.15 * T)
    full = small_gain_bound(M0, a, b, T)[0][0]
    one = small_gain_bound(M0, a, b, T, directions=1)[0][0]
    assert np.linalg.matrix_rank(a[0], tol=1e-9 * np.abs(a).max()) >= 2  # a(tau) is not a line
    assert one > full


def test_certified_loops_stay_stable_under_any_switching_and_uncertified_ones_need_not():
    # x' = u, u = -k x(t_k), T = 1: M(tau) = [[1 - k (T - tau), tau], [-k, 0]]
    T = 1.0
    for k, certified in ((0.5, True), (0.8, True), (1.0, False), (1.2, False)):
        M = _state_feedback(np.zeros((1, 1)), np.ones((1, 1)), [k], T)
        res = varying_delay_check(M, 1, 0.0, T, T)
        assert res["all_certified"] is certified, (k, res["worst_bound"])
        # the best periodic switching among 11 delays (length <= 3) as a lower bound of the
        # worst-case growth: below 1 where certified, >= 1 for k = 1 (constant T is marginal)
        Ms = [M(t)[0] for t in np.linspace(0, T, 11)]
        worst = max(_rho(np.linalg.multi_dot(seq) if len(seq) > 1 else seq[0]) ** (1 / len(seq))
                    for L in (1, 2, 3) for seq in itertools.product(Ms, repeat=L))
        assert (worst < 1.0) if certified else (worst >= 1.0 - 1e-12), (k, worst)
        if certified:  # random delays: the state decays
            rng = np.random.default_rng(int(k * 10))
            x = np.array([1.0, 0.0])
            for t in rng.uniform(0, T, 400):
                x = M(t)[0] @ x
            assert np.linalg.norm(x) < 1e-6


def _nominal_cascade():
    from twip_bringup.cmd_design import sweep_plants
    from twip_control.design.cascade import closed_loop_matrices
    from twip_control.design.config import load_design_config
    from twip_control.design.delivered import balance_design, position_p, velocity_pi
    c = load_design_config()
    K = balance_design(c).K_disc
    kv, ki = velocity_pi(c)
    A, B, C = sweep_plants("paper", c, "lumped")["pitch_modes_nominal"]["position"]
    from twip_control.cores.config import load_control_config
    cas = load_control_config()["cascade"]
    tc, lev = cas["velocity"]["speed_filter_tc_s"], cas["momentum_lever_m"]
    return (lambda t: closed_loop_matrices(A, B, C, K, kv, ki, position_p(c), "position", t, tc,
                                           lev)), A.shape[1], K.dt


def test_the_delivered_cascade_is_a_rank_one_perturbation_and_other_forms_are_refused():
    Mt, n, T = _nominal_cascade()
    taus = np.linspace(0.0, 0.015, 7)
    M0, a, b = rank_one_structure(Mt, n, taus, 0.0075)
    for i, t in enumerate(taus):
        exact = Mt(max(t, 1e-12))
        assert np.allclose(M0 + a[:, i, :, None] * b[:, None, :], exact, rtol=0, atol=1e-12)
    rng = np.random.default_rng(0)
    E = rng.normal(size=M0.shape)
    with pytest.raises(ValueError, match="not rank one"):
        rank_one_structure(lambda t: Mt(t) + t * E, n, taus, 0.0075)
    # the eigen-decomposition resolvent equals a direct solve (to 5e-7 relative over all 1331
    # plants and 40 frequencies, measured; its eigenvector matrices have condition <= 1.2e6)
    res = _Resolvent(M0, b)
    X = rng.normal(size=(1, M0.shape[1], 3))
    for w in (1e-3, 0.8, 30.0, np.pi / T):
        z = np.exp(1j * w * T)
        direct = b[0] @ np.linalg.solve(z * np.eye(M0.shape[1]) - M0[0], X[0])
        assert np.allclose(res.times(np.array([z]), X)[0, 0], direct, rtol=1e-6, atol=1e-9)


def test_the_delivered_loops_are_certified_over_the_configured_range():
    from twip_control.design.config import load_design_config
    vmax = load_design_config()["varying_delay_max_s"]
    Mt, n, T = _nominal_cascade()
    assert 0 < vmax <= T
    res = varying_delay_check(Mt, n, 0.0, vmax, T)
    assert res["all_certified"] and res["worst_bound"] < 0.8
    # and not over a whole period (the bound is sufficient only; there it says nothing)
    assert varying_delay_check(Mt, n, 0.0, T, T)["worst_bound"] > res["worst_bound"]


def test_an_unstable_middle_loop_is_never_certified():
    # the small-gain theorem needs M(tau0) stable: x' = u with k = 2.5 is unstable at every delay
    M = _state_feedback(np.zeros((1, 1)), np.ones((1, 1)), [2.5], 1.0)
    assert _rho(M(0.05)[0]) > 1.0
    res = varying_delay_check(M, 1, 0.0, 0.1, 1.0)
    assert res["certified"] == 0 and res["worst_bound"] == float("inf")


def test_a_varying_delay_range_longer_than_a_period_is_refused_by_name():
    from twip_control.design.config import load_design_config
    with pytest.raises(ValueError, match="design.varying_delay_max_s=0.03"):
        load_design_config({"varying_delay_max_s": 0.03})


def test_bad_ranges_are_named():
    Mt, n, T = _nominal_cascade()
    with pytest.raises(ValueError, match="delay range"):
        varying_delay_check(Mt, n, 0.01, 0.005, T)
    with pytest.raises(ValueError, match="delay range"):
        varying_delay_check(Mt, n, 0.0, 2 * T, T)
