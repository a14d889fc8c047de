"""Table 2 / Eq. (20)-(21) metrics on signals with known answers."""
import math

import numpy as np
import pytest

from twip_sim import metrics as MX


def test_first_order_step():
    t = np.linspace(0, 15, 15001)
    tau = 0.5
    psi = math.radians(-9.5) * np.exp(-t / tau)  # -9.5 deg -> 0, no overshoot
    m = MX.table2(t, psi, np.zeros_like(t), psi_target=0.0)
    assert m["psi"]["rise_time_s"] == pytest.approx(tau * math.log(9), abs=2e-3)
    # |psi| <= 0.475 deg (5 %) from t = tau ln 20 on
    assert m["psi"]["settling_time_s"] == pytest.approx(tau * math.log(20), abs=2e-3)
    assert m["psi"]["overshoot_deg"] == 0.0
    ts = m["psi"]["settling_time_s"]
    # Eq. (20): mean of |e| over [t_s, T]
    exact = 9.5 * tau * (math.exp(-ts / tau) - math.exp(-15 / tau)) / (15 - ts)
    assert m["psi"]["mae_deg"] == pytest.approx(exact, rel=1e-3)


def test_overshoot_and_position_errors():
    t = np.linspace(0, 10, 10001)
    psi = np.radians(np.where(t < 1, -9.5 + 10.5 * t, 1.0))  # ramps to +1 deg, target 0
    p = 0.01 * np.sin(2 * math.pi * t)  # +-10 mm
    m = MX.table2(t, psi, p, psi_target=0.0)
    assert m["psi"]["overshoot_deg"] == pytest.approx(1.0)
    assert m["psi"]["settling_time_s"] is None and m["psi"]["mae_deg"] is None
    m = MX.table2(t, psi, p, psi_target=math.radians(1.0))
    assert m["position"]["overshoot_mm"] == pytest.approx(10.0, rel=1e-6)
    # after settling (t >= ~1 s): MAE of a sine = 2A/pi, RMSE = A/sqrt(2) (whole periods)
    assert m["position"]["mae_mm"] == pytest.approx(20 / math.pi, rel=0.02)
    assert m["position"]["rmse_mm"] == pytest.approx(10 / math.sqrt(2), rel=0.02)


def test_default_target_is_the_tail_mean_and_worst_case():
    t = np.linspace(0, 10, 1001)
    psi = np.radians(1.0 - 10.5 * np.exp(-t / 0.3))
    m = MX.table2(t, psi, np.zeros_like(t))
    assert m["psi_target_deg"] == pytest.approx(1.0, abs=1e-6)
    w = MX.worst_case([m, MX.table2(t, 2 * psi, np.zeros_like(t))])
    assert w["psi"]["rise_time_s"] == m["psi"]["rise_time_s"]
    with pytest.raises(ValueError, match="one length"):
        MX.table2(t, psi[:-1], t)


