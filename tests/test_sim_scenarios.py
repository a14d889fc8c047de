"""Each scenario's behaviour (issue 4), offline, paper parameters, noise on, balance point 1 deg.

Two outer-loop tunings are checked: the delivered default (config/design.yaml design.velocity /
design.position; config/control.yaml's 0.2 s speed low-pass, 0.15 s tracking time and the
momentum speed) and the paper's printed
C_v = 0.0335 (s + 1)/s, C_p = 0.09 (Eq. 15, 19: design.paper_outer_loops,
offline.paper_outer_loop_sets()). Where a tuning misses a stated behaviour the test is a strict
xfail that says why, so it turns red the day the behaviour is reached and the marker must go.
"""
import math

import numpy as np
import pytest

from table2 import table2_ok

from twip_sim import offline

DELIVERED = (None, None, None)
PAPER = offline.parse_sets(offline.paper_outer_loop_sets())
NOMINAL = offline.parse_sets(offline.NOMINAL_OUTER_LOOPS)
# the balance loop without its catch (cores/balance.py), and so the delivered gains on the wheel
# speed v, with the old tracking time (the integral time) and with the delivered 0.15 s: the
# velocity loop's share of the overshoot alone
NO_CATCH_SET = ("cascade.balance.catch_offset_deg=0.0",)
NO_CATCH = offline.parse_sets(NO_CATCH_SET)
ON_V = offline.parse_sets(offline.WHEEL_SPEED_LOOP + NO_CATCH_SET)
ON_V_TT = offline.parse_sets(("cascade.momentum_lever_m=0.0",) + NO_CATCH_SET)
_cache = {}

XF_VELOCITY_LOOP = ("Eq. (15) C_v gives the velocity loop a damping ratio of about 0.2 on this "
                    "plant (v' ~ 5 m/s^2/rad x psi): speed overshoots ~80 %, stops take metres")
XF_POSITION = ("the delivered tuning keeps C_p at 0.5 so that all 1331 plants settle; psi settles "
               "at ~2.15 s with the robot still ~140 mm behind the hold point, and the return "
               "waits for the velocity integrator to learn the 1 deg balance point, so P "
               "MAE/RMSE after settling are 19/35 mm; the nominal-tuned outer loops reach "
               "4.4/7.3 mm but leave 415 plants unsettled (docs/simulation.md)")


def sim(name, tuning, **kw):
    key = (name, id(tuning), tuple(sorted(kw.items())))
    if key not in _cache:
        d, c, s = tuning
        _cache[key] = offline.run(name, design_cfg=d, control_overrides=c, sim_overrides=s, **kw)
    return _cache[key]


def test_balance_fig4_drifts_only_when_the_balance_point_differs():
    r1 = sim("balance", DELIVERED)
    r0 = sim("balance", DELIVERED, balance_point_deg=0.0)
    for r in (r0, r1):
        assert r.metrics["balanced"]
        assert np.min(r.rec["v_psi"][:4]) == -5.0  # saturated at first (Fig. 4d, 4g)
        assert np.max(np.abs(r.rec["v_psi"][8:])) < 5.0  # and not after 0.2 s
        tail = r.rec["t"] > 10
        assert abs(np.degrees(np.mean(r.rec["psi"][tail]))) < 0.2  # psi -> psi_ref = 0
    # CoG 1 deg behind the axle: constant backward acceleration ~ g-ish * 1 deg (Fig. 4f)
    assert -0.12 < r1.metrics["drift_accel_mps2"] < -0.06
    assert abs(r0.metrics["drift_accel_mps2"]) < 0.01


@pytest.mark.parametrize("tuning", [DELIVERED, PAPER], ids=["delivered", "paper"])
def test_velocity_fig6_finds_the_balance_point(tuning):
    m = sim("velocity", tuning).metrics
    assert m["balanced"]
    assert abs(m["final_psi_ref_deg"] - 1.0) < 0.1
    assert m["final_speed_mps"] < 0.02


def test_position_hold_delivered_meets_table2_psi_bounds():
    m = sim("position_hold", DELIVERED).metrics
    ok = table2_ok(m)
    assert m["balanced"]
    assert all(ok[k] for k in ("rise", "settling", "psi_mae", "psi_rmse")), m


