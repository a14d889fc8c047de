"""Discretization (ZOH, Tustin with prewarping), computation delay, discrete margins."""
import numpy as np
import pytest
import scipy.signal as ss

from twip_control.design import printed
from twip_control.design.discrete import (c2d_tustin, c2d_zoh, discrete_loop_stable, freq_grid,
                                          loop_margins, zoh_delay)
from twip_control.design.lti import controller_canonical, freqresp, tf
from twip_control.design.ncf import ncfsyn

G = tf([2.0, 3.0], [1.0, 0.5, 4.0])


def test_controller_canonical_form_is_scipy_s_tf2ss():
    rng = np.random.default_rng(0)
    for n in range(2, 7):
        for m in range(1, n + 1):
            num, den = rng.normal(size=m), rng.normal(size=n)
            for a, b in zip(controller_canonical(num, den), ss.tf2ss(num, den)):
                assert np.array_equal(a, b), (num, den)


def test_building_the_control_cores_does_not_import_scipy_signal():
    """Every control node builds its core at start-up; scipy.signal's import alone costs ~1.3 s of
    CPU there, for each node of every graph the tests start."""
    import subprocess
    import sys
    code = ("import sys\n"
            "from twip_control.cores.config import (load_control_config, build_cascade,\n"
            "    build_intent, build_mixer, build_steering)\n"
            "cfg = load_control_config()\n"
            "for b in (build_cascade, build_intent, build_mixer, build_steering): b(cfg)\n"
            "print(sorted(m for m in ('scipy.signal', 'control') if m in sys.modules))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout + out.stderr


def test_zoh_matches_scipy():
    d = c2d_zoh(G, 0.1)
    A, B, C, D, _ = ss.cont2discrete((G.A, G.B, G.C, G.D), 0.1, method="zoh")
    w = np.array([0.3, 3.0, 20.0])
    ref = [(C @ np.linalg.solve(np.exp(1j * x * 0.1) * np.eye(2) - A, B) + D)[0, 0] for x in w]
    assert np.allclose(freqresp(d, w)[:, 0, 0], ref)


def test_tustin_prewarp_exact_at_prewarp_frequency():
    w0 = 7.0
    d = c2d_tustin(G, 0.05, prewarp=w0)
    assert freqresp(d, [w0])[0, 0, 0] == pytest.approx(freqresp(G, [w0])[0, 0, 0], abs=1e-12)
    plain = c2d_tustin(G, 0.05)
    assert abs(freqresp(plain, [w0])[0, 0, 0] - freqresp(G, [w0])[0, 0, 0]) > 1e-3
    with pytest.raises(ValueError, match="prewarp"):
        c2d_tustin(G, 0.05, prewarp=100.0)


def test_delay_zero_and_full_sample():
    dt = 0.02
    w = np.array([0.5, 5.0, 50.0])
    z0 = freqresp(zoh_delay(G, dt, 0.0), w)[:, 0, 0]
    assert np.allclose(z0, freqresp(c2d_zoh(G, dt), w)[:, 0, 0])
    z1 = freqresp(zoh_delay(G, dt, dt), w)[:, 0, 0]
    assert np.allclose(z1, z0 * np.exp(-1j * w * dt))  # one whole sample = z^-1
    with pytest.raises(ValueError, match="computation delay"):
        zoh_delay(G, dt, 1.5 * dt)


def test_fractional_delay_matches_fine_simulation():
    # x' = -a x + u, u held from t_k + tau: compare with a fine Euler-free exact stepping
    a, dt, tau = 3.0, 0.1, 0.037
    P = tf([1.0], [1.0, a])
    Pd = zoh_delay(P, dt, tau)
    u = np.sin(np.arange(40) * 0.7)
    # discrete model
    x = np.zeros(Pd.n)
    yd = []
    for k in range(40):
        yd.append((Pd.C @ x)[0])
        x = Pd.A @ x + Pd.B[:, 0] * u[k]
    # exact piecewise-constant solution of the continuous plant on the delayed input
    xc, yc, t = 0.0, [], 0.0
    for k in range(40):
        yc.append(xc * P.C[0, 0] / 1.0)
        prev = u[k - 1] if k > 0 else 0.0
        for seg, val in ((tau, prev), (dt - tau, u[k])):
            xc = xc * np.exp(-a * seg) + val * (1 - np.exp(-a * seg)) / a * P.B[0, 0]
    assert np.allclose(yd, yc, atol=1e-12)


def test_loop_margins_known_loop():
    L = tf([1.0], [1.0, 1.0, 0.0])       # 1/(s(s+1)): PM = 51.83 deg at 0.786 rad/s
    w = freq_grid(None, 20000)
    m = loop_margins(freqresp(L, w)[:, 0, 0][None], w)
    assert m["phase_margin_deg"][0] == pytest.approx(51.83, abs=0.05)
    assert m["crossover_rad_s"][0] == pytest.approx(0.786, abs=2e-3)
    assert np.isinf(m["gain_margin_up"][0])


def test_paper_psi_weight_fails_at_40hz():
    # verified fact: W_psi = 200/(0.01 s + 1) crosses over near 48 rad/s; at Ts = 0.025 s the
    # loop is unstable (ZOH, Tustin) or marginal (Tustin prewarped) and any delay breaks it
    Gs, W = printed.plant_psi(), printed.weight_psi()
    r = ncfsyn(-Gs, W, factor=1.1)
    w = freq_grid(None, 20000)
    m = loop_margins((freqresp(Gs, w)[:, 0, 0] * freqresp(r.K, w)[:, 0, 0])[None], w)
    assert 45 < m["crossover_max_rad_s"][0] < 52
    assert not discrete_loop_stable(Gs, c2d_tustin(r.K, 0.025), 0.0)[0]
    ok, rho = discrete_loop_stable(Gs, c2d_tustin(r.K, 0.025, prewarp=m["crossover_max_rad_s"][0]),
                                   0.0)
    assert abs(rho - 1.0) < 5e-3                            # marginal
    assert not discrete_loop_stable(
        Gs, c2d_tustin(r.K, 0.025, prewarp=m["crossover_max_rad_s"][0]), 0.005)[0]
