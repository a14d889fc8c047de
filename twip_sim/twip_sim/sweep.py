"""Robustness sweep: the 11^3 plant grid of Section 3 through ``position_hold``, vectorized.

Grid (config/design.yaml ``design.sweep``): f_bw in [0, 3] N m s/rad, l in [0.2, 0.4] m,
M in [13, 15] kg, ten sections each -> 1331 plants, crossed with balance-point offsets and
sensor-noise seeds. The range goes straight into the per-motor f_bw, and the yaw channel's
f_bw_yaw stays nominal (``params.section3_grid``, which ``twip design`` uses, halves the range
per motor and scales f_bw_yaw with it): the harsher pitch set; position_hold excites yaw only
through sensor noise (docs/simulation.md). All runs advance together: one batched PlantSimCore (compiled kernel, both
CPU cores) and the same control cores holding (N,) states (offline.run_batch, bit-identical to
one-plant runs). A run is *balanced* if |psi| stays below 30 deg, *settled* if psi ends and
stays within the 0.475 deg band around its balance point (Table 2's settling definition).
"""
from __future__ import annotations

import math
import time

import numpy as np

from . import metrics as MX
from . import offline
from ._kernel import load as load_kernel
from ._kernel import uses_parallel

FALL_DEG = MX.FALL_DEG  # the fall angle of every caller (twip_sim.metrics)


def grid(base, cfg=None):
    """Batched PlantParams of the 11^3 grid around ``base`` (and the grid axes)."""
    from twip_control.design.config import load_design_config
    sw = load_design_config(cfg)["sweep"]
    n = sw["sections"] + 1
    axes = {k: np.linspace(sw[k][0], sw[k][1], n) for k in ("f_bw", "l", "M")}
    F, L, Mm = np.meshgrid(axes["f_bw"], axes["l"], axes["M"], indexing="ij")
    return base.replace(f_bw=F.ravel(), l=L.ravel(), M=Mm.ravel()), axes


def run(params="paper", balance_points_deg=(0.0, 1.0), seeds=(0,), scenario="position_hold",
        limit: int | None = None, noise=None, hist_path=None, sets=(),
        announce_compile=None, announce_start=None) -> dict:
    """The sweep summary: {plants, runs, balanced, settled, worst, wall_s, ...}.

    ``balanced`` / ``settled`` count plants that balanced / settled in all their runs (every
    balance point and seed); ``balanced_runs`` / ``settled_runs`` count runs. ``wall_s`` leaves
    out ``kernel_load_s``, loading the compiled plant kernel (the first time in a new venv,
    compiling it: a few seconds here, once); ``announce_compile()`` is called before a compile,
    ``announce_start()`` once the parameter set and ``sets`` are known to be good.
    """
    from .params import load_plant_params
    t0 = time.perf_counter()
    base = load_plant_params(params)
    plants, axes = grid(base)
    n_pl = len(plants.M) if limit is None else min(limit, len(plants.M))
    idx = np.arange(n_pl)
    combos = [(bp, s) for bp in balance_points_deg for s in seeds]
    rep = {k: np.tile(np.asarray(getattr(plants, k))[idx], len(combos))
           for k in ("f_bw", "l", "M")}
    batch = base.replace(**rep)
    bps = np.repeat([c[0] for c in combos], n_pl)
    # one noise stream per plant and seed, shared by its balance-point offsets (common random
    # numbers: the offsets are compared on the same noise)
    run_seeds = [int(1_000_003 * c[1] + i) for c in combos for i in idx]
    design, control, sim = offline.parse_sets(sets, no_noise=noise is False)  # before a compile
    if announce_start is not None:
        announce_start()
    load_s = load_kernel(parallel=uses_parallel(len(run_seeds)), announce=announce_compile)
    rec = offline.run_batch(scenario, batch, run_seeds, bps, noise=noise, design_cfg=design,
                            control_overrides=control, sim_overrides=sim)
    t, psi, p = rec["t"], rec["psi"], rec["p"]
    with np.errstate(invalid="ignore"):
        balanced = np.all(np.isfinite(psi), axis=0) & (np.nanmax(np.abs(psi), axis=0)
                                                       < math.radians(FALL_DEG))
    ms = []
    for i in range(psi.shape[1]):
        if balanced[i]:
            ms.append(MX.table2(t, psi[:, i], p[:, i], psi_target=math.radians(bps[i])))
        else:
            ms.append(None)
    settled = np.array([m is not None and m["psi"]["settling_time_s"] is not None for m in ms])
    good = [m for m in ms if m is not None]
    worst = MX.worst_case(good) if good else None
    worst_run = None
    if good:
        over = [m["position"]["overshoot_mm"] if m else math.inf for m in ms]
        k = int(np.argmax([o if math.isfinite(o) else -1 for o in over]))
        worst_run = {"f_bw": float(batch.f_bw[k]), "l": float(batch.l[k]), "M": float(batch.M[k]),
                     "balance_point_deg": float(bps[k]), "seed": run_seeds[k],
                     "position_overshoot_mm": over[k]}
    out = {"scenario": scenario, "params": params, "overrides": list(sets),
           "plants": int(n_pl), "runs": int(len(ms)),
           "balance_points_deg": list(map(float, balance_points_deg)), "seeds": list(seeds),
           # a plant counts as balanced / settled when it is in every one of its runs
           "balanced": int(np.all(balanced.reshape(len(combos), n_pl), axis=0).sum()),
           "settled": int(np.all(settled.reshape(len(combos), n_pl), axis=0).sum()),
           "balanced_runs": int(balanced.sum()), "settled_runs": int(settled.sum()),
           "worst": worst, "worst_position_run": worst_run,
           "sim_wall_s": float(rec["wall_s"]), "wall_s": time.perf_counter() - t0 - load_s,
           "kernel_load_s": load_s}
    if hist_path:
        from .plots import histogram
        vals = {"settling time (s)": [m["psi"]["settling_time_s"] if m and m["psi"][
            "settling_time_s"] is not None else np.nan for m in ms],
            "psi MAE after settling (deg)": [m["psi"]["mae_deg"] if m and m["psi"]["mae_deg"]
                                             is not None else np.nan for m in ms],
            "P overshoot (mm)": [m["position"]["overshoot_mm"] if m else np.nan for m in ms]}
        out["histogram"] = histogram(vals, hist_path, f"{scenario} over {len(ms)} runs "
                                     f"({n_pl} plants x {len(combos)} offsets/seeds)")
    return out
