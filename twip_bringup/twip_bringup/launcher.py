"""Start the node graph as separate processes, supervise it, stop it (no ROS launch package needed).

Why our own launcher: ros2launch is not on PyPI. Each node runs as its own process in its own
process group (``ros2 run`` would not forward signals; we signal the group), started as
``<python> -m <module> --ros-args ...`` with the parameter files of config/ (the same files a
full ROS install's launch file passes) and the scenario's overrides. Node output is forwarded
line by line with a ``[node]`` prefix. Stop order: SIGINT, then SIGTERM, then SIGKILL per group.
"""
from __future__ import annotations

import collections
import dataclasses
import os
import pathlib
import signal
import subprocess
import sys
import threading
import time
from typing import Callable, Optional, Sequence

CONFIG_FILES = ("control.yaml", "design.yaml", "sim.yaml", "nodes.yaml")
START_MARK = "graph ready after"
TAIL_LINES = 8  # output lines kept per node for the report of a node that died  # plant_sim's log line when it sends sample 0


@dataclasses.dataclass(frozen=True)
class NodeSpec:
    name: str
    package: str
    executable: str
    module: str
    sim_time: bool = True


GRAPH = (
    NodeSpec("plant_sim", "twip_sim", "plant_sim", "twip_sim.nodes.plant_sim", sim_time=False),
    NodeSpec("imu_driver", "twip_drivers", "imu_driver", "twip_drivers.nodes.imu_driver"),
    NodeSpec("encoder_driver", "twip_drivers", "encoder_driver",
             "twip_drivers.nodes.encoder_driver"),
    NodeSpec("force_driver", "twip_drivers", "force_driver", "twip_drivers.nodes.force_driver"),
    NodeSpec("handrail_intent", "twip_control", "handrail_intent",
             "twip_control.nodes.handrail_intent"),
    NodeSpec("cascade", "twip_control", "cascade", "twip_control.nodes.cascade"),
    NodeSpec("steering", "twip_control", "steering", "twip_control.nodes.steering"),
    NodeSpec("mixer", "twip_control", "mixer", "twip_control.nodes.mixer"),
    NodeSpec("safety_supervisor", "twip_control", "safety_supervisor",
             "twip_control.nodes.supervisor"),
)
RECORDER = NodeSpec("recorder", "twip_bringup", "recorder", "twip_bringup.nodes.recorder",
                    sim_time=False)
INTERACTIVE = "interactive"  # = twip_sim.nodes.plant_sim.INTERACTIVE (a test checks; importing
# plant_sim here would load rclpy for every `twip` command, `twip sim` included)


def scenario_names() -> tuple:
    """Every scenario the graph runs: twip_sim's registry (what `twip sim` runs) plus plant_sim's
    ``interactive``; read from the registry so this list cannot drift from the simulator's."""
    from twip_sim.scenarios import SCENARIOS as REGISTRY
    return tuple(REGISTRY) + (INTERACTIVE,)


SCENARIOS = scenario_names()


def default_mode(scenario: str) -> str:
    """realtime for the interactive scenario (a person at the keyboard), else lockstep."""
    return "realtime" if scenario == INTERACTIVE else "lockstep"


BACKENDS = ("sim", "emulated")  # emulated: twip_drivers.emulated_graph (docs/devices.md)


def param_files(config_dir: Optional[pathlib.Path] = None) -> list:
    from twip_msgs_py.paths import config_dir as cfg_dir
    d = pathlib.Path(config_dir) if config_dir else cfg_dir()
    return [str(d / f) for f in CONFIG_FILES if (d / f).is_file()]


LOCKSTEP_FORCE_TIMEOUT_S = 0.3


