"""`twip bench`: the speed figures and targets of issues 3, 4 and 5, measured here and now.

Benchmarks, not tests: they take minutes, depend on the machine's load, and print what they
measured against the target, with a pass/fail column. ``--json`` gives the numbers under the
keys the issues name: {latency_ms: {p50, p99}, lockstep_rtf, startup_s, cpu_percent: {node: %},
missed_deadlines, offline_rtf, sweep_s, design_s, ...} and ``middleware_floor`` (the same
graph with no work in it, a reference and not a target: {lockstep_rtf, latency_ms, minimal},
twip_bringup.middleware_floor); ``--soak`` adds the issue-6 soak
(``soak``: missed deadlines, RSS slope per node, bag intact), alone unless ``--only`` is given.
"""
from __future__ import annotations

import json
import os
import platform
import resource
import sys
import time

# (key, target text, check) -- a check gets the measured value and says whether it meets the target
TARGETS = [
    ("design_s", "<= 60 s (issue 3: whole report, 11^3 sweep included)", lambda v: v <= 60.0),
    ("offline_rtf", ">= 500x real time (issue 4: one 15 s scenario)", lambda v: v >= 500.0),
    ("sweep_s", "< 30 s (issue 4: 1331 plants x 15 s)", lambda v: v < 30.0),
    ("latency_ms.p99", "<= 3 ms (issue 5: sensor -> command, realtime)", lambda v: v <= 3.0),
    ("lockstep_rtf", ">= 20x real time (issue 5: walk_assist lockstep)", lambda v: v >= 20.0),
    ("startup_s", "<= 5 s (issue 5: graph start-up)", lambda v: v <= 5.0),
    ("missed_deadlines", "0 (issue 5: realtime run)", lambda v: v == 0),
    ("soak.missed_deadlines", "0 (issue 6: realtime walk-assist soak)", lambda v: v == 0),
    ("soak.balanced", "true (issue 6: balanced through the soak)", lambda v: v is True),
    ("soak.bag.readable", "true (issue 6: bag intact after the soak)", lambda v: v is True),
    ("soak.rss_slope_max_mb_per_h", "<= 10 MB/h per node (issue 6: no memory growth)",
     lambda v: v <= 10.0),
]


PARTS = ["design", "offline", "graph", "floor"]
REALTIME_MAX_S = 1e7  # plant_sim's duration_s parameter range (twip_sim.nodes.plant_sim SPECS)


def add_parser(sub):
    from twip_bringup import cli_types as T
    p = sub.add_parser("bench", help="measure the speed targets (design, offline sim, sweep, "
                                     "graph) and the middleware floor")
    p.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    p.add_argument("--only", choices=PARTS, action="append",
                   help="run only these parts (repeatable; default: all). floor: the "
                        "middleware floor, the graph's processes and topics with no work in "
                        "them (twip_bringup.middleware_floor)")
    p.add_argument("--realtime-s", type=T.float_in(0.0, REALTIME_MAX_S, lo_open=True),
                   default=None, metavar="S",
                   help="length of the realtime graph run for latency and missed deadlines "
                        "(default 30; the issue's figure is a 10-minute run: 600); needs the "
                        "graph part")
    p.add_argument("--soak", action="store_true",
                   help="run the realtime walk-assist soak with random handrail forces "
                        "(alone, unless --only names parts to run with it)")
    p.add_argument("--soak-minutes", type=T.float_in(0.0, REALTIME_MAX_S / 60.0, lo_open=True),
                   default=None, metavar="M",
                   help="soak length in minutes, > 0 (default 30, the issue's figure); needs "
                        "--soak")
    p.set_defaults(func=run)


def _get(d: dict, dotted: str):
    for part in dotted.split("."):
        if not isinstance(d, dict) or part not in d:
            return None
        d = d[part]
    return d


def _say(msg: str) -> None:
    print(f"[bench] {msg}", file=sys.stderr, flush=True)


def _design() -> dict:
    from twip_bringup.cmd_design import design_report
    t0 = time.perf_counter()
    design_report("paper")
    return {"design_s": time.perf_counter() - t0}


def _offline() -> dict:
    from twip_sim import bench
    _say("offline: loading the compiled plant kernels (the first time in a new venv numba "
         "compiles them, 2-5 s here) ...")
    load_s = bench.kernel_load_seconds()
    _say(f"offline: kernels loaded in {load_s:.1f} s (not part of the figures below); one 15 s "
         "position_hold run, best of 5 ...")
    rtf = bench.offline_rtf()
    _say(f"offline: {rtf:.0f}x real time; now the 1331-plant sweep ...")
    return {"kernel_load_s": load_s, "offline_rtf": rtf, "sweep_s": bench.sweep_seconds()}


def _graph(realtime_s: float) -> dict:
    from twip_bringup import graph_bench
    _say(f"graph: realtime run of {realtime_s:g} s, lockstep walk_assist, start-up ...")
    return graph_bench.bench(realtime_s)


