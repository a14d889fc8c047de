"""The research prototype of docs/simulation.md ("Second prototype", "Third round") still shows
what the docs say it measured: tools/research/recovery_prototype.py, position_hold, seed 0 only
(the docs' 10-seed ranges come from the script's command line, not from these tests).

- the high catch gain rings into a Nyquist limit cycle on the BNO055's alternating 0/5 ms
  sample age, and is calm when the IMU model runs at 1000 Hz (no age; noise off);
- with the balance point estimated, the position errors meet Table 2 Place 1 while the psi
  overshoot and the settling time do not (why it is not shipped);
- third round (state observer, angular-momentum estimate, PTOS governor): with the balance point
  given every Table 2 Place 1 bound is met on seed 0; with it estimated all but the settling
  time are.
"""
import importlib.util
import pathlib

import numpy as np
import pytest

from table2 import table2_ok

ROOT = pathlib.Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def proto():
    spec = importlib.util.spec_from_file_location(
        "recovery_prototype", ROOT / "tools" / "research" / "recovery_prototype.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _nyquist_swing(res, rec, t0=2.5, t1=6.0):
    """Mean |V_psi(k) - V_psi(k-1)| over [t0, t1] while the prototype (not the delivered
    cascade) commands: a +-5 V limit cycle gives up to 10 V."""
    end = min(t1, rec.t_handover or t1)
    assert end - t0 >= 0.5, f"hand-over at {rec.t_handover} s leaves no window"
    t, v = res.rec["t"], res.rec["v_psi"]
    m = (t >= t0) & (t < end)
    return float(np.mean(np.abs(np.diff(v[m]))))


def test_high_catch_gain_rings_on_the_imu_sample_age(proto):
    _, ringing, rec_r = proto.run(0, **proto.PRESETS["high_gain"])
    _, calm, rec_c = proto.run(0, **proto.PRESETS["high_gain_imu1000"])
    assert _nyquist_swing(ringing, rec_r) > 3.0
    assert _nyquist_swing(calm, rec_c) < 0.5


def test_estimated_balance_point_trades_settling_for_position(proto):
    m, _, _ = proto.run(0, **proto.PRESETS["estimated"])
    psi, pos = m["psi"], m["position"]
    assert pos["mae_mm"] <= 8.9 and pos["rmse_mm"] <= 9.3          # Table 2 Place 1: met
    assert 0.97 < psi["overshoot_deg"] < 1.2                        # missed, by ~0.1 deg
    assert psi["settling_time_s"] > 2.84                            # missed


def _misses(m):
    return sorted(k for k, ok in table2_ok(m).items() if not ok)


def test_observer_round_meets_table2_only_with_the_balance_point_given(proto):
    given, _, _ = proto.run(0, **proto.PRESETS["observer_given"])
    estimated, _, _ = proto.run(0, **proto.PRESETS["observer_estimated"])
    assert _misses(given) == []
    assert _misses(estimated) == ["settling"]
