"""The middleware floor: what the graph's processes and topics cost with no work in them.

Why: issue 5's speed targets (sensor -> command p99 <= 3 ms, lockstep >= 20x real time) are
about the whole graph, and most of its time is rclpy and DDS per message (docs/performance.md,
"Where the CPU goes"). This benchmark runs a *skeleton* of the graph: the same nine processes,
the same topics with the same message types, QoS and sizes, the same pairing of each sample's
inputs by stamp, ``use_sim_time`` (so every node takes /clock), the same executor and
environment as `twip launch` -- but every callback only forwards: no validation, no cores, no
plant. Whatever the real graph does on top can only be slower, so if the skeleton misses a
target on a machine, no node code can meet it there. ``ROLES`` is checked against the running
graph's own subscriptions and publications by tests/test_middleware_floor.py.

A second skeleton, ``MINIMAL_ROLES``, is the fewest processes and messages issue 5 allows (its
eight nodes, each sample's control path and /clock only): the floor of any design of the graph
in these processes on this machine.

Run: ``twip bench --only floor`` (both skeletons, both modes), or one process by hand:
``python -m twip_bringup.middleware_floor ROLE lockstep|realtime SAMPLES graph|minimal``.
"""
from __future__ import annotations

import dataclasses
import json
import os
import sys
import time
from typing import Callable, Optional

from twip_msgs_py import contract

MODES = ("lockstep", "realtime")  # = plant_sim's (not imported: it would load its node here)
PERIOD_NS = int(round(1e9 / contract.CONTROL_RATE_HZ))
RESULT_MARK = "floor result: "  # plant_sim's line with the JSON figures
LOCKSTEP_DEADLINE_S = 0.25  # a lockstep sample unanswered this long counts as lost
WARMUP = 20  # first samples left out of the latency figures (caches, first matches)
LOCKSTEP_SAMPLES = 2000  # floor()'s defaults (`twip bench` prints them)
REALTIME_SAMPLES = 800   # samples of the control rate (20 s at 40 Hz)
# plant_sim publishes /clock, then starts the sample's clock (its `sent` time) and publishes the
# device readings, handrail first (the longest chain); the ground truth goes out last
PLANT_OUTPUTS = ("clock", "device_handrail", "device_imu", "device_encoders", "ground_truth")


@dataclasses.dataclass(frozen=True)
class Role:
    """One process of the skeleton, as the real node: ``stages`` ((awaited keys, outputs), ...)
    fire in order per sample stamp, each when its keys of that stamp are in and the stage before
    it has fired (the cascade: odometry on IMU + wheels, then the voltage on the intent);
    ``newest``: subscriptions it does not wait for (newest value, event topics)."""

    stages: tuple
    newest: tuple = ()
    sim_time: bool = True
    events: tuple = ()  # publishers the real node has for event topics (never per sample)
    diagnostics: bool = True  # publishes /diagnostics at 1 Hz, as every node of the graph

    @property
    def awaited(self) -> tuple:
        return tuple(k for keys, _ in self.stages for k in keys)

    @property
    def outputs(self) -> tuple:
        return tuple(k for _, outs in self.stages for k in outs)


def _one(awaited, outputs, **kw) -> Role:
    return Role(((tuple(awaited), tuple(outputs)),), **kw)


