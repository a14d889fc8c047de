"""`twip sim`: run one scenario offline (the same cores as the ROS graph) and report.

    twip sim --scenario NAME [--params paper|table1] [--balance-point DEG] [--seed N]
             [--plot FILE] [--json] [--no-noise] [--set KEY=VALUE]... [--paper-outer-loops]

--json prints one object: scenario, params, seed, balance_point_deg, metrics (psi:
rise_time_s, settling_time_s, overshoot_deg, mae_deg, rmse_deg; position: overshoot_mm, mae_mm,
rmse_mm; plus the scenario's figures, e.g. steady_speed_mps, turn_rate_dps, stop_distance_m for
walk_assist, final_error_m, final_heading_error_deg for goto), samples, wall_s, realtime_factor.
"""
from __future__ import annotations

import json
import sys


def add_parser(sub):
    from twip_sim.scenarios import SCENARIOS

    from twip_bringup import cli_types as T
    p = sub.add_parser("sim", help="run a scenario in the offline closed-loop simulator",
                       description=__doc__.split("\n\n")[0])
    p.add_argument("--scenario", required=True, choices=sorted(SCENARIOS))
    p.add_argument("--params", type=T.param_set, default="paper",
                   help="plant parameter set: the NAME of a config/plant_NAME.yaml "
                        "(default paper; table1 is the paper's Table 1)")
    p.add_argument("--balance-point", type=T.balance_point_deg, default=None, metavar="DEG",
                   help="centre-of-gravity offset in degrees, inside the fall angle "
                        "(default: the scenario's, 1 deg)")
    p.add_argument("--seed", type=T.seed, default=0,
                   help=f"sensor-noise seed, 0..{T.SEED_MAX}")
    p.add_argument("--no-noise", action="store_true", help="sensor noise and bias off")
    p.add_argument("--plot", type=T.image_file, metavar="FILE",
                   help="write the paper-style figure (PNG; a missing folder is created)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", type=T.set_item,
                   help="override a parameter, e.g. design.velocity.kp=0.2, "
                        "cascade.velocity.speed_filter_tc_s=0.2, plant_sim.actuation_delay_s=0.005")
    p.add_argument("--paper-outer-loops", action="store_true",
                   help="the paper's printed outer loops C_v (Eq. 15), C_p (Eq. 19), no speed "
                        "low-pass, instead of the delivered ones (docs/simulation.md)")
    p.add_argument("--json", action="store_true", help="print the JSON summary")
    p.set_defaults(func=run)


def _fmt(v, unit=""):
    if v is None:
        return "-"
    if isinstance(v, bool):
        return str(v)
    return f"{v:.4g}{unit}"


def run(args) -> int:
    from twip_sim import offline, plots
    noise = False if args.no_noise else None
    sets = (list(offline.paper_outer_loop_sets()) if args.paper_outer_loops else []) + args.set
    try:
        design, control, sim = offline.parse_sets(sets, no_noise=args.no_noise)
        kw = dict(params=args.params, seed=args.seed, noise=noise, design_cfg=design,
                  control_overrides=control, sim_overrides=sim)
        res = offline.run(args.scenario, balance_point_deg=args.balance_point, **kw)
    except ValueError as e:
        print(f"twip sim: {offline.name_the_set(str(e), sets)}", file=sys.stderr)
        return 2
    out = res.summary()
    out["outer_loops"] = "paper" if args.paper_outer_loops else "delivered"
    out["overrides"] = sets
    if args.plot:
        results = [res]
        if args.scenario == "balance":  # Fig. 4 shows balance point 0 and 1 deg side by side
            other = 0.0 if res.balance_point_deg != 0.0 else 1.0
            results = sorted([res, offline.run("balance", balance_point_deg=other, **kw)],
                             key=lambda r: r.balance_point_deg)
        out["plot"] = plots.plot(results, args.plot)
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    m = out["metrics"]
    print(f"scenario {out['scenario']} (params {out['params']}, seed {out['seed']}, balance point "
          f"{out['balance_point_deg']:g} deg): {out['samples']} samples in {out['wall_s']:.3f} s "
          f"({out['realtime_factor']:.0f}x real time)")
    print("  psi: " + ", ".join(f"{k} {_fmt(v)}" for k, v in m["psi"].items()))
    print("  position: " + ", ".join(f"{k} {_fmt(v)}" for k, v in m["position"].items()))
    extra = {k: v for k, v in m.items() if k not in ("psi", "position")}
    print("  " + ", ".join(f"{k} {_fmt(v)}" for k, v in extra.items()))
    if args.plot:
        print(f"  plot: {out['plot']}")
    return 0
