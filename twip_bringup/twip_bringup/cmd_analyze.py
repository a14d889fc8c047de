"""`twip analyze BAG... [--source auto|truth|measured] [--plot DIR] [--json] [--csv FILE]`.

`twip analyze --live [--samples N]`: the same for a running graph (operator station): it
listens to the same topics until Ctrl-C (or N samples) and then computes the same way.

The Table 2 / Eq. (20)-(21) metrics and paper-style plots of recorded runs, computed by the one
metrics module every caller uses (``twip_sim.metrics.table2``), so the numbers are those of the
live summary and of ``twip sim --json`` for the same arrays.

Which topics (``--source``):
- ``truth``: ``/sim/ground_truth`` (simulation): psi and yaw from its orientation quaternion,
  position from ``pose.position`` x, y.
- ``measured``: what the controllers saw: psi from ``/imu/data``'s orientation, position and
  yaw from ``/odom`` (the only choice for hardware bags).
- ``auto`` (default): truth when the bag has ground truth messages, else measured.
As in ``twip sim``: P is the signed distance travelled along the path (each step's displacement
projected on the current heading, summed; equal to x for straight motion), its target is 0 (the
start); psi's target is the balance point: ``--psi-target DEG``, else ``balance_point_deg=X`` in
the recorder's run_info, else what plant_sim used, from its parameters in the bag's attached
parameter files (``config/*.yaml``, then the run's ``params/*``): the scenario's balance point
when ``scenario_balance_point`` is true (its default) and the scenario is known, else
``balance_point_deg``; else the metrics module's default (mean of the last quarter). Time is the
header stamp (simulation time in simulation), counted from the first sample. Plots also show the
forward velocity, the motor voltages and the measured handrail forces.

``--plot DIR`` writes ``<bag>.png`` (the panels above; ``<bag>`` the bag's name, prefixed with
its parent folders where names repeat, see ``plot_stems``) and, for a scenario with a paper figure
(``scenario=`` in run_info), ``<bag>_paper.png`` drawn by ``twip_sim.plots`` exactly as
``twip sim --plot`` draws it, from the bag's topics (cascade references from /cascade/state,
voltages, intent; F and T by Eq. (32)-(33) with the run's handrail_intent parameters from the
attached files); quantities no topic carries (phi_ref) are left blank.

Output: a text summary per bag; ``--json`` prints the ``twip sim --json`` object per bag
(``bag``, ``source``, ``scenario`` (from the recorder's run_info ``scenario=...``),
``balance_point_deg`` and where it came from (``psi_target_from``), ``samples``, ``duration_s``,
``metrics``, ``rejected``), one object for one bag, a list for several; ``--csv`` writes one
row per bag (``rejected``: the total). Footer-less bags (killed recorder) are read through a
recovered copy, left as they are (``twip bag reindex`` repairs in place).

Nothing is dropped silently: a message that cannot be decoded, or that fails the check a
subscriber makes (twip_msgs_py.convert ``*_from_msg``: frame, layout, finite in-range values), is
left out of the analysis and counted per topic: one warning line per topic on stderr (with the
first reason) and ``"rejected": {"/imu/data": 3}`` in ``--json`` (``{}`` when none), over every
message of the analyzed topics (before ``--window``).
"""
from __future__ import annotations

import csv
import json
import math
import pathlib
import re
import sys

import numpy as np

PSI_KEYS = ["rise_time_s", "settling_time_s", "overshoot_deg", "mae_deg", "rmse_deg"]
POS_KEYS = ["overshoot_mm", "mae_mm", "rmse_mm"]