ROLES = {
    "plant_sim": _one(("device_motor_cmd",), PLANT_OUTPUTS, newest=("cascade_state", "diagnostics"),
                      sim_time=False, events=("goal", "hardware_estop")),
    "imu_driver": _one(("device_imu",), ("imu",)),
    "encoder_driver": _one(("device_encoders",), ("joint_states",)),
    "force_driver": _one(("device_handrail",), ("handrail_left", "handrail_right")),
    # the controllers' newest /safety/state (stop ramp) and /device/motor_cmd (0 V: hold)
    "handrail_intent": _one(("handrail_left", "handrail_right"), ("intent",),
                            newest=("odom", "goal", "safety_state", "device_motor_cmd")),
    "cascade": Role(((("imu", "joint_states"), ("odom",)),
                     (("intent",), ("balance_voltage", "cascade_state"))),
                    newest=("safety_state", "device_motor_cmd")),
    "steering": _one(("imu", "intent"), ("steering_voltage",),
                     newest=("safety_state", "device_motor_cmd")),
    "mixer": _one(("balance_voltage", "steering_voltage", "safety_state"), ("device_motor_cmd",)),
    # its own /clock subscription besides the time source's (input-timeout stall detection)
    "safety_supervisor": _one(("imu", "joint_states", "handrail_left", "handrail_right",
                               "intent"), ("safety_state",),
                              newest=("odom", "estop", "hardware_estop", "clock")),
}

# The fewest processes and messages issue 5 allows: its nodes (no supervisor, issue 6), each
# sample's control path only (no odometry, cascade state, ground truth, diagnostics), /clock.
MINIMAL_ROLES = {
    "plant_sim": _one(("device_motor_cmd",), PLANT_OUTPUTS[:-1], sim_time=False,
                      diagnostics=False),
    "imu_driver": _one(("device_imu",), ("imu",), diagnostics=False),
    "encoder_driver": _one(("device_encoders",), ("joint_states",), diagnostics=False),
    "force_driver": _one(("device_handrail",), ("handrail_left", "handrail_right"),
                         diagnostics=False),
    "handrail_intent": _one(("handrail_left", "handrail_right"), ("intent",), diagnostics=False),
    "cascade": _one(("imu", "joint_states", "intent"), ("balance_voltage",), diagnostics=False),
    "steering": _one(("imu", "intent"), ("steering_voltage",), diagnostics=False),
    "mixer": _one(("balance_voltage", "steering_voltage"), ("device_motor_cmd",),
                  diagnostics=False),
}
TOPOLOGIES = {"graph": ROLES, "minimal": MINIMAL_ROLES}


def sample_msg(key: str):
    """A message of ``key`` as the real node builds it (the contract's converters, so the same
    fields, sizes and strings go over the wire), stamped 0: ``stamp`` sets the sample's stamp."""
    from diagnostic_msgs.msg import DiagnosticStatus

    from twip_msgs_py import convert as cv
    ok = DiagnosticStatus.OK
    q, w, a = (0.0, 0.01, 0.0, 0.99995), (0.0, 0.1, 0.0), (0.1, 0.0, 9.81)
    odom = cv.OdomSample(0, 0.1, 0.0, 0.0, 0.3, 0.0, 0.01, 0.0)
    build = {
        "clock": lambda: cv.clock_to_msg(0),
        "device_imu": lambda: cv.imu_to_msg(0, q, w, a, key="device_imu"),
        "device_encoders": lambda: cv.joints_to_msg("device_encoders", 0, position=(1024.0, 3072.0)),
        "device_handrail": lambda: cv.joints_to_msg("device_handrail", 0, effort=(512.0, 498.0)),
        "ground_truth": lambda: cv.odom_to_msg("ground_truth", odom),
        "imu": lambda: cv.imu_to_msg(0, q, w, a),
        "joint_states": lambda: cv.joints_to_msg("joint_states", 0, position=(1.0, 2.0),
                                                 velocity=(0.5, 0.5)),
        "handrail_left": lambda: cv.force_to_msg("handrail_left", 0, 7.5),
        "handrail_right": lambda: cv.force_to_msg("handrail_right", 0, 7.5),
        "intent": lambda: cv.intent_to_msg(cv.IntentSample(0, 0.1, 0.0)),
        "odom": lambda: cv.odom_to_msg("odom", odom),
        "balance_voltage": lambda: cv.voltage_to_msg("balance_voltage", 0, 1.5),
        "cascade_state": lambda: cv.cascade_state_to_msg(0, (0.01, 0.3, 0.0, 0.1, 0.3, 0.3)),
        "steering_voltage": lambda: cv.voltage_to_msg("steering_voltage", 0, -0.2),
        "device_motor_cmd": lambda: cv.motor_cmd_to_msg(0, 1.6, 1.4),
        # the supervisor's 22 key/values (SupervisorOutput.as_dict + the node's own)
        "safety_state": lambda: cv.diagnostics_to_msg(0, "safety_supervisor", ok, "walking: ok", {
            "state": "walking", "motors_enabled": True, "outer_loops_enabled": True,
            "speed_scale": 1.0, "stop_request": False, "stop_category": -1, "standstill": False,
            "reason": "ok", "refused": "", "transitions": "", "sample": 1234, "v_ff": 0.0,
            "yaw_rate_ff": 0.0, "hands_on": True, "imu_age_s": 0.004, "encoder_age_s": 0.004,
            "force_age_s": 0.004, "estop": False, "estop_topic": False, "estop_latch": False,
            "estop_hardware": False, "requests": ""}),
        "diagnostics": lambda: cv.diagnostics_to_msg(0, "node", ok, "ok", {
            f"input_{i}.received": 1000 for i in range(8)}),
    }
    return build[key]()