def scenario_overrides(scenario: str, mode: str, seed: int, record_path: str = "",
                       duration_s: float = 0.0, extra_wait: Sequence[str] = (),
                       recorder_node: str = "") -> dict:
    """{node: {param: value}}: what the scenario sets in each node (as offline.build does).

    ``recorder_node``: the run is recorded by that node; every node then reports ready only
    once the recorder has matched the topics it publishes (ShellNode.unrecorded), so the bag
    holds every sample from sample 0 on."""
    from twip_sim.nodes.plant_sim import get_scenario
    sc = get_scenario(scenario, duration_s)
    # plant_sim waits for every node of the graph (the supervisor too: the mixer pairs its
    # decision with each sample); the mixer arms the supervisor (the offline simulator starts
    # balancing; docs/safety.md, "Auto-arm")
    graph_nodes = tuple(s.name for s in GRAPH if s.name != "plant_sim")
    over = {
        "plant_sim": {"scenario": scenario, "mode": mode, "seed": seed,
                      "record_path": record_path, "duration_s": float(duration_s),
                      "wait_for": ",".join(graph_nodes + tuple(extra_wait))},
        "cascade": {"loops": sc.loops,
                    **({"encoder_timeout_s": LOCKSTEP_FORCE_TIMEOUT_S}
                       if mode == "lockstep" else {})},
        # lockstep: a loaded machine may hold a grip back for tens of ms; stale only after
        # 0.3 s of wall time (below plant_sim's 1 s step deadline and the mixer's 0.5 s)
        "handrail_intent": {"intent.mode": sc.intent_mode,
                            **({"force_timeout_s": LOCKSTEP_FORCE_TIMEOUT_S}
                               if mode == "lockstep" else {})},
        "mixer": {"auto_arm": True},
        **({"safety_supervisor": {"input_timeout_s": LOCKSTEP_FORCE_TIMEOUT_S + 0.05}}
           if mode == "lockstep" else {}),
    }
    if recorder_node:
        for name in ("plant_sim",) + graph_nodes + tuple(extra_wait):
            over.setdefault(name, {})["recorder_node"] = recorder_node
    return over


def write_overrides(path: pathlib.Path, overrides: dict, specs: Sequence[NodeSpec]) -> str:
    """A parameter file with the run's overrides (and use_sim_time), passed after config/.

    Why a file and not ``-p``: rcl lets a ``--params-file`` value win over ``-p`` (measured), and
    among files the last one wins, so the run's own file goes last.
    """
    import yaml
    doc = {}
    for spec in specs:
        params = dict(overrides.get(spec.name, {}))
        params["use_sim_time"] = spec.sim_time
        doc[spec.name] = {"ros__parameters": params}
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump(doc, sort_keys=True))
    return str(path)


def node_argv(spec: NodeSpec, files: Sequence[str], python: str = sys.executable) -> list:
    argv = [python, "-m", spec.module, "--ros-args"]
    for f in files:
        argv += ["--params-file", f]
    return argv


def default_env() -> dict:
    env = dict(os.environ)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env.setdefault("PYTHONUNBUFFERED", "1")
    env.setdefault("RCUTILS_COLORIZED_OUTPUT", "0")
    env.setdefault("RCUTILS_CONSOLE_OUTPUT_FORMAT", "[{severity}] {message}")
    # Fast DDS publishes from the caller's thread instead of handing each sample to its
    # asynchronous sender thread: one thread wake-up less per hop of the sample's chain
    # (measured: lockstep p99 sensor->command 12 -> 6 ms at load ~7; noisy, see the commit)
    env.setdefault("RMW_FASTRTPS_PUBLICATION_MODE", "SYNCHRONOUS")
    # OpenBLAS starts a thread per core, and after the last BLAS call (the controller design
    # at a node's start-up: Riccati, Schur) its extra thread busy-waits, measured 0.11 s of
    # CPU, before it sleeps. The nodes' matrices are 10 x 10 at most and no control step calls
    # BLAS, so the threads never help; with ten nodes starting on two cores their spin takes
    # CPU from the others (docs/running.md, "Suite time")
    env.setdefault("OPENBLAS_NUM_THREADS", "1")
    return env


