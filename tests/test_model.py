"""The nonlinear TWIP model: equilibrium, signs, physics, linearization, batching, parameter loading."""
import math

import numpy as np
import pytest
from scipy.linalg import expm

from twip_sim import model
from twip_sim.model import DPHI, DPSI, PHI, PSI, V, Y
from twip_sim.params import (FIELDS, PlantParams, available_param_sets, load_plant_params,
                             read_param_file)


@pytest.fixture(scope="module")
def paper():
    return load_plant_params("paper")


def rk4(mdl, x, dt, steps, **inputs):
    for _ in range(steps):
        k1 = mdl.deriv(x, **inputs)
        k2 = mdl.deriv(x + 0.5 * dt * k1, **inputs)
        k3 = mdl.deriv(x + 0.5 * dt * k2, **inputs)
        k4 = mdl.deriv(x + dt * k3, **inputs)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


def batch_of(p: PlantParams, n: int, **arrays) -> PlantParams:
    return PlantParams(**{k: np.full(n, float(v)) for k, v in p.as_dict().items()}).replace(**arrays)


def test_default_set_is_paper_and_sets_listed(paper):
    assert load_plant_params() == paper
    assert {"paper", "table1"} <= set(available_param_sets())


def test_upright_is_an_equilibrium(paper):
    for name in ("paper", "table1"):
        dx = model.derivatives(load_plant_params(name), model.upright_state(), 0.0, 0.0)
        assert np.array_equal(dx, np.zeros(model.N_STATES))


def test_body_falls_forward_from_forward_tilt_without_friction_or_voltage(paper):
    p = paper.replace(f_bw=0.0, f_bw_yaw=0.0)
    x = rk4(model.Model(p), model.upright_state(psi0=0.05), 1e-3, 1000,
            v_left=0.0, v_right=0.0)
    assert x[PSI] > 0.5  # fell well forward (shorted motors brake but do not hold it)
    free = p.replace(K_t=0.0, K_e=0.0, K_t_yaw=0.0, K_e_yaw=0.0)
    x = rk4(model.Model(free), model.upright_state(psi0=0.05), 1e-3, 500,
            v_left=0.0, v_right=0.0)
    assert x[PSI] > 0.1  # tripled
    assert x[V] < 0.0    # free wheels roll back under a forward-falling body


def test_energy_conserved_without_friction_and_motors(paper):
    """Constraint forces do no work: a check of every coupling term, 3D motion included."""
    p = paper.replace(f_bw=0.0, f_bw_yaw=0.0, K_t=0.0, K_e=0.0, K_t_yaw=0.0, K_e_yaw=0.0)
    mdl = model.Model(p)
    x0 = model.upright_state(psi0=0.4)
    x0[V], x0[DPSI], x0[DPHI] = 0.5, -0.3, 2.0
    e0 = mdl.energy(x0)
    x = rk4(mdl, x0, 1e-3, 1000, v_left=0.0, v_right=0.0)
    assert abs(x[PSI] - x0[PSI]) > 0.1 and abs(x[PHI]) > 0.5  # it really moved
    assert abs(mdl.energy(x) - e0) < 1e-7 * abs(e0)


def test_push_and_yaw_torque_signs(paper):
    mdl = model.Model(paper)
    x = rk4(mdl, model.upright_state(), 1e-3, 100, v_left=0.0, v_right=0.0, f_push=10.0)
    assert x[PSI] > 0  # a forward push at the handrail tips the body forward
    x = rk4(mdl, model.upright_state(), 1e-3, 100, v_left=0.0, v_right=0.0, t_yaw=1.0)
    assert x[PHI] > 0 and abs(x[PSI]) < 1e-12  # counter-clockwise, no pitch
    x = rk4(mdl, model.upright_state(), 1e-3, 100, v_left=0.0, v_right=0.0, f_ext=10.0, h_ext=0.0)
    assert x[V] > 0 and x[PSI] < 0  # pushed at the axle: rolls forward, body lags back


