"""`twip sweep`: the 11^3 plant grid of Section 3 x balance points x seeds through position_hold.

    twip sweep [--json] [--params paper] [--balance-points 0 1] [--seeds 0] [--hist FILE]
               [--limit N] [--no-noise] [--set KEY=VALUE]... [--paper-outer-loops]

--json prints {plants, runs, balanced, settled (plants that balanced / settled in every one of
their runs), balanced_runs, settled_runs, worst: metrics (as `twip sim --json`),
worst_position_run, wall_s, kernel_load_s, ...}. ``wall_s`` is the sweep's; loading the
compiled plant kernel comes before it and is ``kernel_load_s`` (the first run in a new venv:
numba compiling it, a few seconds here, once).
"""
from __future__ import annotations

import json
import sys


def add_parser(sub):
    from twip_bringup import cli_types as T
    p = sub.add_parser("sweep", help="robustness sweep over the 1331-plant grid (vectorized)",
                       description=__doc__.split("\n\n")[0])
    p.add_argument("--params", type=T.param_set, default="paper",
                   help="plant parameter set around which the grid is built: the NAME of a "
                        "config/plant_NAME.yaml (default paper)")
    p.add_argument("--balance-points", type=T.balance_point_deg, nargs="+", default=[0.0, 1.0],
                   metavar="DEG", help="balance points, deg, inside the fall angle, distinct")
    p.add_argument("--seeds", type=T.seed, nargs="+", default=[0], metavar="N",
                   help=f"sensor-noise seeds, 0..{T.SEED_MAX}, distinct")
    p.add_argument("--limit", type=T.positive_int, default=None, metavar="N",
                   help="first N >= 1 plants only (quick look)")
    p.add_argument("--no-noise", action="store_true", help="sensor noise and bias off")
    p.add_argument("--hist", type=T.optional_image_file, default="sweep_hist.png",
                   metavar="FILE", help="histogram PNG (default sweep_hist.png; '' for none; "
                                        "a missing folder is created)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", type=T.set_item,
                   help="parameter override as in `twip sim --set`")
    p.add_argument("--paper-outer-loops", action="store_true",
                   help="the paper's printed C_v (Eq. 15), C_p (Eq. 19) instead of the delivered")
    p.add_argument("--json", action="store_true",
                   help="print one JSON object (docs/simulation.md) instead of the table")
    p.set_defaults(func=run)


def run(args) -> int:
    from twip_sim import offline, sweep
    for opt, vals in (("--balance-points", args.balance_points), ("--seeds", args.seeds)):
        dup = sorted({v for v in vals if vals.count(v) > 1})
        if dup:  # a repeated run would count twice in balanced_runs / runs
            print(f"twip sweep: {opt} {' '.join(f'{v:g}' for v in vals)}: repeated value(s) "
                  f"{', '.join(f'{v:g}' for v in dup)}", file=sys.stderr)
            return 2
    sets = (list(offline.paper_outer_loop_sets()) if args.paper_outer_loops else []) + args.set
    n = len(args.balance_points) * len(args.seeds)
    try:  # a bad --set or --params is refused before this announcement, in one line
        out = sweep.run(args.params, tuple(args.balance_points), tuple(args.seeds),
                        limit=args.limit, noise=False if args.no_noise else None,
                        hist_path=args.hist or None, sets=sets,
                        announce_start=lambda: print(
                            f"twip sweep: the grid x {len(args.balance_points)} balance point(s)"
                            f" x {len(args.seeds)} seed(s) through position_hold ({n} batch "
                            "run(s); ~3-5 s each here)", file=sys.stderr),
                        announce_compile=lambda: print(
                            "twip sweep: compiling the plant kernel first (a new venv or a "
                            "changed _kernel.py: a few seconds, once; numba caches it) ...",
                            file=sys.stderr))
    except ValueError as e:
        print(f"twip sweep: {offline.name_the_set(str(e), sets)}", file=sys.stderr)
        return 2
    if out["kernel_load_s"] > 2.0:
        print(f"twip sweep: loading the plant kernel took {out['kernel_load_s']:.1f} s (not in "
              "wall_s)", file=sys.stderr)
    if args.limit is not None and args.limit > out["plants"]:
        print(f"twip sweep: note: --limit {args.limit} is more than the grid's {out['plants']} "
              "plants: all of them ran", file=sys.stderr)
    out["outer_loops"] = "paper" if args.paper_outer_loops else "delivered"
    if args.json:
        print(json.dumps(out, indent=2))
        if out.get("histogram"):  # stdout is the JSON: say where the file went
            print(f"twip sweep: histogram written to {out['histogram']}", file=sys.stderr)
    else:
        print(f"{out['plants']} plants x {len(out['balance_points_deg'])} balance points x "
              f"{len(out['seeds'])} seeds = {out['runs']} runs in {out['wall_s']:.1f} s: "
              f"{out['balanced']}/{out['plants']} plants balanced, {out['settled']} settled "
              f"({out['balanced_runs']}/{out['runs']} runs balanced)")
        print(f"worst: {json.dumps(out['worst'])}")
        if out.get("histogram"):
            print(f"histogram: {out['histogram']}")
    return 0 if out["balanced_runs"] == out["runs"] else 1
