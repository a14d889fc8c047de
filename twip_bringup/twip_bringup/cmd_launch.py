"""`twip launch`: run the whole node graph (one process per node) through a scenario.

    twip launch --scenario walk_assist --mode lockstep --record runs/demo

starts plant_sim, the three drivers, handrail_intent, cascade, steering, mixer and the safety
supervisor (armed automatically: the mixer's ``auto_arm``), the MCAP recorder with --record and,
with ``--backend emulated``, the device emulator and the two serial bridges; waits until every
node is in the ROS graph, runs the scenario (plant_sim starts sample 0 once every node has
matched its topics), stops everything at the end or on Ctrl-C, and prints a Table-2-style
summary computed by twip_sim's metrics from the run's per-sample record, plus the paths of the
bag and the plots. A node that dies ends the run with a non-zero status naming it.
"""
from __future__ import annotations

import math
import pathlib
import sys
import tempfile
from typing import Any, NamedTuple

from twip_bringup import cli_types as T
from twip_bringup import launcher as L

TAIL_SHOWN = 4  # last output lines of a node that died, shown with the error
DURATION_MAX_S = T.DURATION_MAX_S


def add_parser(sub):
    p = sub.add_parser("launch", help="run the node graph through a scenario (lockstep/realtime)")
    p.add_argument("--scenario", choices=L.SCENARIOS, default="walk_assist",
                   help="what plant_sim runs (default walk_assist; interactive: hands from "
                        "`twip teleop` or /sim/hands/*, realtime unless --mode says otherwise)")
    p.add_argument("--mode", choices=("lockstep", "realtime"), default=None,
                   help="lockstep (default; deterministic, as fast as the graph computes) or "
                        "realtime (wall-clock paced; the default for interactive)")
    p.add_argument("--record", metavar="DIR", type=run_folder,
                   help="run folder: the MCAP bag goes to DIR/bag, the per-sample record to "
                        "DIR/run.npz, node logs to DIR/logs, plots to DIR/plots")
    p.add_argument("--seed", type=T.seed, default=0,
                   help=f"sensor-noise seed, 0..{T.SEED_MAX} (default 0)")
    p.add_argument("--duration", type=T.run_duration, default=0.0, metavar="S",
                   help="run length in simulated s: 0 (default: the scenario's; interactive: "
                        "until Ctrl-C) or at least one control period (2 samples, 0.025 s at "
                        "40 Hz)")
    p.add_argument("--backend", choices=L.BACKENDS, default="sim",
                   help="sim (default): plant_sim publishes the device topics; emulated: the "
                        "plant behind emulated BNO055 and MCU devices on pseudo-terminals, read "
                        "by the serial bridges (twip_drivers.emulated_graph, docs/devices.md)")
    p.add_argument("--faults", type=fault_spec, default=None, metavar="SPEC",
                   help="plant_sim's fault program (twip_sim.faults, docs/safety.md): JSON text "
                        "of a list such as '[{\"kind\": \"estop\", \"target\": \"mcu\", "
                        "\"t0\": 5, \"t1\": 5.5}]', or a .json/.yaml file of one; kinds dropout, "
                        "delay, bias, glitch, unplug, pause, estop")
    p.add_argument("--quiet", action="store_true", help="do not forward node logs")
    p.set_defaults(func=run, check=check)


class FaultSpec(NamedTuple):
    """--faults: the text plant_sim's ``faults`` parameter gets and the program it parses to."""
    text: str
    program: Any  # twip_sim.faults.FaultProgram


def fault_spec(text: str) -> FaultSpec:
    """A fault program plant_sim will accept (checked here, so a bad one is exit 2 before the
    graph starts, naming the field); a file is passed on by its absolute path."""
    import argparse

    from twip_sim.faults import FaultError, FaultProgram
    try:
        program = FaultProgram.from_spec(text)
    except FaultError as e:
        raise argparse.ArgumentTypeError(str(e)) from None
    stripped = text.strip()
    if stripped and not stripped.startswith("["):
        stripped = str(pathlib.Path(stripped).resolve())
    return FaultSpec(stripped, program)