def test_voltage_signs_match_eq3_and_eq29(paper):
    """V_psi > 0 drives the wheels forward and kicks the body back (-9106 s: psi' < 0 at first);
    V_phi > 0 (V_l > 0 > V_r) turns clockwise (phi < 0, Eq. 29 negative gain)."""
    mdl = model.Model(paper)
    vl, vr = model.mixer(1.0, 0.0)
    x = rk4(mdl, model.upright_state(), 1e-4, 100, v_left=vl, v_right=vr)
    assert x[V] > 0 and x[PSI] < 0
    vl, vr = model.mixer(0.0, 1.0)
    assert vl == 0.5 and vr == -0.5
    x = rk4(mdl, model.upright_state(), 1e-3, 50, v_left=vl, v_right=vr)
    assert x[PHI] < 0 and x[PSI] == 0.0 and x[V] == 0.0  # yaw without pitch (decoupled)


def test_small_signal_response_matches_linearization(paper):
    """Nonlinear RK4 (1 kHz) vs the exact step response of the linearization, 0.05 s of V_psi."""
    mdl = model.Model(paper)
    dt, steps, v_psi = 1e-3, 50, 0.2
    vl, vr = model.mixer(v_psi, 0.0)
    A, B = model.jacobians(paper)
    u = np.array([vl, vr])
    Ad = expm(np.block([[A, B @ u[:, None]], [np.zeros((1, 11))]]) * dt)
    xl = np.zeros(11)
    xl[-1] = 1.0
    xn = model.upright_state()
    worst, peak = 0.0, 0.0
    for _ in range(steps):
        xn = rk4(mdl, xn, dt, 1, v_left=vl, v_right=vr)
        xl = Ad @ xl
        worst = max(worst, abs(xn[PSI] - xl[PSI]))
        peak = max(peak, abs(xl[PSI]))
    assert peak > 1e-4
    assert worst < 2e-3 * peak
    # ... and the closed-form pitch channel (the Eq. 3 form) gives the same step response.
    import control
    t = np.arange(steps + 1) * dt
    resp = control.step_response(model.pitch_channel(paper), T=t)
    assert abs(resp.outputs[-1] * v_psi - xn[PSI]) < 2e-3 * peak


def test_linearization_decouples_eq22(paper):
    """G22 = G21 (psi from V_r and V_l) and G31 = -G32 (phi), at a few frequencies."""
    A, B = model.jacobians(paper)
    for w in (0.3, 3.0, 30.0, 300.0):
        H = np.linalg.solve(1j * w * np.eye(model.N_STATES) - A, B)  # states x [V_l, V_r]
        assert abs(H[PSI, 0] - H[PSI, 1]) < 1e-9 * abs(H[PSI, 0])
        assert abs(H[PHI, 0] + H[PHI, 1]) < 1e-9 * abs(H[PHI, 0])
        assert abs(H[PHI, 0]) > 0 and abs(H[Y, 0]) < 1e-12