def _soak(minutes: float) -> dict:
    from twip_bringup.soak import soak
    _say(f"soak: {minutes:g} min realtime walk-assist with random handrail forces ...")
    res = soak(60.0 * minutes, seed=0, progress=_say)
    return {"soak": {k: v for k, v in res.items() if k != "rss_series"}}


REALTIME_S_DEFAULT = 30.0
SOAK_MINUTES_DEFAULT = 30.0


def check_options(args) -> list:
    """The parts to run; an option that no chosen part would use is refused (UsageError naming
    it and what it needs) rather than ignored."""
    from twip_bringup.cli_types import UsageError
    parts = args.only or (PARTS if not args.soak else [])
    if args.soak_minutes is not None and not args.soak:
        raise UsageError(f"--soak-minutes {args.soak_minutes:g} needs --soak (without it no "
                         "soak runs)")
    if args.realtime_s is not None and "graph" not in parts:
        why = ("--soak alone runs only the soak: add --only graph" if args.soak and not args.only
               else f"--only {' --only '.join(parts)} leaves it out: add --only graph")
        raise UsageError(f"--realtime-s {args.realtime_s:g} needs the graph part ({why})")
    if args.realtime_s is None:
        args.realtime_s = REALTIME_S_DEFAULT
    if args.soak_minutes is None:
        args.soak_minutes = SOAK_MINUTES_DEFAULT
    return parts


def run(args) -> int:
    parts = check_options(args)
    figures: dict = {"machine": {"cpus": os.cpu_count(), "python": platform.python_version(),
                                 "load_avg_1min": os.getloadavg()[0]}}
    t0 = time.perf_counter()
    if "design" in parts:
        _say("design: twip design report (11^3 sweep included) ...")
        figures.update(_design())
    if "offline" in parts:
        figures.update(_offline())
    if "graph" in parts:
        from twip_bringup.launcher import NodeDied
        try:
            figures.update(_graph(args.realtime_s))
        except (NodeDied, TimeoutError) as e:  # a benchmark run that failed measures nothing
            print(f"twip bench: graph run failed: {e}", file=sys.stderr)
            return 1
        figures["realtime_run_s"] = args.realtime_s
    if "floor" in parts:
        from twip_bringup import middleware_floor
        _say("floor: the skeleton graph (same processes and topics, no work), lockstep "
             f"{middleware_floor.LOCKSTEP_SAMPLES} samples, realtime "
             f"{middleware_floor.REALTIME_SAMPLES * middleware_floor.PERIOD_NS / 1e9:g} s ...")
        try:
            figures["middleware_floor"] = middleware_floor.floor(progress=_say)
        except (RuntimeError, TimeoutError) as e:
            print(f"twip bench: middleware floor run failed: {e}", file=sys.stderr)
            return 1
    if args.soak:
        figures.update(_soak(args.soak_minutes))
    # peak RSS of this process (design + offline work run in-process)
    figures["bench_peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    figures["wall_s"] = time.perf_counter() - t0
    verdicts = {}
    for key, text, ok in TARGETS:
        v = _get(figures, key)
        if v is not None:
            verdicts[key] = {"value": v, "target": text, "met": bool(ok(v))}
    figures["targets"] = verdicts
    if args.json:
        print(json.dumps(figures, indent=1, default=float))
    else:
        width = max([6] + [len(k) for k in verdicts])
        print(f"{'figure':{width}s} {'measured':>9s}  {'met':4s} target")
        for key, v in verdicts.items():
            val = v["value"]
            shown = f"{val:.3g}" if isinstance(val, float) else str(val)
            print(f"{key:{width}s} {shown:>9s}  {'yes' if v['met'] else 'NO':4s} {v['target']}")
        cpu = figures.get("cpu_percent")
        if cpu:
            print("cpu per node (% of one core, realtime run): "
                  + ", ".join(f"{n} {p:.1f}" for n, p in sorted(cpu.items())))
        fl = figures.get("middleware_floor")
        if fl:
            for name, f in (("this graph", fl), ("minimal graph", fl["minimal"])):
                print(f"middleware floor, {name} with no work ({f['processes']} processes): "
                      f"lockstep {f['lockstep_rtf']:.1f}x, realtime p50 "
                      f"{f['latency_ms']['p50']:.2f} / p99 {f['latency_ms']['p99']:.2f} ms")
            print("(reference figures, not targets: what the processes and messages cost with no "
                  "work in them; a graph target the floor misses is out of reach here)")
        if figures.get("machine_stalls"):
            from twip_bringup.stall_probe import summary_line
            print(summary_line(figures["machine_stalls"], figures.get("missed_attribution")))
        if "soak" in figures:
            from twip_bringup.soak import summary_lines
            print("\n".join(summary_lines(figures["soak"])))
        print(f"machine: {figures['machine']}; bench wall {figures['wall_s']:.1f} s")
    return 0 if all(v["met"] for v in verdicts.values()) else 1
