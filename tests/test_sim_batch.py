"""The vectorized sweep path is bit-identical to one-plant runs (same cores, same order)."""
import dataclasses

import numpy as np

from twip_sim import offline
from twip_sim import scenarios as SC
from twip_sim.params import PlantParams, load_plant_params


def test_batch_equals_scalar_runs_bit_for_bit():
    sc = dataclasses.replace(SC.get("position_hold"), duration_s=4.0)
    base = load_plant_params("paper")
    plants = [base, base.replace(l=0.4, M=15.0), base.replace(f_bw=3.0)]
    seeds, bps = [11, 12, 13], [0.0, 1.0, 0.5]
    b = offline.run_batch(sc, PlantParams.stack(plants), seeds, bps)
    for i, (p, s, bp) in enumerate(zip(plants, seeds, bps)):
        r = offline.run(sc, params=p, seed=s, balance_point_deg=bp)
        assert np.array_equal(b["v_left"][:, i], r.rec["v_left"])
        assert np.array_equal(b["v_right"][:, i], r.rec["v_right"])
        for key in ("psi", "p", "v", "phi"):  # p, v, phi came one sample late (views)
            assert np.array_equal(b[key][:, i], r.rec[key]), key
    assert not np.array_equal(b["v_left"][:, 0], b["v_left"][:, 1])


def test_sweep_grid_covers_section_3():
    from twip_sim.sweep import grid
    g, axes = grid(load_plant_params("paper"))
    assert len(g.M) == 1331
    assert axes["f_bw"][[0, -1]].tolist() == [0.0, 3.0]
    assert axes["l"][[0, -1]].tolist() == [0.2, 0.4]
    assert axes["M"][[0, -1]].tolist() == [13.0, 15.0]


def test_small_sweep_summary():
    from twip_sim import sweep
    out = sweep.run(balance_points_deg=(1.0,), seeds=(0,), limit=4)
    assert out["plants"] == 4 and out["runs"] == 4
    assert out["balanced"] == 4
    assert set(out["worst"]) == {"psi", "position"}
    assert set(out["worst"]["psi"]) == {"rise_time_s", "settling_time_s", "overshoot_deg",
                                       "mae_deg", "rmse_deg"}


def test_the_sweeps_wall_time_leaves_out_loading_the_kernel(monkeypatch):
    """A fresh install's first sweep compiles the plant kernel (a few seconds here): that is reported
    as kernel_load_s, not inside wall_s (the < 30 s target is the sweep's). The compile cannot
    be repeated here at will, so a kernel load that takes 1 s stands in for it; the real load
    still runs (it returns the real kernel's load time plus the second)."""
    import time
    from twip_sim import _kernel, sweep
    calls = []

    def slow_load(parallel=False, announce=None):
        calls.append(parallel)
        time.sleep(1.0)
        return 1.0 + _kernel.load(parallel, announce)

    monkeypatch.setattr(sweep, "load_kernel", slow_load)
    t0 = time.perf_counter()
    out = sweep.run(balance_points_deg=(0.0, 1.0), seeds=(0,), limit=40)
    total = time.perf_counter() - t0
    assert calls == [True]  # 80 runs: the batch takes the parallel kernel (PARALLEL_MIN 64)
    assert out["kernel_load_s"] >= 1.0
    assert out["wall_s"] >= out["sim_wall_s"] > 0
    assert out["wall_s"] <= total - 1.0 + 1e-6, (out["wall_s"], total)