def test_momentum_speed_cancels_the_motors(paper):
    """w = v + lambda dpsi: on the nonlinear model the wheel torques (motor current, back-EMF,
    friction) cancel in r (M1) + (M2). At rest, with random motor currents, v' + lambda(psi)
    psi'' = M g l sin psi / (m11 r + m12(psi)) exactly, lambda(psi) = (m12(psi) r + m22) /
    (m11 r + m12(psi)); upright that is w' = 0 also while moving (the centripetal terms carry
    sin psi). The config's cascade values are the paper set's lambda(0) and kappa."""
    from twip_control.cores.config import load_control_config
    lam, kap = model.momentum_speed_coeffs(paper)
    mdl = model.Model(paper)
    r = 1.0 / mdl.inv_r
    rng = np.random.default_rng(3)
    il, ir = model.STATE_NAMES.index("i_l"), model.STATE_NAMES.index("i_r")
    for psi in (0.0, 0.03, -0.15):
        m12 = mdl.Ml * math.cos(psi) - mdl.m12c
        den = mdl.m11 * r + m12
        lam_psi, rhs = (m12 * r + mdl.m22) / den, mdl.Mgl * math.sin(psi) / den
        for _ in range(4):
            x = model.upright_state()
            x[PSI], x[il], x[ir] = psi, rng.uniform(-3, 3), rng.uniform(-3, 3)
            if psi == 0.0:
                x[V], x[DPSI] = rng.uniform(-1, 1), rng.uniform(-2, 2)
            x0 = x.copy()
            x0[il] = x0[ir] = 0.0
            d, d0 = mdl.deriv(x, 0.0, 0.0), mdl.deriv(x0, 0.0, 0.0)
            assert abs(d[V] - d0[V]) > 1e-2      # the motor currents do move the wheels
            for dd in (d, d0):
                assert dd[V] + lam_psi * dd[DPSI] == pytest.approx(rhs, abs=1e-9)
    den0 = mdl.m11 * r + mdl.Ml - mdl.m12c
    assert lam == pytest.approx(((mdl.Ml - mdl.m12c) * r + mdl.m22) / den0, rel=1e-12)
    assert kap == pytest.approx(mdl.Mgl / den0, rel=1e-12)
    A, _ = model.jacobians(paper)
    assert -A[V, il] / A[DPSI, il] == pytest.approx(lam, rel=1e-9)
    cas = load_control_config()["cascade"]
    assert cas["momentum_lever_m"] == pytest.approx(lam, abs=5e-5)
    assert cas["pitch_to_accel_mps2"] == pytest.approx(kap, abs=5e-3)


def test_channel_functions_equal_numerical_linearization(paper):
    import control
    ss = model.linearize(paper)
    assert ss.ninputs == 2 and ss.noutputs == model.N_STATES
    gp, gy = model.pitch_channel(paper), model.yaw_channel(paper)
    for w in (0.5, 5.0, 50.0, 500.0):
        s = 1j * w
        H = ss.C @ np.linalg.solve(s * np.eye(model.N_STATES) - ss.A, ss.B)
        hp = 0.5 * (H[PSI, 0] + H[PSI, 1])
        hy = 0.5 * (H[PHI, 0] - H[PHI, 1])
        assert abs(gp(s) - hp) < 1e-6 * abs(hp)
        assert abs(gy(s) - hy) < 1e-6 * abs(hy)
    assert len(control.poles(gp)) == 4 and len(control.zeros(gp)) == 1  # minimal, Eq. (3) form
    assert len(control.poles(gy)) == 3


def test_batch_equals_per_plant(paper):
    n = 7
    rng = np.random.default_rng(3)
    P = batch_of(paper, n, M=np.linspace(13, 15, n), l=np.linspace(0.2, 0.4, n),
                 f_bw=np.linspace(0, 1.5, n))
    x = rng.normal(size=(n, model.N_STATES)) * 0.2
    vl, vr = rng.normal(size=n), rng.normal(size=n)
    fp, ty = rng.normal(size=n), rng.normal(size=n)
    dx = model.Model(P).deriv(x, vl, vr, f_push=fp, t_yaw=ty)
    npc, dpc = model.pitch_channel_coeffs(P)
    nyc, dyc = model.yaw_channel_coeffs(P)
    A, _ = model.jacobians(P)
    outs = model.outputs(P, x)
    for k in range(n):
        pk = P.index(k)
        assert np.allclose(dx[k], model.derivatives(pk, x[k], vl[k], vr[k], fp[k], ty[k]),
                           rtol=1e-13, atol=1e-13)
        a, b = model.pitch_channel_coeffs(pk)
        assert np.allclose(npc[k], a) and np.allclose(dpc[k], b)
        a, b = model.yaw_channel_coeffs(pk)
        assert np.allclose(nyc[k], a) and np.allclose(dyc[k], b)
        assert np.allclose(A[k], model.jacobians(pk)[0])
        ok = model.outputs(pk, x[k])
        assert all(np.isclose(outs[key][k], ok[key]) for key in ok)


