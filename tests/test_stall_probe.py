"""The bench's machine-stall probes (one pinned process per CPU) see a real pause (SIGSTOP for
150 ms) of the CPU whose probe stopped, and misses line up with the gaps."""
import os
import signal
import subprocess
import sys
import time


def test_stall_probe_reports_a_pause_of_one_cpu_with_its_steal():
    """A probe per CPU: stopping the CPU-1 probe for 150 ms is a gap on CPU 1 only."""
    from twip_bringup.stall_probe import StallProbe
    cpus = sorted(os.sched_getaffinity(0))
    with StallProbe(period_s=0.005, threshold_s=0.03, cpus=cpus) as p:
        assert set(p.procs) == set(cpus)
        for c, proc in p.procs.items():  # each child pinned to its CPU
            assert os.sched_getaffinity(proc.pid) == {c}
        time.sleep(0.2)
        stopped = cpus[-1]
        os.kill(p.procs[stopped].pid, signal.SIGSTOP)
        time.sleep(0.15)
        os.kill(p.procs[stopped].pid, signal.SIGCONT)
        time.sleep(0.05)
    out = p.summary()
    assert out["threshold_ms"] == 30.0 and out["cpus"] == cpus and len(out["nice"]) == 1
    worst = out["per_cpu"][str(stopped)]
    assert worst["count"] >= 1 and worst["worst_ms"] >= 140.0, out
    for c in cpus[:-1]:  # the other CPUs' probes ran on (a pause of the VM may show, shorter)
        assert out["per_cpu"][str(c)]["worst_ms"] < worst["worst_ms"], out
    # the gap is in the merged list too, as (end monotonic s, length s)
    assert any(g >= 0.14 and end <= time.monotonic() for end, g in p.gaps)
    # steal is a number (s) or None where /proc/stat has no steal column, never garbage
    for end, gap, steal in p.by_cpu[stopped]:
        assert steal is None or steal >= 0.0


def test_stall_probe_children_exit_when_the_parent_does():
    """A killed bench leaves no probe behind: the children stop on their stdin's EOF."""
    code = ("import sys, time\n"
            "from twip_bringup.stall_probe import StallProbe\n"
            "p = StallProbe(cpus=[0]).__enter__()\n"
            "print(p.procs[0].pid, flush=True)\n"
            "time.sleep(60)\n")
    parent = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    child = None
    try:
        child = int(parent.stdout.readline())
        parent.kill()
        parent.wait(timeout=10)
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline and _alive(child):
            time.sleep(0.05)
        assert not _alive(child), f"probe {child} outlived its parent"
    finally:
        if parent.poll() is None:
            parent.kill()
            parent.wait(timeout=10)
        if child is not None and _alive(child):
            os.kill(child, signal.SIGKILL)


def _alive(pid):
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(") ")[1][0] != "Z"
    except FileNotFoundError:
        return False


def test_misses_are_attributed_to_the_probe_gaps_that_overlap_them():
    from twip_bringup.graph_bench import attribute_misses
    dt = 0.025
    sent = [100.0 + k * dt for k in range(40)]
    fresh = [1.0] * 40
    for k in (10, 11, 30):  # a burst at a pause, and one miss of the graph's own
        fresh[k] = 0.0
    gaps = [(100.0 + 10 * dt + 0.05, 0.05)]  # the probe overslept 50 ms while sample 10 waited
    got = attribute_misses(sent, fresh, gaps, dt)
    assert got == {"misses": 3, "in_stalls": 2, "outside_stalls": 1,
                   "outside_at_s": [round(30 * dt, 3)]}
    # no probe gap: nothing is explained
    assert attribute_misses(sent, fresh, [], dt)["outside_stalls"] == 3
    # a gap long before does not explain a later miss
    assert attribute_misses(sent, fresh, [(99.0, 0.04)], dt)["in_stalls"] == 0
    assert attribute_misses(sent, [1.0] * 40, gaps, dt)["misses"] == 0