# What a twip run folder holds (launcher.run_graph, plant_sim's record, the recorder, the plots
# and, with --backend emulated, the device links): a folder holding anything else is not replaced
RUN_FILES = {"params_run.yaml", "run.json", "run.npz",
             "run.rows.tmp", "run.tmp.npz"}  # the last two: a record cut short
RUN_MARKERS = ("params_run.yaml", "run.json")  # launcher.run_graph writes params_run.yaml first
RUN_SUBFOLDERS = {  # folder -> (what its entries may be, test of an entry)
    "bag": ("bag files", lambda e: e.is_file() and not e.is_symlink() and (
        e.suffix == ".mcap" or e.name in ("metadata.yaml", "metadata.yaml.tmp")
        or e.name.endswith(".mcap.reindex"))),
    "logs": ("node logs", lambda e: e.is_file() and not e.is_symlink() and e.suffix == ".log"),
    "plots": ("images", lambda e: e.is_file() and not e.is_symlink() and
              e.suffix.lower() in (".png", ".pdf", ".svg")),
    "devices": ("device links", lambda e: e.is_symlink()),
}


def run_contents(d: pathlib.Path):
    """(files a previous twip run wrote in ``d``, the entries that are not a run's).

    ``d`` is a previous run when it holds a run marker (params_run.yaml or run.json) and the
    second list is empty: only then may `twip launch --record d` replace it. The first list is
    what replacing deletes (files first, then the subfolders, emptied)."""
    ours, foreign = [], []
    entries = sorted(d.iterdir())
    for e in entries:
        if e.name in RUN_FILES and e.is_file() and not e.is_symlink():
            ours.append(e)
        elif e.name in RUN_SUBFOLDERS and e.is_dir() and not e.is_symlink():
            _, ok = RUN_SUBFOLDERS[e.name]
            for f in sorted(e.iterdir()):
                (ours if ok(f) else foreign).append(f)
            ours.append(e)
        else:
            foreign.append(e)
    if not any(d.joinpath(m).is_file() for m in RUN_MARKERS):
        foreign.insert(0, None)  # no marker: not a run
    return ours, foreign


def _not_a_run(d: pathlib.Path, foreign: list) -> str:
    names = [str(f.relative_to(d)) + ("/" if f.is_dir() and not f.is_symlink() else "")
             for f in foreign if f is not None]
    shown = ", ".join(names[:6]) + (f" and {len(names) - 6} more" if len(names) > 6 else "")
    if None in foreign:
        why = "no params_run.yaml or run.json" + (f"; it holds {shown}" if shown else "")
    else:
        why = f"it holds {shown}, which a twip run does not write"
    return f"{d}: exists and is not a twip run folder ({why}); nothing was deleted: " \
           "choose another folder"


def run_folder(text: str):
    """--record DIR: a writable folder that is missing, empty or a previous twip run (which is
    replaced: run_contents); refused at parse time otherwise, so nobody's files are deleted."""
    import argparse
    d = T.output_dir(text)
    p = pathlib.Path(d)
    if p.exists() and not p.is_dir():
        raise argparse.ArgumentTypeError(f"{text}: exists and is not a folder")
    if p.is_dir() and any(p.iterdir()):
        _, foreign = run_contents(p)
        if foreign:
            raise argparse.ArgumentTypeError(_not_a_run(p, foreign))
    return d


def _prepare(run_dir: pathlib.Path) -> None:
    """An existing folder is reused only if it holds a previous twip run: its files are deleted
    one by one (said on stderr), so a file that appeared since the check is kept, and refused."""
    if run_dir.exists() and any(run_dir.iterdir()):
        ours, foreign = run_contents(run_dir)  # checked by run_folder; it may have changed
        if foreign:
            raise T.UsageError(f"--record {_not_a_run(run_dir, foreign)}")
        print(f"twip launch: --record {run_dir}: replacing the previous twip run there "
              f"({len([f for f in ours if not f.is_dir()])} files)", file=sys.stderr)
        for f in ours:
            if f.is_dir():
                try:
                    f.rmdir()
                except OSError:
                    raise T.UsageError(f"--record {run_dir}: {f} is not empty after deleting "
                                       "the run's files (something wrote there meanwhile); "
                                       "left it as it is") from None
            else:
                f.unlink()
    run_dir.mkdir(parents=True, exist_ok=True)


