"""The ROS lockstep run equals the offline run: same motor-command stream, same metrics.

Every node runs as its own process over real DDS; plant_sim advances a sample only when the
motor command stamped with it has arrived. The offline simulator runs the same cores in the same
order (twip_sim.offline), so the streams must agree to 1e-9 V (they agree exactly).
"""
import numpy as np
import pytest

from twip_bringup import launcher as L
from twip_sim import offline
from twip_sim.nodes.plant_sim import get_scenario


def _offline(scenario, duration, seed):
    res = offline.run(get_scenario(scenario, duration), seed=seed)
    info = {"scenario": res.scenario, "params": res.params, "seed": res.seed,
            "balance_point_deg": res.balance_point_deg, "dt": res.dt, "wall_s": res.wall_s,
            "windows": {k: list(v) for k, v in res.windows.items()}}
    return res.rec, info


@pytest.mark.parametrize("scenario,duration,seed", [
    ("walk_assist", 4.0, 3),   # push on the handrail from t = 2 s: intent -> walk
    ("goto", 10.5, 1),         # the goal arrives at t = 10 s: goal + odometry path
    ("position_hold", 3.0, 2),  # psi(0) = -9.5 deg: the balance loop's catch (cores/balance.py)
])
def test_lockstep_graph_equals_offline(tmp_path, scenario, duration, seed):
    run = L.run_graph(scenario, "lockstep", seed=seed, run_dir=tmp_path, duration_s=duration,
                      log=lambda line: None)
    rec, info = L.load_record(run.record)
    off, off_info = _offline(scenario, duration, seed)
    n = len(off["t"])
    assert info["samples"] == n and len(rec["t"]) == n
    assert info["missed_deadlines"] == 0
    for key in ("v_left", "v_right"):
        diff = np.max(np.abs(rec[key] - off[key]))
        assert diff <= 1e-9, f"{key}: max abs difference {diff} V"
    np.testing.assert_array_equal(rec["psi"], off["psi"])
    np.testing.assert_array_equal(rec["psi_ref"], off["psi_ref"])
    np.testing.assert_array_equal(rec["w"], off["w"])  # /cascade/state's momentum speed
    assert L.metrics_of(rec, info) == L.metrics_of(off, off_info)
    if scenario == "goto":  # the goal was acted on: the robot turned towards it
        assert abs(off["yaw_rate_ff"][-1]) > 0 or abs(rec["phi"][-1]) > 1e-3