def pitch_yaw(q) -> tuple[float, float]:
    """(psi, phi) of a quaternion q = qz(phi) * qy(psi) (contract angle conventions)."""
    s = max(-1.0, min(1.0, 2.0 * (q.w * q.y - q.z * q.x)))
    return math.asin(s), math.atan2(2.0 * (q.w * q.z + q.x * q.y),
                                    1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def _stamp(m) -> float:
    return m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec


def along_track(x, y, yaw) -> np.ndarray:
    """Signed path length: displacements projected on the heading at their start, summed."""
    x, y, yaw = (np.asarray(a, float) for a in (x, y, yaw))
    step = np.diff(x) * np.cos(yaw[:-1]) + np.diff(y) * np.sin(yaw[:-1])
    return np.concatenate([[0.0], np.cumsum(step)]) + (x[0] * math.cos(yaw[0])
                                                        + y[0] * math.sin(yaw[0]))


def _node_params(reader, node: str) -> tuple:
    """A node's parameters as the run had them, from the attached parameter files
    (config/*.yaml, then the run's params/*; later files win, as rcl does with --params-file),
    and the file that set balance_point_deg (plant_sim)."""
    import yaml
    ps, src = {}, None
    names = sorted(n for n in reader.attachments if n.startswith("config/")) + \
        sorted(n for n in reader.attachments if n.startswith("params/"))
    for n in names:
        try:
            doc = yaml.safe_load(reader.attachments[n].data) or {}
            got = (doc.get(node) or {}).get("ros__parameters") or {}
        except (yaml.YAMLError, AttributeError):
            continue
        if "balance_point_deg" in got:
            src = n
        for k, v in got.items():  # one level of nesting (``intent: {...}``) merged per key
            if isinstance(v, dict) and isinstance(ps.get(k), dict):
                ps[k] = {**ps[k], **v}
            else:
                ps[k] = v
    return ps, src


def _plant_sim_params(reader) -> tuple:
    return _node_params(reader, "plant_sim")


def _balance_point(reader, explicit):
    """(deg or None, where from): see the module doc for the order."""
    if explicit is not None:
        return float(explicit), "--psi-target"
    info = reader.metadata.get("twip_run", {}).get("run_info", "")
    m = re.search(r"balance_point_deg=([-+0-9.eE]+)", info)
    if m:
        return float(m.group(1)), "run_info"
    ps, src = _plant_sim_params(reader)
    scen = re.search(r"scenario=(\S+)", info)
    if ps.get("scenario_balance_point", True) and (ps.get("scenario") or scen):
        try:  # plant_sim's own lookup: it knows `interactive` (no script), the registry not
            from twip_sim.nodes.plant_sim import get_scenario
            name = ps.get("scenario") or scen.group(1)
            return float(get_scenario(name).balance_point_deg), f"scenario {name}"
        except (ImportError, KeyError, ValueError, AttributeError):
            pass
    if "balance_point_deg" in ps:
        return float(ps["balance_point_deg"]), src
    return None, "metrics default (tail mean)"


TOPIC_KEYS = ("ground_truth", "imu", "odom", "device_motor_cmd", "handrail_left",
              "handrail_right")
# further topics for the paper-style figures (twip_sim.plots), when the contract has them
FIGURE_KEYS = ("balance_voltage", "steering_voltage", "cascade_state", "intent")


def run_arrays(series: dict, source: str, label: str, run_info: str = "",
               balance_point=(None, "metrics default (tail mean)"), window=None,
               span=None) -> dict:
    """Arrays of one run (t s from the first sample, psi rad, P m, ...) from decoded messages.

    ``series``: contract key (TOPIC_KEYS) -> list of messages. No I/O: the bag reader and the
    live subscriber both feed this, so both give the same numbers for the same messages.
    ``window`` (first_s, last_s): the --window that selected ``series`` (named when it holds
    too few samples), ``span`` (first, last) the stamps before it.
    """
    if source == "auto":
        source = "truth" if series.get("ground_truth") else "measured"
    if source not in ("truth", "measured"):
        raise ValueError(f"--source must be auto, truth or measured, got {source!r}")
    att_src, pos_src = ("ground_truth", "ground_truth") if source == "truth" else ("imu", "odom")
    orient = (lambda m: m.pose.pose.orientation) if att_src == "ground_truth" else \
        (lambda m: m.orientation)
    # one sample per stamp: a message recorded twice is one sample, not two (its duplicate
    # made `samples` count it and left NaN slots in the scenario figures)
    att = sorted({_stamp(m): pitch_yaw(orient(m))[0] for m in series.get(att_src, [])}.items())
    pos = sorted({_stamp(m): (_stamp(m), m.pose.pose.position.x, m.pose.pose.position.y,
                              pitch_yaw(m.pose.pose.orientation)[1], m.twist.twist.linear.x)
                  for m in series.get(pos_src, [])}.values())
    if (len(att) < 2 or len(pos) < 2) and window is not None:
        from twip_msgs_py import contract
        held = f"{len(att)} sample(s) of {contract.topic(att_src).name}" + (
            f" and {len(pos)} of {contract.topic(pos_src).name}" if pos_src != att_src else "")
        raise ValueError(
            f"--window {window[0]:g} {window[1]:g} holds too few samples for --source {source}:"
            f" {held}; the metrics need at least 2" + (" of each" if pos_src != att_src else "")
            + (f" (the bag's stamps span {span[0]:g} .. {span[1]:g} s)" if span else ""))
    if len(att) < 2 or len(pos) < 2:
        raise ValueError(f"{label}: fewer than 2 samples of {att_src} / {pos_src} for --source "
                         f"{source} (topics with messages: "
                         f"{sorted(k for k, v in series.items() if v)})")
    t = np.array([x[0] for x in att])
    psi = np.array([x[1] for x in att])
    pa = np.array(pos)
    s_path = along_track(pa[:, 1], pa[:, 2], pa[:, 3])
    # P and v at the attitude stamps (the same stamps in practice; interpolated if not)
    p = np.interp(t, pa[:, 0], s_path)
    v = np.interp(t, pa[:, 0], pa[:, 4])
    t0 = t[0]

    def ts(key, field):
        ms = series.get(key, [])
        return (np.array([_stamp(m) - t0 for m in ms]), np.array([field(m) for m in ms]))

    scen = re.search(r"scenario=(\S+)", run_info)
    params = re.search(r"params=(\S+)", run_info)
    seed = re.search(r"seed=(-?\d+)", run_info)
    return {
        "series": series, "truth_src": att_src, "params": params.group(1) if params else "?",
        "seed": int(seed.group(1)) if seed else 0,
        "bag": label, "source": source, "scenario": scen.group(1) if scen else None,
        "balance_point_deg": balance_point[0], "psi_target_from": balance_point[1],
        "t0_stamp": float(t0), "t_last_stamp": float(t[-1]),
        "t": t - t0, "psi": psi, "position": p, "velocity": v,
        "voltage_l": ts("device_motor_cmd", lambda m: m.effort[0] if len(m.effort) else 0.0),
        "voltage_r": ts("device_motor_cmd", lambda m: m.effort[1] if len(m.effort) > 1 else 0),
        "force_l": ts("handrail_left", lambda m: m.wrench.force.x),
        "force_r": ts("handrail_right", lambda m: m.wrench.force.x),
    }


def _validators() -> dict:
    """contract key -> the check a subscriber of that topic makes (raises ContractError)."""
    from twip_msgs_py import convert as cv
    return {
        "ground_truth": lambda m: cv.odom_from_msg(m, "ground_truth"),
        "odom": lambda m: cv.odom_from_msg(m, "odom"),
        "imu": lambda m: cv.imu_from_msg(m, "imu"),
        "device_motor_cmd": lambda m: cv.motor_cmd_from_msg(m),
        "handrail_left": lambda m: cv.force_from_msg(m, "handrail_left"),
        "handrail_right": lambda m: cv.force_from_msg(m, "handrail_right"),
        "balance_voltage": lambda m: cv.voltage_from_msg(m, "balance_voltage"),
        "steering_voltage": lambda m: cv.voltage_from_msg(m, "steering_voltage"),
        "cascade_state": lambda m: cv.cascade_state_from_msg(m),
        "intent": lambda m: cv.intent_from_msg(m),
    }


class Rejections:
    """Messages left out, per topic name: a count and the first reason (for the warning)."""

    def __init__(self):
        self.counts: dict[str, int] = {}
        self.first: dict[str, str] = {}
        self.seen: dict[str, int] = {}

    def add(self, topic: str, why: str) -> None:
        self.counts[topic] = self.counts.get(topic, 0) + 1
        self.first.setdefault(topic, why)

    def warnings(self, label: str) -> list:
        return [f"twip analyze: {label}: warning: {t}: {n} of {self.seen.get(t, n)} messages "
                f"rejected, left out of the analysis (first: {self.first[t]})"
                for t, n in sorted(self.counts.items())]


def screen(series: dict, rej: Rejections) -> dict:
    """``series`` without the messages that fail their topic's contract check (counted)."""
    from twip_msgs_py import contract
    checks = _validators()
    out = {}
    for key, msgs in series.items():
        check, name = checks.get(key), contract.topic(key).name
        rej.seen[name] = rej.seen.get(name, 0) + len(msgs)
        if check is None:
            out[key] = list(msgs)
            continue
        keep = []
        for m in msgs:
            try:
                check(m)
            except (ValueError, AttributeError, TypeError, IndexError) as e:
                # ContractError is a ValueError; the others: a message of another type
                rej.add(name, str(e) or type(e).__name__)
                continue
            keep.append(m)
        out[key] = keep
    return out


def in_window(series: dict, window=None) -> dict:
    """The messages of ``series`` stamped inside window = (first_s, last_s), inclusive."""
    if window is None:
        return series
    lo, hi = window
    return {k: [m for m in ms if lo <= _stamp(m) <= hi] for k, ms in series.items()}


def load_run(bag, source: str = "auto", psi_target_deg=None, window=None) -> dict:
    """run_arrays of a recorded bag (only messages stamped in ``window``, if given)."""
    from twip_bringup.bag.reader import BagReader
    from twip_msgs_py import contract
    keys = TOPIC_KEYS + tuple(k for k in FIGURE_KEYS if k in contract.TOPICS)
    name = {contract.topic(k).name: k for k in keys}
    from rclpy.serialization import deserialize_message

    from twip_bringup.bag.reader import msg_class
    r = BagReader(bag)
    series: dict[str, list] = {k: [] for k in keys}
    rej, undecoded, classes = Rejections(), {}, {}
    for bm in r.messages([n for n in name if n in r.topics]):
        try:
            cls = classes.get(bm.msg_type) or classes.setdefault(bm.msg_type,
                                                                   msg_class(bm.msg_type))
            m = deserialize_message(bm.data, cls)
        except Exception as e:  # noqa: BLE001 - whatever the reason, this message is unusable
            rej.add(bm.topic, f"cannot decode as {bm.msg_type or '?'}: {e}")
            undecoded[bm.topic] = undecoded.get(bm.topic, 0) + 1
            continue
        series[name[bm.topic]].append(m)
    series = screen(series, rej)
    for t, n in undecoded.items():  # seen counts every message of the topic, decoded or not
        rej.seen[t] = rej.seen.get(t, 0) + n
    run_info = r.metadata.get("twip_run", {}).get("run_info", "")
    params = _plant_sim_params(r)[0].get("params")
    if params and "params=" not in run_info:
        run_info += f" params={params}"
    if source == "auto":  # from the whole bag: a --window must not change the topics used
        source = "truth" if series.get("ground_truth") else "measured"
    span = None
    if window is not None:
        stamps = [_stamp(m) for ms in series.values() for m in ms]
        span = (min(stamps), max(stamps)) if stamps else None
        inside = in_window(series, window)
        if stamps and not any(inside.values()):
            raise ValueError(f"--window {window[0]:g} {window[1]:g}: no message stamped inside "
                             f"(the bag's stamps span {min(stamps):g} .. {max(stamps):g} s)")
        series = inside
    run = run_arrays(series, source, str(bag), run_info, _balance_point(r, psi_target_deg),
                     window=window, span=span)
    run["intent_params"] = _node_params(r, "handrail_intent")[0].get("intent") or {}
    run["rejected"], run["rejections"] = dict(sorted(rej.counts.items())), rej
    return run


def collect_live(stop_after_samples=None, quiet_s=0.3) -> dict:
    """Subscribe to the analysis topics of a running graph until SIGINT (or N attitude
    samples), then return the series for run_arrays. The QoS keeps a burst from a lockstep
    run in the DDS queue (depth 1000)."""
    import time

    import rclpy
    import rclpy.executors
    from rclpy.qos import QoSProfile
    from rclpy.signals import SignalHandlerOptions

    from twip_bringup.cli_types import ctrl_c_flag
    from twip_msgs_py import contract
    from twip_msgs_py.qos import qos_profile
    rclpy.init(args=[], signal_handler_options=SignalHandlerOptions.NO)
    with ctrl_c_flag() as stop:
        node = rclpy.create_node("analyze_live")
        series: dict[str, list] = {k: [] for k in TOPIC_KEYS}
        for k in TOPIC_KEYS:
            t = contract.topic(k)
            prof = qos_profile(t)
            node.create_subscription(t.msg_class(), t.name, series[k].append, QoSProfile(
                history=prof.history, depth=1000, reliability=prof.reliability,
                durability=prof.durability))
        print("twip analyze --live: listening (Ctrl-C to stop and compute)", file=sys.stderr,
              flush=True)
        ex = rclpy.executors.SingleThreadedExecutor()
        ex.add_node(node)
        try:
            while not stop:
                ex.spin_once(timeout_sec=0.1)
                if stop_after_samples and max(len(series["ground_truth"]),
                                              len(series["imu"])) >= stop_after_samples:
                    break
            n, t_quiet = -1, time.monotonic()
            while time.monotonic() - t_quiet < quiet_s:  # drain what is queued
                ex.spin_once(timeout_sec=0.02)
                total = sum(len(v) for v in series.values())
                if total != n:
                    n, t_quiet = total, time.monotonic()
        finally:
            ex.shutdown()
            node.destroy_node()
            rclpy.shutdown()
    return series


def analyze(run: dict) -> dict:
    """The ``twip sim --json``-shaped result of one run (metrics by twip_sim.metrics, plus the
    scenario's own figures when the run is a known scenario recorded from its start)."""
    from twip_sim.metrics import fall_figures, table2
    bp = run["balance_point_deg"]
    metrics = table2(run["t"], run["psi"], run["position"],
                     psi_target=None if bp is None else math.radians(bp))
    fall = fall_figures(run["psi"])
    if not fall["balanced"] and bp is None:
        # the target is the tail's mean: a robot on the floor read as settled there, with
        # perfect scores (a hardware bag knows no balance point)
        for grp in ("psi", "position"):
            metrics[grp] = {k: None for k in metrics[grp]}
        metrics["psi_target_deg"] = None
    metrics.update(fall)
    metrics.update(scenario_figures(run))
    return {"bag": run["bag"], "source": run["source"], "scenario": run["scenario"],
            "balance_point_deg": bp, "psi_target_from": run["psi_target_from"],
            "samples": int(len(run["t"])), "duration_s": float(run["t"][-1]),
            "stamp_first_s": run["t0_stamp"], "stamp_last_s": run["t_last_stamp"],
            "rejected": dict(run.get("rejected", {})), "metrics": metrics}


SCENARIO_FIGURE_KEYS = (  # the scenarios' own figures (twip_sim.offline.scenario_figures)
    "final_speed_mps", "final_psi_ref_deg", "steady_speed_mps", "turn_rate_dps", "turn_drift_m",
    "stop_distance_m", "release_speed_mps", "release_rollback_m", "hold_drift_m",
    "hold_speed_mps", "final_error_m", "final_heading_error_deg", "max_final_error_m",
    "max_final_heading_error_deg", "drift_accel_mps2", "final_velocity_mps")


def scenario_figures(run: dict) -> dict:
    """The scenario's own figures (walk speed, turn rate, stop distance, go-to error, ...:
    twip_sim.offline.scenario_figures, what `twip sim --json` and the live summary of `twip
    launch` give) of a bag of a known scenario whose first sample is the run's sample 0 (the
    scenario's time windows are in sim time from there); {} otherwise."""
    from twip_sim import offline
    from twip_sim import scenarios as SC
    from twip_sim.nodes.plant_sim import INTERACTIVE, get_scenario
    known = run["scenario"] in SC.SCENARIOS or run["scenario"] == INTERACTIVE
    if not known or abs(run["t0_stamp"]) > 1e-9 or len(run["t"]) < 2:
        return {}
    sc = get_scenario(run["scenario"])  # interactive: no windows, the final figures only
    rec = figure_record(run)
    windows = offline.windows_within(sc.windows, float(rec["t"][-1]))
    res = offline.Result(sc.name, "bag", 0, run["balance_point_deg"] or 0.0,
                         float(rec["t"][1] - rec["t"][0]), rec, 0.0, windows)
    figs = offline.scenario_figures(res)
    out = {k: figs[k] for k in SCENARIO_FIGURE_KEYS if k in figs}
    # a bag that ends inside a window gives that window's figures from part of it: say which
    cut = sorted(k for k, (t0, t1) in sc.windows.items() if k in windows and t1 > rec["t"][-1])
    if out and cut:
        out["scenario_windows_cut"] = cut
    return out


def _figures_line(metrics: dict) -> str:
    got = [(k, metrics[k]) for k in SCENARIO_FIGURE_KEYS if k in metrics]
    if not got:
        return ""
    cut = metrics.get("scenario_windows_cut")
    return "\n  scenario: " + ", ".join(
        f"{k} {'n/a' if v is None or v != v else f'{v:.4g}'}" for k, v in got) + (
        f" (from part of the window(s) {', '.join(cut)}: the bag ends inside them)" if cut
        else "")


def _nan_to_none(x):
    if isinstance(x, dict):
        return {k: _nan_to_none(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_nan_to_none(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def csv_row(res: dict) -> dict:
    row = {k: res[k] for k in ("bag", "source", "scenario", "balance_point_deg", "samples",
                               "duration_s")}
    for k in PSI_KEYS:
        row[f"psi.{k}"] = res["metrics"]["psi"][k]
    for k in POS_KEYS:
        row[f"position.{k}"] = res["metrics"]["position"][k]
    for k in ("balanced", "max_abs_psi_deg") + SCENARIO_FIGURE_KEYS:  # every column in every
        row[k] = res["metrics"].get(k)                                 # row: scenarios mix
    row["rejected"] = sum(res.get("rejected", {}).values())
    return row


def _ns(m) -> int:
    st = m.header.stamp
    return int(st.sec) * 1_000_000_000 + int(st.nanosec)


def figure_record(run: dict) -> dict:
    """The run as the offline simulator's per-sample record (twip_sim.offline.RECORD keys),
    joined by header stamp onto the attitude samples; what a bag lacks is NaN."""
    ser = run["series"]
    base = sorted({_ns(m): m for m in ser[run["truth_src"]]}.values(), key=_ns)
    idx = {_ns(m): i for i, m in enumerate(base)}
    n = len(base)
    rec = {"t": np.asarray(run["t"], float)}

    def put(key, msgs, f):
        a = np.full(n, np.nan)
        for m in msgs:
            i = idx.get(_ns(m))
            if i is not None:
                try:
                    a[i] = f(m)
                except (IndexError, ValueError):
                    pass
        rec[key] = a

    # the run's source: --source measured takes the figures from /odom, as a robot's bag must
    truth = ser["odom"] if run.get("source") == "measured" and ser["odom"] else \
        (ser["ground_truth"] or ser["odom"])
    put("psi", base, lambda m: pitch_yaw(m.pose.pose.orientation if hasattr(m, "pose")
                                         else m.orientation)[0])
    put("phi", truth, lambda m: pitch_yaw(m.pose.pose.orientation)[1])
    put("x", truth, lambda m: m.pose.pose.position.x)
    put("y", truth, lambda m: m.pose.pose.position.y)
    put("v", truth, lambda m: m.twist.twist.linear.x)
    # a message missing from the figures' source is interpolated over, as run_arrays does for
    # P and v (one lost /odom message made a window's mean NaN, and the JSON invalid); the
    # heading is unwrapped, as the simulator's is (a turn rate fitted across +-180 deg)
    for key in ("phi", "x", "y", "v"):
        a = rec[key]
        ok = np.isfinite(a)
        if ok.sum() >= 2:
            src = np.unwrap(a[ok]) if key == "phi" else a[ok]
            rec[key] = np.interp(rec["t"], rec["t"][ok], src)
    rec["p"] = np.asarray(run["position"], float)
    put("psi_meas", ser["imu"], lambda m: pitch_yaw(m.orientation)[0])
    put("v_left", ser["device_motor_cmd"], lambda m: m.effort[0])
    put("v_right", ser["device_motor_cmd"], lambda m: m.effort[1])
    put("v_psi", ser.get("balance_voltage", []), lambda m: m.effort[0])
    put("v_phi", ser.get("steering_voltage", []), lambda m: m.effort[0])
    put("f_l", ser["handrail_left"], lambda m: m.wrench.force.x)
    put("f_r", ser["handrail_right"], lambda m: m.wrench.force.x)
    put("v_ff", ser.get("intent", []), lambda m: m.twist.linear.x)
    put("yaw_rate_ff", ser.get("intent", []), lambda m: m.twist.angular.z)
    for ref in ("psi_ref", "v_ref", "p_ref", "w"):  # w: NaN in bags from before it was added
        put(ref, ser.get("cascade_state", []),
            lambda m, ref=ref: dict(zip(m.name, m.position)).get(ref, math.nan))
    # Eq. (32)-(33) with the run's handrail_intent parameters (when the bag has them)
    ip = run.get("intent_params") or {}
    thr, d = ip.get("force_threshold_n"), ip.get("sensor_half_distance_m")
    total = rec["f_l"] + rec["f_r"]
    rec["force"] = total if thr is None else np.where(
        np.minimum(np.abs(rec["f_l"]), np.abs(rec["f_r"])) >= thr, total, 0.0)
    rec["torque"] = np.full(n, np.nan) if d is None else (rec["f_r"] - rec["f_l"]) * d
    rec["phi_ref"] = np.full(n, np.nan)  # not on any topic
    return rec


def plot_paper(run: dict, res: dict, path: pathlib.Path) -> bool:
    """The scenario's paper figure via twip_sim.plots (as `twip sim --plot`); False if the
    scenario has no paper layout (interactive, unknown)."""
    import types
    try:
        from twip_sim import plots
    except ImportError:
        return False
    if run["scenario"] not in getattr(plots, "PANELS", {}):
        return False
    bp = res["metrics"].get("psi_target_deg")
    bp = (run["balance_point_deg"] or 0.0) if bp is None else bp  # a fallen run: no target
    r = types.SimpleNamespace(scenario=run["scenario"], rec=figure_record(run),
                              balance_point_deg=bp, params=run["params"], seed=run["seed"])
    plots.plot(r, path)
    return True


def plot_run(run: dict, res: dict, path: pathlib.Path) -> None:
    """Panels of any run (cf. Fig. 9): psi, position, velocity, voltages, handrail forces."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(5, 1, figsize=(8, 11), sharex=True)
    t = run["t"]
    m = res["metrics"]
    ax[0].plot(t, np.degrees(run["psi"]), label="psi")
    if m.get("psi_target_deg") is not None:  # None: a run that fell, with no balance point
        ax[0].axhline(m["psi_target_deg"], color="k", lw=0.6, ls="--", label="target")
    ts = m["psi"]["settling_time_s"]
    if ts is not None:
        ax[0].axvline(ts, color="gray", lw=0.6, ls=":", label=f"settled {ts:.2f} s")
    ax[0].set_ylabel("pitch psi (deg)")
    ax[1].plot(t, 1e3 * run["position"], label="P")
    ax[1].axhline(0.0, color="k", lw=0.6, ls="--", label="target (start)")
    ax[1].set_ylabel("position P (mm)")
    ax[2].plot(t, run["velocity"])
    ax[2].set_ylabel("velocity (m/s)")
    for key, lab in (("voltage_l", "V_l"), ("voltage_r", "V_r")):
        ax[3].plot(*run[key], label=lab)
    ax[3].set_ylabel("motor voltage (V)")
    for key, lab in (("force_l", "F_l"), ("force_r", "F_r")):
        ax[4].plot(*run[key], label=lab)
    ax[4].set_ylabel("handrail force (N)")
    ax[4].set_xlabel("time (s)")
    for a in ax:
        a.grid(True, alpha=0.3)
        if a.get_legend_handles_labels()[0]:
            a.legend(loc="upper right", fontsize=8)
    p = m["psi"]
    fig.suptitle(f"{pathlib.Path(run['bag']).name} ({run['source']}): rise "
                 f"{_fmt(p['rise_time_s'], 's')}, settling {_fmt(p['settling_time_s'], 's')}, "
                 f"psi MAE {_fmt(p['mae_deg'], 'deg')}, P MAE "
                 f"{_fmt(m['position']['mae_mm'], 'mm')}", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _fmt(v, unit) -> str:
    return "n/a" if v is None else f"{v:.3g} {unit}"


def plot_stems(bags) -> dict:
    """bag -> file stem for --plot: the bag's name, made unique where names repeat
    (runs/a/bag, runs/b/bag -> a_bag, b_bag), so no plot overwrites another."""
    paths = {b: pathlib.Path(b).resolve() for b in bags}
    out = {}
    for b, p in paths.items():
        n = 1
        while True:
            stem = "_".join(p.parts[-n:]).lstrip("/") or "bag"
            if n >= len(p.parts) or not any(
                    "_".join(q.parts[-n:]).lstrip("/") == stem
                    for c, q in paths.items() if q != p):
                break
            n += 1
        out[b] = stem
    return out


def add_parser(sub):
    from twip_bringup import cli_types as T
    p = sub.add_parser("analyze", help="Table 2 metrics and plots of recorded bags")
    p.add_argument("bags", nargs="*", metavar="BAG", type=T.bag_path,
                   help="bag folders or .mcap files")
    p.add_argument("--live", action="store_true",
                   help="analyze the running graph instead: listen until Ctrl-C (or --samples)")
    p.add_argument("--samples", type=T.int_in(2), metavar="N",
                   help="with --live: stop after N >= 2 attitude samples")
    p.add_argument("--source", choices=["auto", "truth", "measured"], default="auto",
                   help="ground truth or measured topics (default auto: truth if recorded)")
    p.add_argument("--psi-target", type=T.balance_point_deg, metavar="DEG",
                   help="balance point psi settles to (default: from the bag, see docs)")
    p.add_argument("--window", type=T.finite_float, nargs=2, metavar=("FIRST_S", "LAST_S"),
                   help="analyze only messages stamped in [FIRST_S, LAST_S] (sim-time seconds, "
                        "as stamp_first_s / stamp_last_s of a --json result)")
    p.add_argument("--plot", type=T.output_dir, metavar="DIR",
                   help="write <bag>.png per bag into DIR (created if missing)")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.add_argument("--csv", type=T.output_file, metavar="FILE", help="one row per bag")
    p.set_defaults(func=run)


def run(args) -> int:
    results, rc = [], 0
    if args.live == bool(args.bags):
        print("twip analyze: give bag(s) or --live" if not args.live else
              f"twip analyze: --live analyzes the running graph: no BAG too (got "
              f"{' '.join(args.bags)})", file=sys.stderr)
        return 2
    if args.samples is not None and not args.live:
        print(f"twip analyze: --samples {args.samples}: needs --live", file=sys.stderr)
        return 2
    if args.window and not args.window[0] <= args.window[1]:
        print(f"twip analyze: --window {args.window[0]} {args.window[1]}: FIRST_S must not be "
              "after LAST_S", file=sys.stderr)
        return 2
    plot_dir = pathlib.Path(args.plot) if args.plot else None
    if plot_dir:
        plot_dir.mkdir(parents=True, exist_ok=True)
    sources = args.bags or ["live"]
    stems = plot_stems(sources)
    for bag in sources:
        try:
            if args.live:
                bp = (args.psi_target, "--psi-target") if args.psi_target is not None else \
                    (None, "metrics default (tail mean)")
                rej = Rejections()
                data = run_arrays(in_window(screen(collect_live(args.samples), rej),
                                            args.window), args.source, "live", balance_point=bp,
                                  window=args.window)
                data["rejected"], data["rejections"] = dict(sorted(rej.counts.items())), rej
            else:
                data = load_run(bag, args.source, args.psi_target, args.window)
            res = analyze(data)
        except (FileNotFoundError, ValueError, KeyError) as e:
            msg = str(e) if str(e).startswith(f"{bag}: ") else f"{bag}: {e}"
            print(f"twip analyze: {msg}", file=sys.stderr)
            rc = 1
            continue
        for line in data["rejections"].warnings(str(bag)):
            print(line, file=sys.stderr)
        if plot_dir:
            stem = plot_dir / stems[bag]
            out = stem.with_name(stem.name + ".png")
            plot_run(data, res, out)
            res["plot"] = str(out)
            paper = stem.with_name(stem.name + "_paper.png")
            if plot_paper(data, res, paper):
                res["plot_paper"] = str(paper)
        results.append(res)
        if not args.json:
            from twip_sim.scenarios import position_note
            p, q = res["metrics"]["psi"], res["metrics"]["position"]
            print(f"{bag} ({res['source']}, {res['samples']} samples, {res['duration_s']:.2f} s)"
                  f"\n  psi: rise {_fmt(p['rise_time_s'], 's')}  settling "
                  f"{_fmt(p['settling_time_s'], 's')}  overshoot {_fmt(p['overshoot_deg'], 'deg')}"
                  f"  MAE {_fmt(p['mae_deg'], 'deg')}  RMSE {_fmt(p['rmse_deg'], 'deg')}"
                  f"\n  P:   overshoot {_fmt(q['overshoot_mm'], 'mm')}  MAE "
                  f"{_fmt(q['mae_mm'], 'mm')}  RMSE {_fmt(q['rmse_mm'], 'mm')}"
                  + (f"\n       ({note})" if (note := position_note(res.get("scenario")))
                     else "")
                  + ("" if res["metrics"].get("balanced", True) else
                     f"\n  fell: max |psi| {res['metrics']['max_abs_psi_deg']:.1f} deg"
                     + ("; no Table 2 figures (no balance point to judge them by)"
                        if res["metrics"]["psi"]["settling_time_s"] is None
                        and res["balance_point_deg"] is None else ""))
                  + _figures_line(res["metrics"])
                  + (f"\n  rejected: {res['rejected']}" if res["rejected"] else "")
                  + (f"\n  plot: {res['plot']}" if "plot" in res else "")
                  + (f"\n  paper figure: {res['plot_paper']}" if "plot_paper" in res else ""))
    if args.json:  # strict JSON: a figure a run cannot give is null, never NaN
        print(json.dumps(_nan_to_none(results[0] if len(sources) == 1 and results else results),
                         indent=2, allow_nan=False))
    if args.csv and results:
        rows = [csv_row(r) for r in results]
        with open(args.csv, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
    return rc
