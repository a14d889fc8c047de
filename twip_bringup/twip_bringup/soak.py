"""Soak benchmark (issue 6 item 6): minutes of realtime walk-assist with random handrail forces.

The ``interactive`` graph runs in ``realtime`` mode with the recorder on, while a seeded random
force program (walking bouts of 5-20 N per hand, turns by a force difference, let-go pauses,
ramps of 0.3-1 s between levels) is published on the contract's ``hands_left`` / ``hands_right``
topics the way ``twip teleop`` does (WrenchStamped, wall-clock stamps, a steady rate). Measured:
missed deadlines (plant_sim's run record; live from /diagnostics for the progress line), RSS of
every node process from /proc/<pid>/status and its least-squares slope over the second half of
the run (start-up allocation does not count), CPU per node from sample 0 on, |psi| from the run
record against the supervisor's fall angle, and whether the bag reads back completely with the
rosbags library with as many messages as the recorder says it wrote.

The graph is ``launcher.run_graph`` (recording on); its ``every`` hook samples RSS and prints
progress while the run goes on, and the hands publisher runs in this process.
"""
from __future__ import annotations

import dataclasses
import math
import pathlib
import re
import tempfile
import threading
import time
from typing import Callable, Optional

import numpy as np

from twip_bringup import launcher as L

SCENARIO, MODE = "interactive", "realtime"
RECORDER_DONE = re.compile(r"wrote (\d+) messages to ")  # the recorder's last log line


# --------------------------------------------------------------------------- force program
@dataclasses.dataclass(frozen=True)
class ForceProgram:
    """Piecewise-linear hand forces: knots (t s, left N, right N); held after the last knot."""

    t: np.ndarray
    left: np.ndarray
    right: np.ndarray
    seed: int

    def at(self, t: float) -> tuple:
        return (float(np.interp(t, self.t, self.left)), float(np.interp(t, self.t, self.right)))


def force_program(duration_s: float, seed: int = 0, push_n: tuple = (5.0, 20.0),
                  ramp_s: tuple = (0.3, 1.0), bout_s: tuple = (8.0, 40.0),
                  level_s: tuple = (2.0, 8.0), pause_s: tuple = (2.0, 8.0),
                  turn_diff_n: tuple = (2.0, 8.0), turn_prob: float = 0.35,
                  start_pause_s: float = 2.0) -> ForceProgram:
    """A seeded random program of the user's hands (pure: same arguments, same program).

    Hands off for ``start_pause_s`` (the robot settles), then alternating walking bouts and
    let-go pauses. A bout is a sequence of levels, each held ``level_s`` after a ramp of
    ``ramp_s``: a push per hand drawn from ``push_n``; with probability ``turn_prob`` a turn
    (T = (F_r - F_l) d, Eq. 33) by a difference from ``turn_diff_n``, both hands kept within
    ``push_n``. A pause ramps both hands to 0 and holds. The program covers ``duration_s``.
    """
    for name, v in (("duration_s", duration_s), ("start_pause_s", start_pause_s)):
        if not (math.isfinite(v) and v >= 0):
            raise ValueError(f"force_program: {name} must be finite and >= 0, got {v!r}")
    for name, (lo, hi) in (("push_n", push_n), ("ramp_s", ramp_s), ("bout_s", bout_s),
                           ("level_s", level_s), ("pause_s", pause_s),
                           ("turn_diff_n", turn_diff_n)):
        if not (0 < lo <= hi and math.isfinite(hi)):
            raise ValueError(f"force_program: {name} must be (lo, hi) with 0 < lo <= hi, "
                             f"got {(lo, hi)!r}")
    if not 0.0 <= turn_prob <= 1.0:
        raise ValueError(f"force_program: turn_prob must be in [0, 1], got {turn_prob!r}")
    rng = np.random.default_rng(seed)
    u = lambda r: float(rng.uniform(*r))  # noqa: E731
    t, left, right = [0.0], [0.0], [0.0]

    def go(fl: float, fr: float, hold: float) -> None:
        t.append(t[-1] + u(ramp_s))
        left.append(fl)
        right.append(fr)
        t.append(t[-1] + hold)
        left.append(fl)
        right.append(fr)

    t.append(start_pause_s)
    left.append(0.0)
    right.append(0.0)
    while t[-1] < duration_s:
        bout_end = t[-1] + u(bout_s)
        while t[-1] < bout_end and t[-1] < duration_s:
            base = u(push_n)
            fl = fr = base
            if rng.uniform() < turn_prob:
                diff = u(turn_diff_n) * (1.0 if rng.uniform() < 0.5 else -1.0)
                fl = float(np.clip(base - diff / 2, *push_n))
                fr = float(np.clip(base + diff / 2, *push_n))
            go(fl, fr, u(level_s))
        if t[-1] < duration_s:
            go(0.0, 0.0, u(pause_s))
    return ForceProgram(np.array(t), np.array(left), np.array(right), int(seed))


