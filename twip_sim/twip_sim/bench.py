"""Offline speed figures for `twip bench` (issue 4 targets, shown by the bench, not by tests).

- ``offline_rtf()``: one 15 s scenario (position_hold, noise on) run offline, as a multiple of
  real time (target >= 500x on this 2-core machine). The compiled kernel is warmed up first (its
  compilation is cached on disk, but loading it is not part of a run).
- ``sweep_seconds()``: wall time of the full 1331-plant 15 s position_hold sweep (target < 30 s),
  its kernel loaded first.
- ``kernel_load_seconds()``: what loading both compiled kernels took, reported on its own: on
  the first run in a new venv (or after `_kernel.py` changed) it is numba compiling them
  (2-5 s here; 46-56 s before the kernel's inlining was cut), once; before it was split off,
  a fresh install's first `twip bench` put that compile into ``sweep_s`` (34 s, "not met",
  for a 4 s sweep).
"""
from __future__ import annotations

import time


def offline_rtf(scenario: str = "position_hold", repeats: int = 5, clock: str = "wall") -> float:
    """Best-of-``repeats`` simulated seconds per second of one offline run (the per-sample
    loop; building the cores is not part of it). ``clock``: "wall" (perf_counter) or "cpu"
    (process_time: what the run costs, less sensitive to a loaded shared machine)."""
    from . import offline
    offline.run(scenario)  # warm-up: kernel load, config parsing, controller design
    tick = time.perf_counter if clock == "wall" else time.process_time
    best = float("inf")
    sim_s = None
    for _ in range(repeats):
        stack = offline.build(scenario)
        t0 = tick()
        res = offline.run(scenario, stack=stack)
        best = min(best, tick() - t0)
        sim_s = float(res.rec["t"][-1])
    return sim_s / best


def kernel_load_seconds() -> float:
    """Seconds to load (the first time in a new venv: compile) both plant kernels."""
    from ._kernel import load
    return load(parallel=False) + load(parallel=True)


def sweep_seconds(balance_points_deg=(1.0,), seeds=(0,)) -> float:
    """Wall seconds of the 1331-plant position_hold sweep (default one offset, one seed): its
    ``wall_s``, which leaves out loading the compiled kernel."""
    from . import sweep
    return sweep.run(balance_points_deg=balance_points_deg, seeds=seeds)["wall_s"]


def figures() -> dict:
    """The figures under the keys of `twip bench --json` (plus the CPU-time variant)."""
    load_s = kernel_load_seconds()
    return {"kernel_load_s": load_s, "offline_rtf": offline_rtf(),
            "offline_rtf_cpu": offline_rtf(clock="cpu"), "sweep_s": sweep_seconds()}
