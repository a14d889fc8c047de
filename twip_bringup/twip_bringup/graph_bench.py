"""Measurements of the node graph for `twip bench` (issue 5 item 9); each starts a real graph.

- ``realtime_latency``: sensor-to-command latency in realtime mode -- wall time from plant_sim
  publishing sample k to the motor command stamped t_k arriving back (p50/p99 ms), missed
  deadlines and CPU per node at the control rate;
- ``lockstep_rtf``: simulated seconds per wall second of a lockstep walk_assist run;
- ``startup``: seconds from spawning the processes until every node is in the ROS graph, and
  until plant_sim sends sample 0 (every node has matched its topics).

Targets (issue 5): p99 <= 3 ms, lockstep >= 20x real time, start-up <= 5 s, no missed deadline.
"""
from __future__ import annotations

import time
from typing import Optional

from twip_bringup import launcher as L
from twip_bringup.stall_probe import StallProbe


def _quiet(line: str) -> None:
    pass


def attribute_misses(sent_s, fresh, gaps, period_s: float, margin_s: Optional[float] = None,
                     listed: int = 20) -> dict:
    """Which missed deadlines of a realtime run fall in a pause of the machine.

    ``sent_s``: per sample, when it left plant_sim (CLOCK_MONOTONIC, the run record's
    ``sent_wall_s``); ``fresh``: 1 where its own command was applied, 0 for a miss
    (``cmd_fresh``); ``gaps``: stall_probe.StallProbe.gaps, (end, length) on the same clock.
    Sample k's command is due one period after it left; a miss is *in a stall* when a probe
    gap overlaps [sent_k - margin, sent_k + period + margin] (margin default one period: the
    samples rushed out right after a pause are due at once). Misses the probe cannot explain
    (including those of pauses shorter than its threshold) count as outside: the graph's own.

    Returns {misses, in_stalls, outside_stalls, outside_at_s: [s after sample 0, first
    ``listed``]}.
    """
    import numpy as np
    sent = np.asarray(sent_s, dtype=float)
    miss = np.flatnonzero(np.asarray(fresh, dtype=float) == 0.0)
    margin = period_s if margin_s is None else margin_s
    spans = np.array([(end - gap, end) for end, gap in gaps], dtype=float).reshape(-1, 2)
    inside = []
    for k in miss:
        lo, hi = sent[k] - margin, sent[k] + period_s + margin
        inside.append(bool(np.any((spans[:, 0] <= hi) & (spans[:, 1] >= lo))))
    inside = np.array(inside, dtype=bool)
    out_k = miss[~inside]
    t0 = sent[0] if sent.size else 0.0
    return {"misses": int(miss.size), "in_stalls": int(inside.sum()),
            "outside_stalls": int(out_k.size),
            "outside_at_s": [round(float(sent[k] - t0), 3) for k in out_k[:listed]]}


def realtime_latency(duration_s: float = 10.0, scenario: str = "walk_assist",
                     seed: int = 0) -> dict:
    """{latency_ms: {p50, p99, max, n}, missed_deadlines, cpu_percent: {node: %}, startup_s,
    machine_stalls: StallProbe.summary() over the run}."""
    import tempfile
    with tempfile.TemporaryDirectory(prefix="twip_bench_") as d:
        with StallProbe() as probe:
            res = L.run_graph(scenario, "realtime", seed=seed, run_dir=d,
                              duration_s=duration_s, log=_quiet)
        rec, info = L.load_record(res.record)
    return {"latency_ms": res.info.get("latency_ms"),
            "missed_deadlines": res.info.get("missed_deadlines"),
            "cpu_percent": res.cpu_percent, "startup_s": res.startup_s,
            "duration_s": duration_s, "machine_stalls": probe.summary(),
            "missed_attribution": attribute_misses(rec["sent_wall_s"], rec["cmd_fresh"],
                                                   probe.gaps, info["dt"])}


def lockstep_rtf(scenario: str = "walk_assist", duration_s: float = 0.0, seed: int = 0) -> dict:
    """{lockstep_rtf, samples, wall_s, missed_deadlines, cpu_percent, startup_s}."""
    import tempfile
    with tempfile.TemporaryDirectory(prefix="twip_bench_") as d:
        res = L.run_graph(scenario, "lockstep", seed=seed, run_dir=d, duration_s=duration_s,
                          log=_quiet)
    info = res.info
    sim_s = info["samples"] * info["dt"]
    return {"lockstep_rtf": sim_s / info["wall_s"], "samples": info["samples"],
            "wall_s": info["wall_s"], "missed_deadlines": info["missed_deadlines"],
            "cpu_percent": res.cpu_percent, "startup_s": res.startup_s,
            "latency_ms": info.get("latency_ms")}


def startup(repeats: int = 1) -> dict:
    """{startup_s: to all nodes in the graph, ready_s: to sample 0} (best of ``repeats``)."""
    import tempfile
    best: Optional[dict] = None
    for _ in range(repeats):
        with tempfile.TemporaryDirectory(prefix="twip_bench_") as d:
            t0 = time.monotonic()
            marks = {}

            def log(line, t0=t0, marks=marks):
                if L.START_MARK in line and "ready" not in marks:
                    marks["ready"] = time.monotonic() - t0

            res = L.run_graph("position_hold", "lockstep", run_dir=d, duration_s=0.1, log=log)
        r = {"startup_s": res.startup_s, "ready_s": marks.get("ready")}
        if best is None or r["startup_s"] < best["startup_s"]:
            best = r
    return best


def bench(realtime_s: float = 10.0) -> dict:
    """All graph figures in the `twip bench --json` shape (without the offline ones)."""
    rt = realtime_latency(realtime_s)
    ls = lockstep_rtf()
    st = startup()
    return {"latency_ms": {"p50": rt["latency_ms"]["p50"], "p99": rt["latency_ms"]["p99"]},
            "lockstep_rtf": ls["lockstep_rtf"], "startup_s": st["startup_s"],
            "ready_s": st["ready_s"], "cpu_percent": rt["cpu_percent"],
            "missed_deadlines": rt["missed_deadlines"],
            "machine_stalls": rt["machine_stalls"],
            "missed_attribution": rt["missed_attribution"],
            "lockstep_missed_deadlines": ls["missed_deadlines"]}


if __name__ == "__main__":
    import json
    import sys
    print(json.dumps(bench(float(sys.argv[1]) if sys.argv[1:] else 10.0), indent=1))