# --------------------------------------------------------------------------- measurements
def rss_mb(pid: int) -> Optional[float]:
    """Resident set size of a process in MB (VmRSS of /proc/<pid>/status), None if gone."""
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024.0
    except (OSError, ValueError, IndexError):
        return None
    return None


def slope_per_hour(t_s, values, from_t: float) -> Optional[float]:
    """Least-squares slope of ``values`` over the samples with t >= from_t, per hour.

    None when fewer than 3 samples are in the window (no meaningful fit)."""
    t = np.asarray(t_s, dtype=float)
    v = np.asarray(values, dtype=float)
    m = t >= from_t
    if m.sum() < 3 or np.ptp(t[m]) <= 0:
        return None
    return float(np.polyfit(t[m], v[m], 1)[0] * 3600.0)


def fall_angle_deg() -> float:
    """The supervisor's fall threshold (config/safety.yaml): beyond it the robot has fallen."""
    import yaml

    from twip_msgs_py.paths import config_dir
    f = config_dir() / "safety.yaml"
    key = "safety_supervisor.ros__parameters.safety.supervisor.fall_angle_deg"
    d = yaml.safe_load(f.read_text())
    try:
        for part in key.split("."):
            d = d[part]
        return float(d)
    except (KeyError, TypeError, ValueError):
        raise ValueError(f"{f}: key {key} missing or not a number") from None


def read_bag(bag: pathlib.Path, decode: bool = True) -> dict:
    """{messages, by_topic, error}: every message read (and decoded with the bag's own stored
    definitions) by the rosbags library -- an independent reader, not ours."""
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore
    from rosbags.typesys.msg import get_types_from_msg
    n, by_topic = 0, {}
    try:
        ts = get_typestore(Stores.EMPTY)
        with Reader(bag) as r:
            for c in r.connections:
                ts.register(get_types_from_msg(c.msgdef.data, c.msgtype))
            for c, _, raw in r.messages():
                if decode:
                    ts.deserialize_cdr(raw, c.msgtype)
                n += 1
                by_topic[c.topic] = by_topic.get(c.topic, 0) + 1
    except Exception as e:  # noqa: BLE001 - any failure means the bag is not intact
        return {"messages": n, "by_topic": by_topic, "error": f"{type(e).__name__}: {e}"}
    return {"messages": n, "by_topic": by_topic, "error": None}


# --------------------------------------------------------------------------- hands publisher
class HandsPublisher:
    """The user's hands, in this process: publishes ``program`` on the hands topics at ``rate``
    (0 N before the run starts), and keeps the latest /diagnostics values of every node."""

    def __init__(self, program: ForceProgram, rate_hz: float = 20.0):
        if not 0.5 <= rate_hz <= 1000:
            raise ValueError(f"hands publish rate must be in [0.5, 1000] Hz, got {rate_hz!r}")
        self.program, self.period = program, 1.0 / rate_hz
        self.t0: Optional[float] = None  # monotonic time of sample 0 (program time 0)
        self.diag: dict = {}
        self.published = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="soak_hands", daemon=True)
        self._ready = threading.Event()
        self.error: Optional[BaseException] = None

    def start(self) -> None:
        self._thread.start()
        self._ready.wait(30.0)

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=10.0)

    def missed_deadlines(self) -> Optional[int]:
        v = self.diag.get("plant_sim", {}).get("missed_deadlines")
        return int(v) if v is not None else None

    def _run(self) -> None:
        import rclpy
        import rclpy.executors
        from rclpy.signals import SignalHandlerOptions

        from twip_msgs_py import contract
        from twip_msgs_py import convert as cv
        from twip_msgs_py.qos import qos_profile
        ctx = rclpy.Context()
        rclpy.init(context=ctx, signal_handler_options=SignalHandlerOptions.NO)
        try:
            node = rclpy.create_node("soak_hands", context=ctx, start_parameter_services=False)
            keys = ("hands_left", "hands_right")
            pubs = [node.create_publisher(contract.topic(k).msg_class(), contract.topic(k).name,
                                          qos_profile(contract.topic(k))) for k in keys]
            dt = contract.topic("diagnostics")

            def on_diag(m):
                self.diag.update(cv.diagnostics_from_msg(m))

            node.create_subscription(dt.msg_class(), dt.name, on_diag, qos_profile(dt))
            ex = rclpy.executors.SingleThreadedExecutor(context=ctx)
            ex.add_node(node)
            self._ready.set()

            def publish(forces):
                stamp = time.time_ns()  # wall time, as `twip teleop` without --sim-time
                for k, pub, f in zip(keys, pubs, forces):
                    pub.publish(cv.force_to_msg(k, stamp, f))
                self.published += 1

            nxt = time.monotonic()
            while not self._stop.is_set():
                now = time.monotonic()
                if now >= nxt:
                    publish((0.0, 0.0) if self.t0 is None else self.program.at(now - self.t0))
                    nxt += self.period
                    if nxt < now:  # fell behind (machine overloaded): do not burst
                        nxt = now + self.period
                ex.spin_once(timeout_sec=max(0.0, nxt - time.monotonic()))
            publish((0.0, 0.0))  # let go at the end, as teleop does on quit
            for p in pubs:
                p.wait_for_all_acked(rclpy.duration.Duration(seconds=1.0))
            ex.shutdown()
            node.destroy_node()
        except BaseException as e:  # noqa: BLE001 - reported by soak()
            self.error = e
            self._ready.set()
        finally:
            rclpy.shutdown(context=ctx)