def stamp(key: str, msg, stamp_ns: int):
    s = msg.clock if key == "clock" else msg.header.stamp
    s.sec, s.nanosec = divmod(stamp_ns, 10**9)
    return msg


def stamp_ns_of(key: str, msg) -> int:
    s = msg.clock if key == "clock" else msg.header.stamp
    return s.sec * 10**9 + s.nanosec


def percentiles(lat_s) -> dict:
    import numpy as np
    a = np.asarray(lat_s[WARMUP:], dtype=float) * 1e3
    return {"p50": float(np.percentile(a, 50)), "p99": float(np.percentile(a, 99)),
            "max": float(a.max()), "n": int(a.size)}


def serve(role: str, mode: str, samples: int, topology: str = "graph",
          out: Callable[[str], None] = print) -> None:
    """Run one process of the skeleton until killed (plant_sim: until ``samples`` answered)."""
    import rclpy
    from rclpy.parameter import Parameter

    from twip_msgs_py.node_tools import make_executor, quiet_gc
    from twip_msgs_py.qos import qos_profile
    roles = TOPOLOGIES[topology]
    r = roles[role]
    rclpy.init()
    node = rclpy.create_node(role, parameter_overrides=[
        Parameter("use_sim_time", value=r.sim_time)])

    def endpoint(key):
        t = contract.topic(key)
        return t.msg_class(), t.name, qos_profile(t)

    pubs = {k: node.create_publisher(*endpoint(k)) for k in r.outputs}
    for key in r.events:
        node.create_publisher(*endpoint(key))
    diag = node.create_publisher(*endpoint("diagnostics"))
    msgs = {k: sample_msg(k) for k in r.outputs + ("diagnostics",)}  # built once, restamped
    pending: dict = {}  # stamp -> [keys seen, stages fired]
    sent: dict = {}  # plant_sim: stamp -> perf_counter when it left, until answered
    lat: list = []
    state = {"next": PERIOD_NS, "last": samples * PERIOD_NS, "lost": 0}

    def publish(keys, k_ns):
        for key in keys:
            pubs[key].publish(stamp(key, msgs[key], k_ns))

    def diagnostics(k_ns):
        if r.diagnostics and k_ns % 10**9 == 0:  # the nodes' 1 Hz /diagnostics
            diag.publish(stamp("diagnostics", msgs["diagnostics"], k_ns))

    def send_next() -> bool:
        k_ns = state["next"]
        if k_ns > state["last"]:
            return False
        state["next"] += PERIOD_NS
        publish(r.outputs[:1], k_ns)  # /clock
        sent[k_ns] = time.perf_counter()  # the sample leaves (plant_sim's t_sent)
        publish(r.outputs[1:], k_ns)
        diagnostics(k_ns)
        return True

    def on(key, msg):
        k = stamp_ns_of(key, msg)
        seen, fired = pending.setdefault(k, [set(), 0])
        seen.add(key)
        while fired < len(r.stages) and seen.issuperset(r.stages[fired][0]):
            if role != "plant_sim":
                publish(r.stages[fired][1], k)
            fired += 1
        if fired < len(r.stages):
            pending[k][1] = fired
            if len(pending) > 100:  # inputs of samples whose other inputs were lost
                del pending[min(pending)]
            return
        del pending[k]
        if role != "plant_sim":
            diagnostics(k)
        elif k in sent:
            lat.append(time.perf_counter() - sent.pop(k))
            if mode == "lockstep":
                send_next()

    def subscribe(key, callback):
        msg_type, name, qos = endpoint(key)
        node.create_subscription(msg_type, name, callback, qos)

    for key in r.awaited:
        subscribe(key, lambda m, key=key: on(key, m))
    for key in r.newest:
        subscribe(key, lambda m: None)
    ex = make_executor()
    ex.add_node(node)
    quiet_gc()  # as run_node does in every node
    if role != "plant_sim":
        from rclpy.executors import ExternalShutdownException
        try:
            while rclpy.ok():
                ex.spin_once(timeout_sec=0.25)
        except (KeyboardInterrupt, ExternalShutdownException):  # the launcher's SIGINT
            pass
        return
    # sample 0 only when every per-sample publisher has a subscriber and the command has a writer
    t_end = time.monotonic() + 60.0
    consumed = {k for other in roles.values() for k in other.awaited}
    while (not all(p.get_subscription_count() for k, p in pubs.items() if k in consumed)
           or not node.count_publishers(contract.topic("device_motor_cmd").name)):
        if time.monotonic() > t_end:
            raise TimeoutError("middleware floor: the skeleton graph did not match in 60 s")
        ex.spin_once(timeout_sec=0.1)
    t_settle = time.monotonic() + 1.0  # the reverse direction's matches complete too
    while time.monotonic() < t_settle:
        ex.spin_once(timeout_sec=0.1)
    # then samples until one makes the whole round trip, not counted: a match this process
    # cannot see (one node's reader of another's writer) may still be missing (the likeliest
    # cause of a clean-clone CI run losing 10 of 120 lockstep samples)
    def expired() -> bool:
        """Drop the sample in flight once it is unanswered past the deadline; whether it was."""
        if sent and time.perf_counter() - min(sent.values()) > LOCKSTEP_DEADLINE_S:
            sent.clear()
            return True
        return False

    unmatched = 0
    t_end = time.monotonic() + 60.0
    while not lat:
        if time.monotonic() > t_end:
            raise TimeoutError("middleware floor: no sample answered in 60 s")
        if not sent:
            send_next()
            state["last"] += PERIOD_NS  # the counted run keeps its length
        ex.spin_once(timeout_sec=LOCKSTEP_DEADLINE_S)
        unmatched += expired()
    lat.clear()
    t0 = time.perf_counter()
    if mode == "lockstep":
        send_next()
        while sent:
            ex.spin_once(timeout_sec=LOCKSTEP_DEADLINE_S)
            if expired():  # a lost best-effort sample: count it and go on, as plant_sim does
                state["lost"] += 1
                send_next()
    else:
        nxt = time.perf_counter()
        while True:
            if time.perf_counter() >= nxt:
                if not send_next():
                    break
                nxt += PERIOD_NS * 1e-9
            ex.spin_once(timeout_sec=max(0.0, nxt - time.perf_counter()))
        t_drain = time.monotonic() + 0.5
        while sent and time.monotonic() < t_drain:
            ex.spin_once(timeout_sec=0.05)
        state["lost"] = len(sent)
    wall = time.perf_counter() - t0
    out(RESULT_MARK + json.dumps({
        "mode": mode, "samples": len(lat), "unanswered": state["lost"],
        "unmatched_before_start": unmatched, "wall_s": wall,
        "rtf": len(lat) * PERIOD_NS * 1e-9 / wall, "latency_ms": percentiles(lat)}))