def test_position_hold_delivered_position_overshoot_within_table2():
    """P overshoot = how far the robot comes back past the hold point after the recovery
    roll-back (metrics.position_overshoot; the reading of Table 2 that fits both places)."""
    m = sim("position_hold", DELIVERED).metrics
    assert table2_ok(m)["p_overshoot"], m["position"]
    assert m["position_max_excursion_mm"] > 100  # the roll-back itself (>= ~107 mm, physics)


def test_momentum_speed_keeps_the_outer_loops_out_of_the_catch():
    """On the wheel speed (the loop delivered before, with either tracking time) the velocity
    loop sees the catch's 1.5 m/s roll-back and leans psi_ref to its 3 deg limit (overshoot
    > 5 deg); on the momentum speed (the default) the overshoot is under 2 deg, below the
    balance loop's own bump, and the robot rolls back less."""
    m0, m0tt, m1 = (sim("position_hold", t).metrics for t in (ON_V, ON_V_TT, NO_CATCH))
    assert m0["psi"]["overshoot_deg"] > 5.0 and m0tt["psi"]["overshoot_deg"] > 5.0
    assert m1["psi"]["overshoot_deg"] < 2.0
    assert m1["position_max_excursion_mm"] < m0["position_max_excursion_mm"] - 5.0
    bal = sim("balance", NO_CATCH).metrics["psi"]["overshoot_deg"]
    assert m1["psi"]["overshoot_deg"] < bal


def test_position_hold_psi_overshoot_within_table2_by_the_balance_catch():
    """Table 2's 0.97 deg psi overshoot, with the other psi bounds, on five noise seeds: the
    balance loop's catch (cores/balance.py) aims 1 deg behind upright for the first 0.2 s.
    Without it the loop's own bump after the -5 V saturation gives 1.64 deg."""
    for seed in range(5):
        m = sim("position_hold", DELIVERED, seed=seed).metrics
        ok = table2_ok(m)
        assert all(ok[k] for k in ("psi_overshoot", "rise", "settling", "psi_mae",
                                   "psi_rmse", "p_overshoot")), (seed, m)
    m0 = sim("position_hold", NO_CATCH).metrics
    assert m0["psi"]["overshoot_deg"] > 1.5 and not table2_ok(m0)["psi_overshoot"]


@pytest.mark.xfail(strict=True, reason=XF_POSITION)
def test_position_hold_delivered_position_errors_within_table2():
    ok = table2_ok(sim("position_hold", DELIVERED).metrics)
    assert ok["p_mae"] and ok["p_rmse"]


def test_position_hold_nominal_tuning_meets_table2_position_errors():
    """The nominal-plant tuning (docs/simulation.md) meets P MAE/RMSE, at the price of
    robustness (not every plant of the grid settles with it)."""
    m = sim("position_hold", NOMINAL).metrics
    ok = table2_ok(m)
    assert all(ok[k] for k in ("rise", "settling", "psi_mae", "psi_rmse", "p_mae", "p_rmse")), m


# one requirement per strict xfail, so each miss the docs state is shown on its own (measured
# with `twip sim --paper-outer-loops --json`: settling 13.9 s, P MAE 32 mm; go-to 1.40 m and
# 179.8 deg off; walk 0.73 m/s, stop 1.87 m)
@pytest.mark.xfail(strict=True, reason=XF_VELOCITY_LOOP)
@pytest.mark.parametrize("key", ["settling", "p_mae"])
def test_position_hold_paper_gains_settle_within_table2(key):
    assert table2_ok(sim("position_hold", PAPER).metrics)[key]


def test_position_hold_paper_gains_balance_and_settle():
    m = sim("position_hold", PAPER).metrics
    assert m["balanced"] and m["psi"]["settling_time_s"] is not None


def test_goto_fig12_delivered_reaches_and_stays():
    m = sim("goto", DELIVERED).metrics
    assert m["balanced"]
    assert m["max_final_error_m"] <= 0.02  # over the last 10 s
    assert m["max_final_heading_error_deg"] <= 1.0


@pytest.mark.parametrize("goal_deg", [(1.0, 0.0, 90.0),    # a final turn: 108 mm off before
                                      (-0.5, 0.0, 90.0),   # behind, within 3 radii: 498 mm
                                      (0.0, 0.15, 0.0),    # close, sideways: 150 mm
                                      (-1.0, 0.0, 0.0)])   # behind, then turn round: 44 mm