# --------------------------------------------------------------------------- the soak run
def _quiet(_msg: str) -> None:
    pass


def soak(duration_s: float, seed: int = 0, progress: Callable[[str], None] = print,
         run_dir=None, rss_period_s: float = 5.0, progress_period_s: float = 30.0,
         hands_rate_hz: float = 20.0, decode_bag: bool = True,
         log: Optional[Callable[[str], None]] = None, ready_timeout: float = 120.0) -> dict:
    """Run the soak and return {duration_s, missed_deadlines, rss_slope_mb_per_h: {node: v},
    rss_mb_end, cpu_percent, balanced, max_abs_psi_deg, bag: {path, messages, readable}, ...}.

    ``run_dir`` (default a new ``twip_soak_*`` folder in the temp dir, kept) receives the run
    record (run.npz/.json), the bag (bag/), node logs (logs/) and the parameter file. Raises
    launcher.NodeDied if a node dies, TimeoutError if the graph does not come up.
    """
    if not (math.isfinite(duration_s) and duration_s > 0):
        raise ValueError(f"soak: duration_s must be > 0 s, got {duration_s!r}")
    if not rss_period_s > 0:
        raise ValueError(f"soak: rss_period_s must be > 0 s, got {rss_period_s!r}")
    run_dir = pathlib.Path(run_dir) if run_dir else pathlib.Path(
        tempfile.mkdtemp(prefix="twip_soak_"))
    run_dir.mkdir(parents=True, exist_ok=True)
    bag = run_dir / "bag"
    program = force_program(duration_s, seed)
    hands = HandsPublisher(program, hands_rate_hz)
    marks: dict = {}
    user_log = log or _quiet

    def on_line(line: str) -> None:
        if L.START_MARK in line and "t0" not in marks:
            marks["t0"] = time.monotonic()
            hands.t0 = marks["t0"]
        m = RECORDER_DONE.search(line)
        if m and line.startswith(f"[{L.RECORDER.name}]"):
            marks["recorder_messages"] = int(m.group(1))
        user_log(line)

    series: dict = {s.name: [] for s in [L.RECORDER] + list(L.GRAPH)}  # node -> [(t, MB)]
    state = {"next_rss": 0.0, "next_progress": progress_period_s}

    def sample(graph: L.Graph) -> None:  # run_graph calls it at every poll (50 ms)
        if "up" not in marks:
            if not graph.run_started.is_set():  # polled from the processes' start on
                return
            marks["up"] = True
            progress(f"soak: graph up; {duration_s:.0f} s of realtime walk-assist, seed "
                     f"{seed}, recording to {bag}")
        t0 = marks.get("t0")
        if t0 is None:
            return
        el = time.monotonic() - t0
        if el >= state["next_rss"]:
            state["next_rss"] += rss_period_s
            for n, pid in graph.pids().items():
                v = rss_mb(pid)
                if v is not None:
                    series[n].append((el, v))
        if el >= state["next_progress"]:
            state["next_progress"] += progress_period_s
            rss = ", ".join(f"{n} {s[-1][1]:.0f}" for n, s in series.items() if s)
            md = hands.missed_deadlines()
            progress(f"soak {el:5.0f} / {duration_s:.0f} s: missed deadlines "
                     f"{'?' if md is None else md}; RSS MB: {rss}")

    hands.start()
    if hands.error:
        raise RuntimeError(f"soak: hands publisher failed: {hands.error}") from hands.error
    t_wall0 = time.monotonic()
    from twip_bringup.graph_bench import attribute_misses
    from twip_bringup.stall_probe import StallProbe
    try:
        with StallProbe() as probe:
            res = L.run_graph(SCENARIO, MODE, seed=seed, run_dir=run_dir, record_bag=True,
                              duration_s=duration_s, log=on_line,
                              ready_timeout=ready_timeout,
                              node_overrides={L.RECORDER.name: {
                                  "run_info": f"scenario={SCENARIO} mode={MODE} seed={seed} "
                                              "soak"}},
                              every=sample)
    finally:
        hands.stop()
    startup, cpu = res.startup_s, res.cpu_percent
    half = duration_s / 2.0
    slopes = {n: slope_per_hour([a for a, _ in s], [b for _, b in s], half)
              for n, s in series.items()}
    r, info = L.load_record(res.record)
    psi = r["psi"]
    max_psi = float(np.degrees(np.max(np.abs(psi)))) if psi.size else float("nan")
    fall = fall_angle_deg()
    got = read_bag(bag, decode=decode_bag)
    want = marks.get("recorder_messages")
    readable = got["error"] is None and want is not None and got["messages"] == want
    return {
        "duration_s": float(duration_s), "seed": int(seed),
        "samples": int(info["samples"]), "dt": float(info["dt"]),
        "missed_deadlines": int(info["missed_deadlines"]),
        "machine_stalls": probe.summary(),  # stall_probe.StallProbe: pauses of each CPU
        "machine_stall_gaps": probe.listing(float(r["sent_wall_s"][0])) if psi.size else [],
        "missed_attribution": attribute_misses(r["sent_wall_s"], r["cmd_fresh"], probe.gaps,
                                               info["dt"]),
        "latency_ms": info.get("latency_ms"),
        "rss_slope_mb_per_h": slopes,
        # the worst node, for a single pass/fail figure (`twip bench` targets read dotted keys)
        "rss_slope_max_mb_per_h": max((v for v in slopes.values() if v is not None),
                                      default=None),
        "rss_mb_end": {n: (s[-1][1] if s else None) for n, s in series.items()},
        "rss_mb_start": {n: (s[0][1] if s else None) for n, s in series.items()},
        "rss_series": {n: [[round(a, 2), round(b, 3)] for a, b in s] for n, s in series.items()},
        "cpu_percent": cpu,
        "balanced": bool(psi.size and np.all(np.isfinite(psi)) and max_psi < fall),
        "max_abs_psi_deg": max_psi, "fall_angle_deg": fall,
        "hands_published": hands.published,
        "startup_s": startup, "wall_s": time.monotonic() - t_wall0,
        "bag": {"path": str(bag), "messages": got["messages"], "recorder_messages": want,
                "by_topic": got["by_topic"], "readable": readable, "error": got["error"]},
        "run_dir": str(run_dir),
    }


