"""Delivered balance/steering controllers: convention, discrete stability with delay, config."""
import numpy as np
import pytest

from twip_control.design import printed
from twip_control.design.config import load_design_config
from twip_control.design.delivered import (balance_controller, balance_design,
                                           steering_controller, steering_design)
from twip_control.design.discrete import discrete_loop_stable
from twip_control.design.lti import DiscreteLTI


@pytest.mark.parametrize("make,plant", [(balance_controller, printed.plant_psi),
                                        (steering_controller, printed.plant_phi)])
def test_delivered_stable_discrete_with_delay(make, plant):
    K = make()
    assert isinstance(K, DiscreteLTI)
    assert K.dt == pytest.approx(0.025)  # 40 Hz, Section 2
    for tau in (0.0, 0.0025, 0.005):
        ok, rho = discrete_loop_stable(plant(), K, tau)
        assert ok, (tau, rho)


def test_negative_feedback_convention_sign():
    # e = ref - meas; both printed plants have a negative high-frequency gain, so the
    # controller's gain at crossover is negative as well (loop C*G positive there)
    for d in (balance_design(), steering_design()):
        w = np.array([d.crossover_rad_s])
        g = d.plant.freqresp(w)[0, 0, 0]
        k = d.K_disc.freqresp(w)[0, 0, 0]
        assert abs(abs(g * k) - 1) < 0.05          # it is the crossover
        assert d.K_disc.D[0, 0] < 0                  # same sign as the plants' numerators
        assert printed.G_S_NUM[0] < 0 and printed.G_PHI_NUM[0] < 0


def test_paper_weight_unstable_at_40hz():
    # the paper's W_psi = 200/(0.01 s + 1) without delay modelling fails at Ts = 0.025 s
    K = balance_controller({"balance": {"weight_gain": 200.0, "weight_tc_s": 0.01,
                                        "weight_zero_rad_s": 0.0, "weight_pole_rad_s": 0.0,
                                        "origin_pair": "keep"},
                            "include_sampling_delay": False, "suboptimality": 1.001})
    ok, rho = discrete_loop_stable(printed.plant_psi(), K, 0.005)
    assert not ok and rho > 1.0


def test_config_bad_key_is_named():
    with pytest.raises(ValueError, match=r"design\.balance\.wieght_gain"):
        load_design_config({"balance": {"wieght_gain": 3.0}})
    with pytest.raises(ValueError, match=r"design\.rate_hz"):
        load_design_config({"rate_hz": -1.0})
    with pytest.raises(ValueError, match=r"delay_budget_s"):
        balance_controller({"delay_budget_s": 0.1})


def _corner_plants(channel):
    """Pitch/yaw rows of the 8 corners and the centre of the grid, with the per-motor f_bw over
    [0, 3] (twice the lumped mapping of `twip design`: the harsher reading of Section 3)."""
    import itertools

    from twip_sim import model, params

    p0 = params.load_plant_params("paper")
    pts = list(itertools.product((0.0, 3.0), (0.2, 0.4), (13.0, 15.0))) + [(1.5, 0.3, 14.0)]
    f, l, M = (np.array(v) for v in zip(*pts))
    pb = p0.replace(f_bw=f, l=l, M=M, f_bw_yaw=f * (p0.f_bw_yaw / p0.f_bw))
    return (model.pitch_channel_coeffs if channel == "psi" else model.yaw_channel_coeffs)(pb)


@pytest.mark.parametrize("make,channel", [(balance_design, "psi"), (steering_design, "phi")])
def test_delivered_stable_on_grid_corners_with_delay(make, channel):
    from twip_control.design.sweep import discrete_sweep

    num, den = _corner_plants(channel)
    s = discrete_sweep(num, den, make(), [0.0, 0.0025, 0.005])
    assert s["all_stable"], s["unstable_count"]
    assert s["worst_margin"] > 0.1


def test_paper_model_sign_matches_printed_plants():
    # the controllers are designed on Eq. (3)/(29); the simulated `paper` plant must have the
    # same sign so the same negative-feedback convention holds
    from twip_sim import model, params

    p0 = params.load_plant_params("paper")
    pn, pd = model.pitch_channel_coeffs(p0)
    yn, yd = model.yaw_channel_coeffs(p0)
    assert np.sign(np.ravel(pn)[0]) == np.sign(printed.G_S_NUM[0])
    assert np.sign(np.ravel(yn)[-1]) == np.sign(printed.G_PHI_NUM[0])


def _pitch_modes_corners():
    import itertools

    from twip_bringup.cmd_design import pitch_mode_models
    from twip_sim import params

    p0 = params.load_plant_params("paper")
    pts = list(itertools.product((0.0, 1.5), (0.2, 0.4), (13.0, 15.0)))
    f, l, M = (np.array(v) for v in zip(*pts))
    return (pitch_mode_models(p0),
            pitch_mode_models(p0.replace(f_bw=f, l=l, M=M, f_bw_yaw=f * (p0.f_bw_yaw / p0.f_bw))))