def _v(x, unit, scale=1.0):
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    return f"{x * scale:.3f} {unit}"


def summary_lines(metrics: dict, info: dict, delay: dict | None = None) -> list:
    """A Table-2-style summary (Section 4.2: rise/settling time, overshoot, MAE/RMSE); ``delay``:
    launcher.applied_delay_summary of the run."""
    p, pos = metrics["psi"], metrics["position"]
    lines = [f"scenario {info['scenario']} ({info['mode']}, seed {info['seed']}, "
             f"{info['samples']} samples = {info['samples'] * info['dt']:.2f} s simulated, "
             f"{info['wall_s']:.2f} s wall, "
             f"{info['samples'] * info['dt'] / max(info['wall_s'], 1e-9):.1f}x real time, "
             f"{info['missed_deadlines']} missed deadlines)",
             "",
             "| quantity | rise time | settling time | overshoot | MAE | RMSE |",
             "|---|---|---|---|---|---|",
             f"| pitch psi (target {metrics.get('psi_target_deg', 0.0):g} deg) | "
             f"{_v(p['rise_time_s'], 's')} | {_v(p['settling_time_s'], 's')} | "
             f"{_v(p['overshoot_deg'], 'deg')} | {_v(p['mae_deg'], 'deg')} | "
             f"{_v(p['rmse_deg'], 'deg')} |",
             f"| position P | - | - | {_v(pos['overshoot_mm'], 'mm')} | "
             f"{_v(pos['mae_mm'], 'mm')} | {_v(pos['rmse_mm'], 'mm')} |", ""]
    from twip_sim.scenarios import position_note
    note = position_note(info["scenario"])
    if note:
        lines[-1:-1] = [f"({note})"]
    extra = {k: v for k, v in metrics.items() if k not in ("psi", "position", "psi_target_deg")}
    for k, v in extra.items():
        lines.append(f"  {k}: {v:.4g}" if isinstance(v, float) else f"  {k}: {v}")
    if info.get("latency_ms"):
        lat = info["latency_ms"]
        lines.append(f"  sample -> motor command (wall): p50 {lat['p50']:.2f} ms, "
                     f"p99 {lat['p99']:.2f} ms")
    if delay:
        lines.append(f"  commands acted after: p50 {delay['p50_ms']:.2f} ms, p99 "
                     f"{delay['p99_ms']:.2f} ms, max {delay['max_ms']:.2f} ms; "
                     f"{delay['beyond_certified']} of {delay['n']} beyond the "
                     f"{delay['certified_max_ms']:g} ms certified for a varying delay "
                     "(docs/design.md)")
    return lines


def _bag_loss(bag: pathlib.Path) -> str:
    """The recorder's "lost N of M messages" line of a run's bag ('' without counts)."""
    from twip_bringup.bag import metadata as md
    try:
        loss = md.recorder_loss(md.custom_data(bag))
    except ValueError as e:  # the summary goes on; say why the counts are missing
        return f"recorder: loss counts not readable ({e})"
    return md.loss_line(loss) if loss else ""


def record_run_arrays(rec: dict, label: str) -> dict:
    """The record in the shape of twip analyze's run arrays (for its paper-style plot)."""
    t = rec["t"]
    return {"bag": label, "source": "truth", "t": t, "psi": rec["psi"], "position": rec["p"],
            "velocity": rec["v"], "voltage_l": (t, rec["v_left"]),
            "voltage_r": (t, rec["v_right"]), "force_l": (t, rec["f_l_true"]),
            "force_r": (t, rec["f_r_true"])}