def summary_lines(res: dict) -> list:
    """The soak result as text lines (for `twip bench --soak` without --json)."""
    from twip_bringup.stall_probe import summary_line
    out = [f"soak {res['duration_s']:.0f} s realtime walk-assist (seed {res['seed']}): "
           f"{res['samples']} samples, missed deadlines {res['missed_deadlines']} "
           f"({res['missed_attribution']['in_stalls']} during machine stalls), "
           f"balanced {res['balanced']} (max |psi| {res['max_abs_psi_deg']:.2f} deg, "
           f"fall at {res['fall_angle_deg']:g})",
           f"bag {res['bag']['path']}: {res['bag']['messages']} messages read by rosbags, "
           f"recorder wrote {res['bag']['recorder_messages']}: "
           f"{'intact' if res['bag']['readable'] else 'NOT INTACT ' + str(res['bag']['error'])}",
           summary_line(res["machine_stalls"]),
           f"{'node':16s} {'RSS end MB':>10s} {'slope MB/h':>10s} {'CPU %':>6s}"]
    for n in res["rss_mb_end"]:
        end, sl = res["rss_mb_end"][n], res["rss_slope_mb_per_h"][n]
        out.append(f"{n:16s} {end if end is not None else float('nan'):10.1f} "
                   f"{sl if sl is not None else float('nan'):10.2f} "
                   f"{res['cpu_percent'].get(n, float('nan')):6.1f}")
    return out


if __name__ == "__main__":
    import json
    import sys
    res = soak(float(sys.argv[1]) if sys.argv[1:] else 60.0,
               seed=int(sys.argv[2]) if sys.argv[2:] else 0,
               progress=lambda m: print(m, file=sys.stderr, flush=True))
    print("\n".join(summary_lines(res)), file=sys.stderr)
    res.pop("rss_series")
    print(json.dumps(res, indent=1))