def test_cascade_with_outer_loops_stable():
    # Eq. (15) velocity PI and Eq. (19) position P around the delivered balance loop, discrete,
    # ZOH + delay: stable on the nominal and the grid corners; with ncfsyn's near-origin pair
    # kept as is, the velocity loop has a slow unstable mode (docs/design.md)
    from twip_control.design.cascade import cascade_check

    nominal, corners = _pitch_modes_corners()
    args = (0.0335, 0.0335, 0.09, [0.0, 0.005])
    for models in (nominal, corners):
        r = cascade_check(models, balance_controller(), *args, margins=False)
        assert all(v["all_stable"] for v in r.values()), r
    r = cascade_check(nominal, balance_controller({"balance": {"origin_pair": "keep"}}), *args,
                      margins=True)
    assert r["balance"]["all_stable"] and not r["velocity"]["all_stable"]
    assert 1.0 < r["velocity"]["max_spectral_radius"] < 1.001      # slow: about +0.005 rad/s


def test_cascade_delivered_outer_loops_with_speed_filter():
    # the shipped outer loops (config/design.yaml; the 0.2 s speed low-pass and the momentum
    # speed w = v + lambda dpsi of config/control.yaml) around the delivered balance loop: stable
    # on the nominal and the corners, better phase margin than Eq. (15) has. On the wheel speed
    # (lambda = 0) the filter is needed: without it the same gains feed the balance loop's fast
    # wheel-speed corrections back into psi_ref and the linear cascade is unstable; the momentum
    # speed does not carry them (the motor torque cancels in it), and the unfiltered loop is
    # stable too (the filter stays for the IMU sample age, docs/simulation.md)
    from twip_control.cores.config import load_control_config
    from twip_control.design.cascade import cascade_check, closed_loop_matrices
    from twip_control.design.config import load_design_config

    c = load_design_config()
    cas = load_control_config()["cascade"]
    tc, lev = cas["velocity"]["speed_filter_tc_s"], cas["momentum_lever_m"]
    assert tc > 0 and lev > 0
    args = (c["velocity"]["kp"], c["velocity"]["ki"], c["position"]["kp"], [0.0, 0.005])
    nominal, corners = _pitch_modes_corners()
    K = balance_controller()
    kw = {"speed_filter_tc_s": tc, "momentum_lever_m": lev}
    r = cascade_check(corners, K, *args, margins=False, **kw)
    assert all(v["all_stable"] for v in r.values()), r
    r = cascade_check(nominal, K, *args, margins=True, **kw)
    assert all(v["all_stable"] for v in r.values()), r
    # on w the velocity loop's gain margin is +25.5 dB (on v it was +5.3 dB, docs/design.md)
    assert r["velocity"]["worst_phase_margin_deg"] > 40 and r["velocity"]["worst_gain_margin_db"] > 15
    assert r["position"]["worst_gain_margin_db"] > 10
    A, B, C = nominal["position"]

    def rho(**k):
        return np.max(np.abs(np.linalg.eigvals(
            closed_loop_matrices(A, B, C, K, *args[:3], "position", 0.0, **k)[0])))
    assert rho(speed_filter_tc_s=tc) < 1 < rho()
    assert rho(momentum_lever_m=lev) < 1 and rho(**kw) < 1
    with pytest.raises(ValueError, match="momentum_lever_m"):
        rho(momentum_lever_m=-0.1)


def test_origin_pair_reflect_keeps_magnitude():
    from twip_control.design.lti import remove_real_pair, zeros

    keep = balance_design({"balance": {"origin_pair": "keep"}})
    refl = balance_design()
    w = np.logspace(-4, 3, 30)
    assert np.allclose(np.abs(refl.Ks.freqresp(w)), np.abs(keep.Ks.freqresp(w)), rtol=1e-6)
    z = zeros(refl.Ks)
    assert np.all(z.real < 0)                            # no right-half-plane zero left
    assert np.sign(refl.K_disc.dc_gain()) != np.sign(keep.K_disc.dc_gain())
    with pytest.raises(ValueError, match=r"design\.balance\.origin_pair"):
        balance_design({"balance": {"origin_pair_rad_s": 1e-5}})
    rem = remove_real_pair(keep.Ks, 0.02, mode="remove")
    assert rem.n == keep.Ks.n - 1


@pytest.mark.parametrize("make", [balance_design, steering_design])
def test_the_discrete_disk_margin_is_python_control_s(make):
    """The sweep's disk margin of the discrete loop (ZOH, 5 ms delay, the delivered K_disc) is
    python-control's symmetric one (skew 0): it was reported at half its value."""
    import control

    from twip_control.design.discrete import freq_grid, zoh_delay
    from twip_control.design.report import _rows_of
    from twip_control.design.sweep import discrete_sweep
    d = make()
    s = discrete_sweep(*_rows_of(d.plant), d, [0.005])
    g = zoh_delay(d.plant, d.dt, 0.005)
    loop = control.ss(d.K_disc.A, d.K_disc.B, d.K_disc.C, d.K_disc.D, d.dt) * \
        control.ss(g.A, g.B, g.C, g.D, d.dt)
    alpha = control.disk_margins(loop, freq_grid(d.dt, 4000), skew=0.0)[0]
    assert s["worst_disk_margin"] == pytest.approx(float(alpha), rel=1e-3)