def run(mode: str, samples: int, topology: str = "graph",
        log: Optional[Callable[[str], None]] = None, timeout_s: float = 120.0,
        every: Optional[Callable[[], None]] = None) -> dict:
    """Start the nine skeleton processes like `twip launch` does (same environment), run
    ``samples`` samples in ``mode`` (lockstep | realtime), stop them; returns plant_sim's
    figures {mode, samples, wall_s, rtf, latency_ms: {p50, p99, max, n}, unanswered}.
    ``every()`` is called at each supervision poll (50 ms); an exception it raises stops the
    processes and ends the run with it."""
    from twip_bringup import launcher as L
    if mode not in MODES:
        raise ValueError(f"mode={mode!r}: lockstep or realtime")
    if topology not in TOPOLOGIES:
        raise ValueError(f"topology={topology!r}: one of {', '.join(TOPOLOGIES)}")
    if samples <= WARMUP:
        raise ValueError(f"samples={samples}: more than {WARMUP} (the warm-up left out)")
    found: dict = {}

    def on_line(line):
        if line.startswith("[plant_sim] " + RESULT_MARK):
            found.update(json.loads(line.split(RESULT_MARK, 1)[1]))
        elif log:
            log(line)

    specs = [L.NodeSpec(name, "twip_bringup", "", __name__) for name in TOPOLOGIES[topology]]
    argv = (lambda spec: [sys.executable, "-m", __name__, spec.name, mode, str(samples),
                          topology])
    with L.Graph(specs, argv, log=on_line) as g:
        try:
            code = g.wait_exit("plant_sim", timeout=timeout_s, every=every)
        except L.NodeDied as e:
            raise RuntimeError(f"middleware floor ({mode}): {e}; last lines: {e.tail}") from None
        g.drain_output("plant_sim")
    if code != 0 or not found:
        raise RuntimeError(f"middleware floor ({mode}): plant_sim exited {code} without a result; "
                           f"last lines: {list(g.tails.get('plant_sim', ()))}")
    return found