def test_grid_corners_balance_and_settle_delivered_and_paper():
    """The extreme plants of the 11^3 grid (f_bw 0/1.5/3, l 0.2/0.4, M 13/15) through
    position_hold at balance point 1 deg, with the delivered and the paper's outer loops (the
    full grid is `twip sweep`: 1331 of 1331 with either)."""
    import math
    from twip_sim import metrics as MX
    base = load_plant_params("paper")
    corners = [base.replace(f_bw=f, l=l, M=m) for f in (0.0, 1.5, 3.0) for l in (0.2, 0.4)
               for m in (13.0, 15.0)]
    n = len(corners)
    for sets in ((), offline.paper_outer_loop_sets()):
        d, c, s = offline.parse_sets(sets)
        rec = offline.run_batch("position_hold", PlantParams.stack(corners), list(range(n)),
                                [1.0] * n, design_cfg=d, control_overrides=c)
        psi = rec["psi"]
        assert np.all(np.abs(psi) < math.radians(30))
        for i in range(n):
            assert MX.settling_time(rec["t"], psi[:, i] - math.radians(1.0),
                                    math.radians(0.475)) is not None, (sets, i)


def _short_walk():
    """walk_assist shortened: hands on at 0.5-1 s, 15 N until 4 s, let go, 8 s in all."""
    return dataclasses.replace(
        SC.get("walk_assist"), name="short_walk", duration_s=8.0,
        hand_keyframes=((0.5, 0.0, 0.0), (1.0, 7.5, 7.5), (4.0, 7.5, 7.5), (4.0001, 0.0, 0.0),
                        (8.0, 0.0, 0.0)),
        windows={"walk": (2.5, 4.0), "release": (4.0, 8.0), "hold": (7.0, 8.0)})


def test_batch_walk_release_equals_scalar_runs():
    # the stop logic after a walk (cores/position.py stop_dir, cores/velocity.py walk_edge) has
    # a batch form: each plant of a batch gets what its one-plant run gets. Walking runs agree
    # to rounding, not bit for bit (the difference, 1e-16 V, starts with the walk command, also
    # with the stop logic off)
    sc = _short_walk()
    base = load_plant_params("paper")
    plants = [base, base.replace(l=0.4, M=15.0), base.replace(f_bw=3.0, l=0.2)]
    seeds, bps = [21, 22, 23], [1.0, 0.0, 1.0]
    b = offline.run_batch(sc, PlantParams.stack(plants), seeds, bps)
    for i, (p, s, bp) in enumerate(zip(plants, seeds, bps)):
        r = offline.run(sc, params=p, seed=s, balance_point_deg=bp)
        for key in ("v_left", "v_ref", "psi_ref"):
            assert np.allclose(b[key][:, i], r.rec[key], rtol=0, atol=1e-9), (i, key)
        assert np.abs(r.rec["v_ref"]).max() > 0.3  # it did walk


def test_letting_go_holds_without_rolling_back_on_the_grid_corners():
    # walk_assist on the 27 plants of the 3 x 3 x 3 grid of Section 3's ranges, balance point
    # 1 deg: every plant stops within 0.5 m and rolls back less than 0.16 m (on all 1331 plants,
    # measured with a script: at most 0.38 m / 0.12 m; before the stop logic 0.29 m / 0.40 m)
    from twip_sim.metrics import roll_back
    from twip_sim.sweep import grid
    base = load_plant_params("paper")
    plants, _ = grid(base, cfg={"sweep": {"sections": 2}})
    n = len(plants.M)
    off = offline.parse_sets(("cascade.position.stop_decel_mps2=0",
                              "cascade.velocity.restore_balance_point_after_walk=false"))
    roll = {}
    for key, (d, c, s) in (("on", (None, None, None)), ("off", off)):
        rec = offline.run_batch("walk_assist", plants, list(range(n)), np.full(n, 1.0),
                                design_cfg=d, control_overrides=c, sim_overrides=s)
        t, p, v, psi = rec["t"], rec["p"], rec["v"], rec["psi"]
        assert np.all(np.abs(psi) < np.radians(30)), key  # all balanced
        ahead = p[t >= 25.0] - p[t >= 25.0][0]
        roll[key] = roll_back(p[t >= 25.0], v[t >= 25.0][0])
        if key == "on":
            assert np.abs(ahead).max() < 0.5
            assert np.abs(v[t >= 31.0]).max() < 0.1
    assert roll["on"].max() < 0.16
    assert np.median(roll["off"]) > 0.25 > np.median(roll["on"]) + 0.1