def test_worst_case_takes_the_larger_value_and_none_is_worst():
    # psi = b (1 - 10.5 exp(-t/0.3)) deg settles to b: |e| = 10.5 b exp(-t/0.3) <= 0.475 deg
    # from t = 0.3 ln(10.5 b / 0.475) on, so the run twice as large settles later
    t = np.linspace(0, 10, 100001)
    runs = [MX.table2(t, np.radians(b * (1.0 - 10.5 * np.exp(-t / 0.3))), np.zeros_like(t))
            for b in (1.0, 2.0)]
    ts = [0.3 * math.log(10.5 * b / MX.BAND_DEG) for b in (1.0, 2.0)]
    assert [r["psi"]["settling_time_s"] for r in runs] == [pytest.approx(x, abs=2e-4) for x in ts]
    for order in (runs, runs[::-1]):
        w = MX.worst_case(order)
        assert w["psi"]["settling_time_s"] == pytest.approx(ts[1], abs=2e-4)
        assert w["psi"]["settling_time_s"] == runs[1]["psi"]["settling_time_s"]
        assert w["psi"]["mae_deg"] == max(r["psi"]["mae_deg"] for r in runs)
        assert w["psi"]["mae_deg"] == runs[1]["psi"]["mae_deg"] > runs[0]["psi"]["mae_deg"]
    # a run that never settles has settling_time_s, mae and rmse None: "None counts as worst"
    # (module doc: unavailable values are None), whichever position it has in the list;
    # the values both runs have are still the larger one
    t2 = np.linspace(0, 10, 10001)
    never = MX.table2(t2, np.radians(np.where(t2 < 1, -9.5 + 10.5 * t2, 1.0)),
                      0.02 * np.sin(2 * math.pi * t2), psi_target=0.0)
    assert never["psi"]["settling_time_s"] is None and never["position"]["mae_mm"] is None
    assert never["psi"]["overshoot_deg"] == pytest.approx(1.0)
    for order in ([runs[0], never], [never, runs[0]]):
        w = MX.worst_case(order)
        for grp, key in (("psi", "settling_time_s"), ("psi", "mae_deg"), ("psi", "rmse_deg"),
                         ("position", "mae_mm"), ("position", "rmse_mm")):
            assert w[grp][key] is None, (grp, key)
        assert w["psi"]["overshoot_deg"] == pytest.approx(1.0)  # runs[0] has 0
        assert w["position"]["overshoot_mm"] == pytest.approx(20.0, rel=1e-6)
        # rise times by hand: 0.3 ln 9 (runs[0]) and 0.8 * 9.5 / 10.5 (the ramp's): the larger
        assert runs[0]["psi"]["rise_time_s"] == pytest.approx(0.3 * math.log(9), abs=2e-4)
        assert w["psi"]["rise_time_s"] == pytest.approx(0.8 * 9.5 / 10.5, abs=2e-3)


def test_position_overshoot_is_past_the_hold_point():
    # the recovery rolls the robot 100 mm back, it comes back 11 mm past the hold point and
    # settles 9 mm ahead of it (the shape Table 2 Place 1 describes: 11 mm, MAE 8.9 mm)
    t = np.linspace(0, 15, 15001)
    p = np.where(t < 1, -0.1 * np.sin(math.pi * t), 0.0)
    p = p + np.where(t >= 1, 0.009 + 0.002 * np.exp(-(t - 1) / 0.2), 0.0)
    psi = np.radians(-9.5) * np.exp(-t / (1.0 / math.log(20)))  # settles at t = 1 s
    m = MX.table2(t, psi, p, psi_target=0.0)
    assert m["position"]["overshoot_mm"] == pytest.approx(11.0, abs=0.05)
    assert m["position_max_excursion_mm"] == pytest.approx(100.0, abs=0.05)
    assert m["position"]["mae_mm"] == pytest.approx(9.0, abs=0.1)
    # never crossing back: no overshoot; rolling forward first: the overshoot is behind
    assert MX.table2(t, psi, np.minimum(p, 0.0), psi_target=0.0)["position"]["overshoot_mm"] == 0.0
    assert MX.table2(t, psi, -p, psi_target=0.0)["position"]["overshoot_mm"] == pytest.approx(11.0, abs=0.05)


def test_non_finite_samples_are_never_read_as_settled_and_nan_is_the_worst_after_none():
    from twip_sim.metrics import fall_figures, settling_time, table2, worst_case
    t = np.arange(200) * 0.025
    psi = np.radians(-9.5) * np.exp(-t / 0.2)
    psi[-50:] = np.nan  # NaN compared False, so it counted as inside the band
    assert settling_time(t, psi, math.radians(0.475)) is None
    m = table2(t, psi, np.zeros_like(t), psi_target=0.0)
    assert m["psi"]["settling_time_s"] is None and math.isnan(m["psi"]["overshoot_deg"])
    good = {"psi": {"mae_deg": 1.0}, "position": {"mae_mm": 2.0}}
    bad = {"psi": {"mae_deg": math.nan}, "position": {"mae_mm": 2.0}}
    for order in ([good, bad], [bad, good]):  # max([1, nan]) is 1, max([nan, 1]) nan
        assert math.isnan(worst_case(order)["psi"]["mae_deg"])
    assert fall_figures(psi) == {"balanced": False, "max_abs_psi_deg": pytest.approx(9.5)}
    assert fall_figures(np.radians([0.0, 29.0]))["balanced"] is True
    assert fall_figures(np.radians([0.0, -30.01]))["balanced"] is False