def test_goto_reaches_goals_whose_heading_is_not_the_approach_bearing(goal_deg):
    # cores/goto.py: the goal heading is turned to on the spot once there; the whole loop
    # (plant, sensors with noise, cascade, steering) within 2 cm and 1 deg over the last 10 s
    import dataclasses
    from twip_sim import scenarios
    gx, gy, gyaw = goal_deg
    sc = dataclasses.replace(scenarios.get("goto"), duration_s=80.0,
                             goal=(10.0, gx, gy, math.radians(gyaw)))
    r = offline.run(sc).rec
    last = r["t"] >= 70.0
    assert np.max(np.hypot(r["x"] - gx, r["y"] - gy)[last]) <= 0.02
    heading = np.degrees(np.abs(np.angle(np.exp(1j * (r["phi"] - math.radians(gyaw))))))
    assert np.max(heading[last]) <= 1.0


@pytest.mark.xfail(strict=True, reason=XF_VELOCITY_LOOP)
@pytest.mark.parametrize("key,bound", [("max_final_error_m", 0.02),
                                       ("max_final_heading_error_deg", 1.0)])
def test_goto_fig12_paper_gains(key, bound):
    assert sim("goto", PAPER).metrics[key] <= bound


def test_walk_assist_fig14_delivered():
    r = sim("walk_assist", DELIVERED)
    m = r.metrics
    assert m["balanced"]
    assert 0.36 <= m["steady_speed_mps"] <= 0.44  # 15 N -> 0.4 m/s +- 10 %
    assert -17.25 <= m["turn_rate_dps"] <= -12.75  # -0.5 N m -> 15 deg/s right, +- 15 %
    assert m["turn_drift_m"] < 0.3  # on the spot (F = 0 below the 2 N threshold)
    assert m["stop_distance_m"] <= 0.5  # let go: stops within 0.5 m
    assert m["hold_drift_m"] < 0.1 and m["hold_speed_mps"] < 0.1  # then holds position
    # and does not roll back towards the walker (0.37 m without the stop logic, test below)
    assert m["release_rollback_m"] < 0.15
    w = (r.rec["t"] > 11) & (r.rec["t"] < 16)
    assert np.all(r.rec["force"][w] == 0.0)  # Eq. (32): F_r < 2 N
    assert abs(math.degrees(r.rec["phi"][-1]) + 90.0) < 10.0  # a 90 deg right turn


WITHOUT_STOP_LOGIC = offline.parse_sets(("cascade.position.stop_decel_mps2=0",
                                          "cascade.velocity.restore_balance_point_after_walk=false"))


def test_walk_assist_release_rolls_back_without_the_stop_logic():
    # the hold point left behind by the command and the lean learnt against the walker's push
    # (cores/position.py, cores/velocity.py): without them the robot stops sooner, then rolls
    # back towards the walker
    m = sim("walk_assist", WITHOUT_STOP_LOGIC).metrics
    assert m["stop_distance_m"] <= 0.5 and m["release_rollback_m"] > 0.3


def test_walk_assist_paper_gains_turn_on_the_spot():
    m = sim("walk_assist", PAPER).metrics
    assert m["balanced"]
    assert -17.25 <= m["turn_rate_dps"] <= -12.75


@pytest.mark.xfail(strict=True, reason=XF_VELOCITY_LOOP)
@pytest.mark.parametrize("part", ["speed", "stop"])
def test_walk_assist_paper_gains_speed_and_stop(part):
    m = sim("walk_assist", PAPER).metrics
    if part == "speed":
        assert 0.36 <= m["steady_speed_mps"] <= 0.44
    else:
        assert m["stop_distance_m"] <= 0.5


def test_seeded_runs_are_deterministic():
    a = offline.run("position_hold", seed=4)
    b = offline.run("position_hold", seed=4)
    c = offline.run("position_hold", seed=5)
    assert np.array_equal(a.rec["v_left"], b.rec["v_left"])
    assert not np.array_equal(a.rec["v_left"], c.rec["v_left"])


def test_push_at_handrail_height_is_absorbed():
    r = sim("push", DELIVERED)
    m = r.metrics
    assert m["balanced"]
    assert np.max(r.rec["p"]) > 0.2  # the 30 N x 0.2 s push moves the robot forward
    assert abs(r.rec["p"][-1]) < 0.3 and m["final_speed_mps"] < 0.1  # and it comes back