def scheduling(env: dict) -> Optional[Callable[[], None]]:
    """The node processes' nice value from ``TWIP_NICE`` (-20..19) as a ``preexec_fn`` for
    Popen; None when unset.

    Why: on a loaded machine a realtime run misses deadlines because every hop of a sample
    waits for a CPU; a raised priority (negative nice, root or RLIMIT_NICE) shortens that.
    No real-time (FIFO) option on purpose: measured here, a node spinning during shutdown at
    SCHED_FIFO starved the whole machine (and the launcher that would have killed it).
    Refused with the reason (naming the variable) when invalid or not permitted.
    """
    import resource
    raw = env.get("TWIP_NICE", "").strip()
    if not raw:
        return None
    try:
        nice = int(raw)
    except ValueError:
        raise ValueError(f"TWIP_NICE={raw!r}: expected an integer in [-20, 19]") from None
    if not -20 <= nice <= 19:
        raise ValueError(f"TWIP_NICE={nice}: expected an integer in [-20, 19]")
    if nice < os.nice(0) and os.geteuid() != 0:
        soft = resource.getrlimit(resource.RLIMIT_NICE)[0]
        if soft != resource.RLIM_INFINITY and 20 - soft > nice:
            raise ValueError(f"TWIP_NICE={nice}: this user may not go below nice {20 - soft} "
                             "(RLIMIT_NICE; see `ulimit -e`)")

    def apply() -> None:  # in the child, before exec: every thread it creates inherits it
        os.setpriority(os.PRIO_PROCESS, 0, nice)

    return apply


class NodeDied(RuntimeError):
    """A node process exited; ``tail``: its last output lines (the reason, e.g. a config
    error: nodes exit 2 on one), also when the log was not forwarded (--quiet)."""

    def __init__(self, name: str, code: int, tail: Sequence[str] = ()):
        super().__init__(f"node {name} exited with status {code}")
        self.name, self.code, self.tail = name, code, list(tail)


def clean_exit(code) -> bool:
    """A node process's exit code that counts as a clean stop: 0, or node_tools._teardown's
    SIGALRM (its DDS teardown hung after ``on_shutdown`` and the last /diagnostics had finished;
    docs/safety.md). Tests that start nodes themselves use the same rule as Graph.stop."""
    return code == 0 or code == -signal.SIGALRM