def check(args) -> None:
    """Checks across options, run by cli.main before --record's folder is created."""
    if args.faults and args.backend == "emulated" and args.faults.program.has("estop"):
        raise T.UsageError("--faults: an estop fault with --backend emulated: the emulated "
                           "MCU has the input (ros2 service call "
                           "/device_emulator/fault/mcu_estop_on std_srvs/srv/Trigger)")


def run(args) -> int:
    import signal
    # Ctrl-C (and SIGTERM) stop the graph cleanly, even where the shell started us with SIGINT
    # ignored (a background job)
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, signal.default_int_handler)
    signal.signal(signal.SIGHUP, signal.default_int_handler)  # a closed terminal: stop cleanly
    if args.mode is None:  # a person at the keyboard needs real time
        args.mode = L.default_mode(args.scenario)
    faults = args.faults.text if args.faults else ""
    tmp = None
    if args.record:
        run_dir = pathlib.Path(args.record)
        _prepare(run_dir)
    else:
        tmp = tempfile.TemporaryDirectory(prefix="twip_launch_")
        run_dir = pathlib.Path(tmp.name)
    log = (lambda line: None) if args.quiet else (lambda line: print(line, flush=True))
    interrupted = False
    try:
        try:
            res = L.run_graph(args.scenario, args.mode, seed=args.seed, run_dir=run_dir,
                              record_bag=bool(args.record), duration_s=args.duration, log=log,
                              backend=args.backend,
                              node_overrides={"plant_sim": {"faults": faults}}
                              if faults else None)
            first = ("" if res.first_sample_s is None else
                     f", sample 0 at {res.first_sample_s:.2f} s")
            print(f"graph up in {res.startup_s:.2f} s{first}; run took {res.wall_s:.2f} s")
        except KeyboardInterrupt:
            interrupted = True
            print("twip launch: interrupted; the graph was stopped", file=sys.stderr)
        except L.NodeDied as e:
            where = f" (log: {run_dir / 'logs' / (e.name + '.log')})" if args.record else ""
            what = "refused its configuration" if e.code == 2 else "failed"
            print(f"twip launch: node {e.name} exited with status {e.code}: {what}{where}"
                  + "".join(f"\n  [{e.name}] {ln}" for ln in e.tail[-TAIL_SHOWN:]),
                  file=sys.stderr)
            return 2 if e.code == 2 else 1  # nodes exit 2 on a configuration error
        except TimeoutError as e:
            print(f"twip launch: {e}", file=sys.stderr)
            return 1
        record = run_dir / "run"
        if not record.with_suffix(".npz").exists():
            print("twip launch: no run record was written", file=sys.stderr)
            return 130 if interrupted else 1
        rec, info = L.load_record(record)
        print()
        if len(rec["t"]) < 2:
            print(f"run stopped after {len(rec['t'])} sample(s): too short for metrics")
            return 130 if interrupted else 1
        from twip_control.design.config import load_design_config
        delay = L.applied_delay_summary(rec, load_design_config()["varying_delay_max_s"])
        for line in summary_lines(L.metrics_of(rec, info), info, delay):
            print(line)
        if args.record:
            print()
            bag = run_dir / "bag"
            print(f"bag:    {bag}" if bag.exists() else "bag:    (none written)")
            loss = _bag_loss(bag)
            if loss:
                print(f"        {loss}")
            print(f"record: {record.with_suffix('.npz')}")
            print(f"logs:   {run_dir / 'logs'}")
            try:
                from twip_bringup.cmd_analyze import plot_run
                plots = run_dir / "plots"
                plots.mkdir(exist_ok=True)
                png = plots / f"{args.scenario}.png"
                plot_run(record_run_arrays(rec, str(run_dir)), {"metrics": L.metrics_of(rec,
                                                                                        info)},
                         png)
                print(f"plots:  {png}")
            except Exception as e:  # noqa: BLE001 - plotting must not hide the run's result
                print(f"plots:  not written ({e!r})", file=sys.stderr)
        return 130 if interrupted else 0
    finally:
        if tmp:
            tmp.cleanup()