def floor(lockstep_samples: int = LOCKSTEP_SAMPLES, realtime_samples: int = REALTIME_SAMPLES,
          progress: Callable[[str], None] = lambda line: None) -> dict:
    """`twip bench`'s ``middleware_floor``: lockstep speed and realtime latency of the skeleton
    of this graph (top level) and of the minimal graph issue 5 allows (``minimal``)."""
    out: dict = {}
    for topology in ("graph", "minimal"):
        ls = run("lockstep", lockstep_samples, topology)
        rt = run("realtime", realtime_samples, topology)
        fig = {"lockstep_rtf": ls["rtf"], "lockstep_latency_ms": ls["latency_ms"],
               "latency_ms": rt["latency_ms"],
               "unanswered": {"lockstep": ls["unanswered"], "realtime": rt["unanswered"]},
               "processes": len(TOPOLOGIES[topology])}
        progress(f"floor ({topology}): lockstep {fig['lockstep_rtf']:.1f}x, realtime p99 "
                 f"{fig['latency_ms']['p99']:.2f} ms")
        if topology == "graph":
            out.update(fig)
        else:
            out[topology] = fig
    return out


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if (len(argv) != 4 or argv[3] not in TOPOLOGIES or argv[0] not in TOPOLOGIES[argv[3]]
            or argv[1] not in MODES or not argv[2].isdigit()
            or int(argv[2]) <= WARMUP):
        print(f"usage: python -m {__name__} ROLE lockstep|realtime SAMPLES graph|minimal; "
              f"ROLE one of {', '.join(ROLES)}, SAMPLES > {WARMUP}; got {' '.join(argv)!r}",
              file=sys.stderr)
        return 2
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    serve(argv[0], argv[1], int(argv[2]), argv[3], out=lambda s: print(s, flush=True))
    # no state worth a DDS teardown (which can hang, see node_tools.TEARDOWN_ALARM_S)
    os._exit(0)


if __name__ == "__main__":
    sys.exit(main())