class Graph:
    """The running processes of one graph; ``with Graph(...) as g:`` stops them on exit."""

    def __init__(self, specs: Sequence[NodeSpec], argv_for: Callable[[NodeSpec], list],
                 env: Optional[dict] = None, log: Callable[[str], None] = None,
                 log_dir: Optional[pathlib.Path] = None):
        self.specs = list(specs)
        self.argv_for = argv_for
        self.env = env or default_env()
        self.log = log or (lambda line: print(line, flush=True))
        self.log_dir = pathlib.Path(log_dir) if log_dir else None
        self.procs: dict[str, subprocess.Popen] = {}
        self._threads: list = []
        self._forwarders: dict[str, threading.Thread] = {}
        self.tails: dict[str, collections.deque] = {}  # last TAIL_LINES lines per node
        self.t_start = None
        self.run_started = threading.Event()  # plant_sim logged START_MARK: sample 0 is out
        self.t_run_started = None  # monotonic time of that line
        self._shm_cleaned = False

    def start(self) -> None:
        """Start every node; if that fails part-way (Ctrl-C, a Popen error), the nodes already
        started are stopped before the error goes on (``__exit__`` would not run: the failure
        is inside ``__enter__``, and the nodes, in their own sessions, would be orphaned)."""
        try:
            self._start()
        except BaseException:
            self.stop(order=(RECORDER.name,))
            raise

    def _start(self) -> None:
        self.t_start = time.monotonic()
        if self.log_dir:
            self.log_dir.mkdir(parents=True, exist_ok=True)
        prio = scheduling(self.env)
        from twip_msgs_py.node_tools import PARENT_ENV
        env = {**self.env, PARENT_ENV: str(os.getpid())}  # nodes stop if we are killed
        for spec in self.specs:
            p = subprocess.Popen(self.argv_for(spec), env=env, stdout=subprocess.PIPE,
                                 stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                 start_new_session=True, text=True, bufsize=1,
                                 preexec_fn=prio)
            self.procs[spec.name] = p
            self.tails[spec.name] = collections.deque(maxlen=TAIL_LINES)
            th = threading.Thread(target=self._forward, args=(spec.name, p), daemon=True)
            th.start()
            self._threads.append(th)
            self._forwarders[spec.name] = th

    def _forward(self, name: str, p: subprocess.Popen) -> None:
        f = open(self.log_dir / f"{name}.log", "w") if self.log_dir else None
        try:
            for line in p.stdout:
                line = line.rstrip("\n")
                if name == "plant_sim" and START_MARK in line:
                    self.t_run_started = time.monotonic()
                    self.run_started.set()
                self.tails[name].append(line)
                if f:
                    f.write(line + "\n")
                try:
                    self.log(f"[{name}] {line}")
                except Exception:  # noqa: BLE001  (a closed stdout: `twip launch | head`)
                    # the pipe must still be read, or the node blocks once it is full and a
                    # lockstep graph stalls; its logs/<node>.log keeps every line
                    pass
        finally:
            if f:
                f.close()

    def drain_output(self, name: str, timeout: float = 5.0) -> None:
        """Wait until ``name``'s output (an exited process) has been read and forwarded."""
        th = self._forwarders.get(name)
        if th is not None:
            th.join(timeout=timeout)

    def pids(self) -> dict:
        return {n: p.pid for n, p in self.procs.items()}

    def cpu_times(self) -> dict:
        """{name: user+system CPU seconds} of every running process (Linux /proc)."""
        tick = os.sysconf("SC_CLK_TCK")
        out = {}
        for n, p in self.procs.items():
            try:
                with open(f"/proc/{p.pid}/stat") as f:
                    fields = f.read().rsplit(")", 1)[1].split()
                out[n] = (int(fields[11]) + int(fields[12])) / tick
            except (OSError, IndexError, ValueError):
                pass
        return out

    def check_alive(self, allow_exit0: Sequence[str] = ()) -> None:
        """Raise NodeDied for the first node that has exited (exit 0 allowed for the named)."""
        for name, p in self.procs.items():
            code = p.poll()
            if code is not None and not (code == 0 and name in allow_exit0):
                self.drain_output(name, 2.0)  # its last lines (the reason) are still in the pipe
                raise NodeDied(name, code, self.tails.get(name, ()))

    def wait_in_graph(self, names: Sequence[str], timeout: float = 30.0,
                      may_finish: Sequence[str] = ("plant_sim",),
                      every: Optional[Callable[[], None]] = None) -> float:
        """Poll the ROS graph until every node name is visible; returns the seconds since start.

        A node of ``may_finish`` that already exited 0 (a short run) counts as seen. ``every``
        is called at each poll, as in ``wait_exit``: the run may already be going (plant_sim
        starts once its own discovery matched every endpoint, often before this probe sees the
        last node)."""
        import rclpy
        ctx = rclpy.Context()
        rclpy.init(context=ctx)
        try:
            node = rclpy.create_node("twip_launcher_probe", context=ctx,
                                     start_parameter_services=False)
            t0 = time.monotonic()
            while True:
                if every:
                    every()
                seen = set(node.get_node_names())
                seen |= {n for n in may_finish if n in self.procs and self.procs[n].poll() == 0}
                missing = [n for n in names if n not in seen]
                if not missing:
                    return time.monotonic() - (self.t_start or t0)
                self.check_alive(allow_exit0=may_finish)
                if time.monotonic() - t0 > timeout:
                    raise TimeoutError(f"nodes not in the ROS graph after {timeout} s: {missing}")
                time.sleep(0.05)
        finally:
            rclpy.shutdown(context=ctx)

    def wait_exit(self, name: str, timeout: Optional[float] = None,
                  every: Optional[Callable[[], None]] = None) -> int:
        """Wait for ``name`` to exit 0, raising NodeDied if any node dies first; ``every`` is
        called at each poll (e.g. to sample CPU times)."""
        t0 = time.monotonic()
        while True:
            if every:
                every()
            code = self.procs[name].poll()
            if code is not None:
                if not clean_exit(code):  # the same rule as stop(): a hung teardown is exit 0
                    self.drain_output(name, 2.0)
                    raise NodeDied(name, code, self.tails.get(name, ()))
                return 0
            self.check_alive(allow_exit0=(name,))
            if timeout is not None and time.monotonic() - t0 > timeout:
                raise TimeoutError(f"{name} did not finish within {timeout} s")
            time.sleep(0.05)

    def stop(self, grace: float = 5.0, order: Sequence[str] = (), last_grace: float = 30.0) -> dict:
        """SIGINT every process group, then SIGTERM, then SIGKILL; returns exit codes.

        ``order``: names stopped after all the others have exited, one by one, each with
        ``last_grace`` s to finish -- the recorder, so it drains everything still queued for it
        (a lockstep run can leave it seconds behind on a loaded machine; the messages of exited
        publishers stay in its readers) before it writes the summary.
        """
        first = [n for n in self.procs if n not in order]
        groups = [(first, grace)] + [([n], last_grace) for n in order if n in self.procs]
        # a second Ctrl-C (or SIGTERM) while stopping must not cut the stop short and leave
        # nodes running in their own sessions: ignored until every process group is signalled
        main = threading.current_thread() is threading.main_thread()
        saved = [(sig, signal.signal(sig, signal.SIG_IGN)) for sig in
                 (signal.SIGINT, signal.SIGTERM)] if main else []
        try:
            for names, g in groups:
                self._signal_group(names, g)
        finally:
            for sig, old in saved:
                if old is not None:  # None: a handler not set from Python, nothing to restore
                    signal.signal(sig, old)
        for th in self._threads:
            th.join(timeout=1.0)
        codes = {n: p.poll() for n, p in self.procs.items()}
        # ended by a signal (SIGALRM of a hung teardown too): its segment may be left behind
        killed = sorted(n for n, c in codes.items() if c is not None and c < 0)
        for n, c in codes.items():
            if c != 0 and clean_exit(c):
                from twip_msgs_py.node_tools import TEARDOWN_ALARM_S
                self.log(f"[launcher] {n}: its DDS teardown hung and its "
                         f"{TEARDOWN_ALARM_S:g} s alarm ended it; counted as exit 0")
                codes[n] = 0
        if killed and not self._shm_cleaned:
            self._shm_cleaned = True
            self._clean_shm(killed)
        return codes

    def _clean_shm(self, killed: Sequence[str]) -> None:
        """A node ended by a signal leaves its Fast DDS segment in /dev/shm: remove it
        (``fastdds shm clean``, shm_clean.py)."""
        from .shm_clean import clean_zombies
        try:
            res = clean_zombies()
        except (OSError, RuntimeError, subprocess.TimeoutExpired) as e:
            self.log(f"[launcher] could not clean /dev/shm after {', '.join(killed)}: {e}")
            return
        if res is None:
            self.log(f"[launcher] {', '.join(killed)} ended by a signal; no `fastdds` tool to "
                     "remove the shared memory they leave in /dev/shm")
        else:
            self.log(f"[launcher] {', '.join(killed)} ended by a signal: fastdds shm clean "
                     f"removed {res.segments} leftover segments and {res.ports} ports")

    def _signal_group(self, names: Sequence[str], grace: float) -> None:
        for sig, wait in ((signal.SIGINT, grace), (signal.SIGTERM, 2.0), (signal.SIGKILL, 2.0)):
            alive = [n for n in names if self.procs[n].poll() is None]
            if not alive:
                break
            for n in alive:
                try:
                    os.killpg(self.procs[n].pid, sig)
                except ProcessLookupError:
                    pass
            t0 = time.monotonic()
            while time.monotonic() - t0 < wait and any(self.procs[n].poll() is None
                                                        for n in alive):
                time.sleep(0.02)

    def __enter__(self):
        self.start()
        return self

    def __exit__(self, *exc):
        self.stop(order=(RECORDER.name,))
        return False