def test_outputs_wheel_angles_and_odometry(paper):
    x = model.upright_state()
    x[model.S], x[PHI], x[PSI] = 1.0, 0.5, 0.1
    o = model.outputs(paper, x)
    assert math.isclose(paper.r * (o["theta_l"] + o["theta_r"]) / 2, 1.0)
    assert math.isclose(paper.r * (o["theta_r"] - o["theta_l"]) / paper.W, 0.5)
    assert math.isclose(o["enc_l"], o["theta_l"] - 0.1)
    # Odometry: driving at 1 m/s with a constant yaw rate follows a circle of radius v / dphi.
    x = model.upright_state()
    x[V], x[DPHI] = 1.0, 0.5
    mdl = model.Model(paper.replace(f_bw=0.0, f_bw_yaw=0.0, K_e=0.0, K_e_yaw=0.0))
    x = rk4(mdl, x, 1e-3, int(math.pi / 0.5 / 1e-3), v_left=0.0, v_right=0.0)  # half a turn
    assert abs(x[model.X]) < 5e-3 and abs(x[Y] - 4.0) < 5e-3


# ----------------------------------------------------------------------------- loading errors

def write_set(tmp_path, plant: dict, name="t"):
    import yaml
    (tmp_path / f"plant_{name}.yaml").write_text(
        yaml.safe_dump({"/**": {"ros__parameters": {"plant": plant}}}))
    return tmp_path


def test_load_roundtrip_and_overrides(tmp_path, paper):
    d = write_set(tmp_path, {k: float(v) for k, v in paper.as_dict().items()})
    assert load_plant_params("t", config_dir=d) == paper
    assert load_plant_params("t", overrides={"M": 14.0}, config_dir=d).M == 14.0
    assert read_param_file(d / "plant_t.yaml")["M"] == paper.M


@pytest.mark.parametrize("key,value,msg", [
    ("M", None, "missing"), ("bogus", 1.0, "unknown"), ("l", float("nan"), "not finite"),
    ("R", 0.0, "must be > 0"), ("f_bw", -0.1, "must be >= 0"), ("K_t", "abc", "not a number")])
def test_load_errors_name_the_key(tmp_path, paper, key, value, msg):
    plant = {k: float(v) for k, v in paper.as_dict().items()}
    if value is None:
        del plant[key]
    else:
        plant[key] = value
    d = write_set(tmp_path, plant)
    with pytest.raises(ValueError, match=msg) as e:
        load_plant_params("t", config_dir=d)
    assert key in str(e.value)


def test_unknown_set_lists_available():
    with pytest.raises(ValueError, match="unknown plant parameter set 'nope'.*paper.*table1"):
        load_plant_params("nope")
    with pytest.raises(ValueError, match="override.*unknown.*Mass"):
        load_plant_params("paper", overrides={"Mass": 1.0})
    assert len(FIELDS) == len(set(FIELDS))


def test_section3_grid(paper):
    from twip_sim.params import PAPER_FRICTION_SHARE, section3_grid
    grid, axes = section3_grid(paper)
    assert grid.batch_size() == 1331
    assert np.allclose(axes["f_bw_paper"], np.linspace(0, 3, 11))
    k = (10 * 11 + 0) * 11 + 5  # f_bw index 10, l index 0, M index 5
    pk = grid.index(k)
    assert pk.f_bw == pytest.approx(3.0 * PAPER_FRICTION_SHARE) and pk.l == 0.2 and pk.M == 14.0
    assert pk.f_bw_yaw == pytest.approx(pk.f_bw * paper.f_bw_yaw / paper.f_bw)
    assert pk.J_psi == paper.J_psi and pk.K_t == paper.K_t
    num, den = model.pitch_channel_coeffs(grid)
    assert num.shape == (1331, 2) and den.shape == (1331, 5)
    assert np.roots(den[k]).real.max() > 0  # perturbed plants stay open-loop unstable
