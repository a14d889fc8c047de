"""Machine-stall probes: is a realtime miss the graph's, or did the machine stop running us?

One small process per CPU, pinned to it (``os.sched_setaffinity``), sleeps ``period_s`` again and
again and keeps every oversleep longer than ``threshold_s`` together with the CPU's *steal time*
over it (``/proc/stat``, the time the hypervisor ran something else while this vCPU wanted to
run). A process per CPU, because a thread of one process sees only the vCPU it happens to run on:
the graph's processes sit on both, and a pause of either stalls the sample chain. A gap with
steal is the host's doing; a gap without steal on an otherwise idle CPU is a pause the guest
kernel does not account (or a CPU hogged by runnable tasks above the probe's share).

Each probe stops when its stdin closes (the parent exits or leaves the ``with``), then prints its
gaps as one JSON line. CLOCK_MONOTONIC is one clock for every process, so the gaps line up with
plant_sim's ``sent_wall_s`` (graph_bench.attribute_misses).
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Iterable, Optional

#: niceness the probes ask for (best effort: needs CAP_SYS_NICE; the summary reports what they got)
PROBE_NICE = -10
#: jiffies per second of /proc/stat (USER_HZ)
_HZ = os.sysconf("SC_CLK_TCK")


def _steal_s(fd: int, cpu: int) -> Optional[float]:
    """Steal seconds of ``cpu`` so far (8th value of its /proc/stat line), None if unreadable."""
    try:
        text = os.pread(fd, 1 << 16, 0).decode()
    except OSError:
        return None
    tag = f"cpu{cpu} "
    for line in text.splitlines():
        if line.startswith(tag):
            f = line.split()
            return int(f[8]) / _HZ if len(f) > 8 else None
    return None


def probe_cpu(cpu: int, period_s: float, threshold_s: float, stop_fd: int = 0) -> list:
    """The probe loop (run in the pinned child): [(end monotonic s, gap s, steal s), ...] until
    ``stop_fd`` is readable (EOF)."""
    import select
    os.sched_setaffinity(0, {cpu})
    try:  # ahead of the graph in CFS, so a gap is a pause of the CPU, not the probe's share
        os.setpriority(os.PRIO_PROCESS, 0, PROBE_NICE)
    except OSError:  # not permitted (no CAP_SYS_NICE): keep the default, summary says so
        pass
    gaps: list = []
    stat = os.open("/proc/stat", os.O_RDONLY)
    try:
        last, steal0 = time.monotonic(), _steal_s(stat, cpu)
        print(f"ready {os.getpriority(os.PRIO_PROCESS, 0)}", flush=True)
        while not select.select([stop_fd], [], [], period_s)[0]:
            now, steal = time.monotonic(), _steal_s(stat, cpu)
            if now - last > threshold_s:
                d = None if steal is None or steal0 is None else round(steal - steal0, 3)
                gaps.append((now, now - last, d))
            last, steal0 = now, steal
    finally:
        os.close(stat)
    return gaps


class StallProbe:
    """Context manager: one probe process per CPU of ``cpus`` (default: the CPUs this process
    may run on). ``gaps`` after the ``with``: [(end monotonic s, gap s), ...] over every CPU,
    sorted (the shape graph_bench.attribute_misses reads); ``by_cpu`` keeps the steal too."""

    def __init__(self, period_s: float = 0.005, threshold_s: float = 0.03,
                 cpus: Optional[Iterable[int]] = None):
        self.period, self.threshold = period_s, threshold_s
        self.cpus = sorted(os.sched_getaffinity(0) if cpus is None else cpus)
        self.gaps: list = []
        self.by_cpu: dict = {}
        self.procs: dict = {}
        self.nice: dict = {}

    def __enter__(self):
        pkg_root = str(Path(__file__).resolve().parents[1])
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(
            [pkg_root] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]))
        code = ("import json, sys\nfrom twip_bringup.stall_probe import probe_cpu\n"
                f"g = probe_cpu(int(sys.argv[1]), {self.period!r}, {self.threshold!r})\n"
                "print(json.dumps(g), flush=True)\n")
        for c in self.cpus:
            self.procs[c] = subprocess.Popen([sys.executable, "-c", code, str(c)], env=env,
                                             stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                             text=True)
        for c, p in self.procs.items():
            line = p.stdout.readline().split()
            if line[:1] == ["ready"] and len(line) == 2:
                self.nice[c] = int(line[1])
            else:
                self._close()
                raise RuntimeError(f"stall probe on CPU {c} did not start (said {line!r})")
        return self

    def _close(self) -> None:
        for c, p in self.procs.items():
            try:
                out, _ = p.communicate(timeout=5.0)  # closes stdin: the probe's stop signal
            except (OSError, subprocess.TimeoutExpired):  # a stopped or hung probe
                p.kill()
                p.wait()
                out = ""
            try:  # the last line is the JSON list; a probe that was killed left none
                self.by_cpu[c] = [tuple(g) for g in json.loads(out.strip().splitlines()[-1])]
            except (ValueError, IndexError):
                self.by_cpu[c] = []
        self.gaps = sorted((end, gap) for g in self.by_cpu.values() for end, gap, _ in g)

    def __exit__(self, *exc):
        self._close()
        return False

    def summary(self) -> dict:
        """{count, worst_ms, threshold_ms, cpus, nice, per_cpu: {cpu: {count, worst_ms, with_steal,
        steal_ms}}}: with_steal counts gaps over which the hypervisor accounted steal time."""
        per = {}
        for c, g in self.by_cpu.items():
            st = [s for _, _, s in g if s]
            per[str(c)] = {"count": len(g),
                           "worst_ms": round(1e3 * max(x[1] for x in g), 1) if g else 0.0,
                           "with_steal": len(st), "steal_ms": round(1e3 * sum(st), 1)}
        g = [x[1] for x in self.gaps]
        return {"count": len(g), "worst_ms": round(1e3 * max(g), 1) if g else 0.0,
                "threshold_ms": round(1e3 * self.threshold, 1), "cpus": self.cpus,
                "nice": sorted(set(self.nice.values())), "per_cpu": per}

    def listing(self, t0: float) -> list:
        """Every gap as [end s after ``t0`` (monotonic), length ms, cpu, steal ms or None]."""
        return sorted([round(end - t0, 3), round(1e3 * gap, 1), c,
                       None if st is None else round(1e3 * st, 1)]
                      for c, g in self.by_cpu.items() for end, gap, st in g)


def summary_line(stalls: dict, attribution: Optional[dict] = None) -> str:
    """One line for people: StallProbe.summary() (and graph_bench.attribute_misses)."""
    per = "; ".join(f"CPU {c}: {v['count']} (worst {v['worst_ms']:g} ms, {v['with_steal']} with "
                    f"steal)" for c, v in stalls.get("per_cpu", {}).items())
    nice = ",".join(str(n) for n in stalls.get("nice", [])) or "?"
    line = (f"machine stalls (a pinned probe per CPU, nice {nice}): {stalls['count']} gaps > "
            f"{stalls['threshold_ms']:g} ms, worst {stalls['worst_ms']:g} ms ({per})")
    if attribution:
        line += (f"; missed deadlines in them: {attribution['in_stalls']} of "
                 f"{attribution['misses']}")
    return line