@dataclasses.dataclass
class RunResult:
    scenario: str
    mode: str
    record: Optional[pathlib.Path]
    bag: Optional[pathlib.Path]
    startup_s: float
    wall_s: float  # s from sample 0 (plant_sim's start line) to plant_sim's exit
    codes: dict
    info: dict
    cpu_percent: dict = dataclasses.field(default_factory=dict)
    # s from the first node's start to plant_sim starting sample 0 (None: it never did). Not
    # ordered with startup_s (the launcher's probe seeing every node): plant_sim starts once its
    # own discovery matched every endpoint, often before the probe sees the last node (3.31 s
    # against 3.90 s measured), and later when it must first compile its kernel (23.6 s when
    # that compile took 16-18 s; 1-3 s now)
    first_sample_s: Optional[float] = None


def run_graph(scenario: str = "walk_assist", mode: str = "lockstep", seed: int = 0,
              run_dir: Optional[pathlib.Path] = None, record_bag: bool = False,
              duration_s: float = 0.0, log: Callable[[str], None] = None,
              ready_timeout: float = 60.0, specs: Sequence[NodeSpec] = GRAPH,
              node_overrides: Optional[dict] = None,
              every: Optional[Callable[[Graph], None]] = None,
              backend: str = "sim") -> RunResult:
    """Start the graph, run one scenario to its end, stop everything; raises NodeDied.

    ``node_overrides``: {node: {param: value}} on top of the scenario's (also for the recorder).
    ``every(graph)`` is called at each supervision poll (50 ms) from the processes' start to the
    run's end (also while the launcher waits to see every node: sample 0 may come first), e.g.
    to sample the processes' memory (``graph.pids()``) or to print progress;
    ``graph.run_started`` tells whether sample 0 is out.
    ``backend``: ``sim`` (plant_sim publishes the device topics) or ``emulated`` (the plant behind
    the pty device emulators and the serial bridges: twip_drivers.emulated_graph's process list,
    remaps and parameters; the pty links go to ``<run_dir>/devices``)."""
    import json
    import tempfile
    if backend not in BACKENDS:
        raise ValueError(f"backend={backend!r}: one of {', '.join(BACKENDS)}")
    run_dir = pathlib.Path(run_dir) if run_dir else None
    tmp = None if run_dir else tempfile.TemporaryDirectory(prefix="twip_run_")
    work = run_dir if run_dir else pathlib.Path(tmp.name)
    rec = str(run_dir / "run") if run_dir else ""
    bag = run_dir / "bag" if (run_dir and record_bag) else None
    files = param_files()
    specs = list(specs)
    remap = (lambda name: [])
    extra_wait: tuple = ()
    if backend == "emulated":
        from twip_drivers import emulated_graph as E
        specs = [NodeSpec(*n) for n in E.NODES if n[0] not in {s.name for s in specs}] + specs
        extra_wait = E.NAMES
        files = files + [str(pathlib.Path(files[0]).with_name(E.PARAM_FILE))]
        remap = E.remap_args
    # with a bag every node waits for the recorder on the contract topics it publishes; in the
    # emulated graph plant_sim's device topics are remapped to /emu/device/* (not recorded)
    over = scenario_overrides(scenario, mode, seed, rec, duration_s, extra_wait=extra_wait,
                              recorder_node=RECORDER.name if bag else "")
    if backend == "emulated":
        for n, o in E.overrides(str(work / "devices"), mode).items():
            over.setdefault(n, {}).update(o)
    if bag:
        specs.insert(0, RECORDER)
        over["recorder"] = {"output_dir": str(bag),
                            "run_info": f"scenario={scenario} mode={mode} seed={seed}"}
    for n, o in (node_overrides or {}).items():
        over.setdefault(n, {}).update(o)

    ofile = write_overrides(work / "params_run.yaml", over, specs)

    def argv(spec):
        return node_argv(spec, (files if spec is not RECORDER else []) + [ofile]) + \
            remap(spec.name)

    graph = Graph(specs, argv, log=log, log_dir=run_dir / "logs" if run_dir else None)
    with graph:
        t0 = time.monotonic()
        cpu0, cpu1, t_cpu = {}, {}, {}

        def sample_cpu():  # CPU from sample 0 on (not the start-up: the design synthesis)
            nonlocal t0
            if not graph.run_started.is_set():
                return
            now = graph.cpu_times()
            if not cpu0:
                cpu0.update(now)
                t0 = time.monotonic()
            for n, v in now.items():
                cpu1[n], t_cpu[n] = v, time.monotonic()

        from twip_sim.nodes.plant_sim import get_scenario
        sim_s = get_scenario(scenario, duration_s).duration_s
        # a hung graph must not hang the caller: generous bound, none for interactive runs
        limit = None if scenario == "interactive" and not duration_s else 60.0 + 5.0 * sim_s
        def poll():
            sample_cpu()
            if every is not None:
                every(graph)

        # the hooks run from the start: sample 0 may come before the probe sees every node
        # (a fault test whose hook must act during a 3 s pause at 2 s of sim time depended on
        # the probe's discovery being quick)
        startup = graph.wait_in_graph([s.name for s in specs], timeout=ready_timeout,
                                      every=poll)
        if not cpu0:
            t0 = time.monotonic()
        graph.wait_exit("plant_sim", timeout=limit, every=poll)
        # the run from sample 0 on: plant_sim may start before the probe above saw every node
        # (a short run was then reported as taking 0.00 s)
        wall = time.monotonic() - (graph.t_run_started if graph.t_run_started is not None
                                   else t0)
        codes = graph.stop(order=(RECORDER.name,))
    cpu = {n: round(100.0 * (cpu1[n] - cpu0[n]) / max(t_cpu[n] - t0, 1e-9), 1)
           for n in cpu1 if n in cpu0}
    bad = {n: c for n, c in codes.items() if c not in (0, None)}
    if bad:
        n = sorted(bad)[0]
        raise NodeDied(n, bad[n], graph.tails.get(n, ()))
    info = {}
    if rec and pathlib.Path(rec + ".json").is_file():
        info = json.loads(pathlib.Path(rec + ".json").read_text())
    first = (graph.t_run_started - graph.t_start) if graph.t_run_started is not None else None
    return RunResult(scenario, mode, pathlib.Path(rec + ".npz") if rec else None, bag, startup,
                     wall, codes, info, cpu, first)


def load_record(path) -> tuple:
    """(rec dict of arrays, info dict) of a plant_sim run record."""
    import json

    import numpy as np
    path = pathlib.Path(path)
    with np.load(path.with_suffix(".npz")) as z:
        rec = {k: z[k] for k in z.files}
    return rec, json.loads(path.with_suffix(".json").read_text())


def applied_delay_summary(rec: dict, certified_max_s: float):
    """How late the fresh commands of a run acted (realtime: when they arrived; lockstep: the
    fixed actuation delay), against the range twip design certifies for a delay that varies from
    sample to sample (design.varying_delay_max_s, docs/design.md). None without delays.
    {p50_ms, p99_ms, max_ms, n, beyond_certified, certified_max_ms}; held commands (missed
    deadlines) are counted by the run's missed deadlines, not here."""
    import numpy as np
    d = np.asarray(rec.get("applied_delay_s", ()), dtype=float)
    if "cmd_fresh" in rec and len(d):
        d = d[np.asarray(rec["cmd_fresh"]) == 1.0]
    d = d[np.isfinite(d)]
    if not d.size:
        return None
    return {"p50_ms": float(np.percentile(d, 50) * 1e3),
            "p99_ms": float(np.percentile(d, 99) * 1e3), "max_ms": float(d.max() * 1e3),
            "n": int(d.size),
            "beyond_certified": int(np.sum(d > certified_max_s)),
            "certified_max_ms": float(certified_max_s * 1e3)}


def metrics_of(rec: dict, info: dict) -> dict:
    """The offline simulator's metrics (twip_sim.offline.Result.metrics) of a run record."""
    import numpy as np

    from twip_sim import offline
    full = {k: rec.get(k, np.full(len(rec["t"]), np.nan)) for k in offline.RECORD}
    windows = offline.windows_within(info["windows"], float(rec["t"][-1]))
    res = offline.Result(info["scenario"], info["params"], info["seed"],
                         info["balance_point_deg"], info["dt"], full, info["wall_s"], windows)
    return res.metrics


def record_metrics(path) -> dict:
    """Metrics of a plant_sim run record (``<run dir>/run``)."""
    return metrics_of(*load_record(path))
