"""safety_supervisor node: the safety stage (grip -> supervisor -> walk limits) once per sample.

Thin shell over twip_control.safety.SafetyStage (docs/safety.md). Inputs of sample k are paired
by stamp (/imu/data, /joint_states, both /handrail/*/wrench and /handrail/intent): the stage steps for t_k as soon as all of them are in, so lockstep runs are
deterministic (/odom's speed, not paired, the newest fresh one, feeds the standstill flag).
When an input is missing (a dead sensor, a stale or rejected message), the sample is decided
anyway ``late_periods`` control periods after its stamp (by the stamps of later inputs, or by the
clock when no input arrives at all), with the newest value of each input: their ages then grow
and the stale-input rules act. Ages count against the sample decided, not this node's clock, so
a supervisor lagging the graph never takes its own lag for stale sensors.

Out: /safety/state (DiagnosticArray stamped t_k: the decision, the limited walk command, the
input ages; ``state_from_msg`` reads it back) and /diagnostics. E-stop: /safety/estop
(std_msgs/Bool, a level) or the ~/estop service (a latch, cleared by ~/release_estop); either
one asserts it (a controlled stop, balancing). /safety/hardware_estop (latched Bool from
mcu_bridge): the motor controller's e-stop input cut the motors; a protective stop with the motors
off, so the loops hold instead of winding up. ``estop`` on /safety/state and /diagnostics: any of
them; ``estop_hardware``: the hardware one. Requests: ~/arm, ~/disarm, ~/reset (std_srvs/Trigger):
queued for the next sample; the outcome (transition or refusal with its reason) is in
/safety/state.
"""
from __future__ import annotations

import math
import sys
import time

from diagnostic_msgs.msg import DiagnosticStatus
from std_srvs.srv import Trigger

from twip_control.safety import STOP_POWER_OFF, SafetyStage, State
from twip_msgs_py import contract
from twip_msgs_py import convert as cv
from twip_msgs_py.join import StampJoin
from twip_msgs_py.node_tools import (ConfigError, ParamSpec, ShellNode, build_core, declare_tree,
                                     run_node)

# after a stall of its own, late decisions wait this many control periods of wall time
RESUME_HOLD_PERIODS = 2
NAME = contract.SUPERVISOR_NODE
NS = 1e-9
SENSORS = ("imu", "joint_states", "handrail_left", "handrail_right")


def safety_config() -> dict:
    """The ros__parameters of safety_supervisor in config/safety.yaml."""
    from twip_control.cores.config import read_param_file
    from twip_msgs_py.paths import config_dir
    path = config_dir() / "safety.yaml"
    try:
        return read_param_file(path)[NAME]
    except (OSError, KeyError) as e:
        raise ConfigError(f"{NAME}: {path}: no section {NAME!r} ({e})") from None


# what the consumers of /safety/state read (mixer: the gate; cascade, steering: the stop ramp)
DECISION_BOOLS = ("motors_enabled", "stop_request", "estop")
DECISION_NUMBERS = ("v_ff", "yaw_rate_ff", "imu_age_s", "encoder_age_s", "force_age_s")


def state_from_msg(msg, now_ns=None, max_age=math.inf, max_future=None) -> dict:
    """/safety/state -> {"stamp_ns", "state", "motors_enabled", ...} (values typed back).

    The decision gates the motors, so it is checked like any input: a known ``state``, the
    flags True/False (not 1 or "yes"), the walk command finite, the ages numbers (inf: never
    received), and with ``now_ns`` the stamp at most ``max_future`` s ahead (a decision stamped
    far ahead would otherwise stay the newest one for good; any age by default: a late
    decision still counts). Raises ContractError naming the
    key and the value."""
    d = cv.diagnostics_from_msg(msg)
    name = contract.topic("safety_state").name
    if NAME not in d:
        raise cv.ContractError(f"{name}: no status named {NAME!r}: {sorted(d)}")
    out = {"stamp_ns": cv.stamp_to_ns(msg.header.stamp)}
    if max_future is not None:
        cv.check_stamp("safety_state", out["stamp_ns"], now_ns, max_age, max_future)
    raw = d[NAME]
    if "stamp_ns" in raw:  # the header's stamp, checked above: a value must not replace it
        raise cv.ContractError(f"{name}: stamp_ns={raw['stamp_ns']!r}: a reserved key (the "
                               "decision's time is its header stamp)")
    for k, v in raw.items():
        if v in ("True", "False"):
            out[k] = v == "True"
        else:
            try:
                out[k] = float(v) if any(c in v for c in ".ei") else int(v)
            except ValueError:
                out[k] = v
    if out.get("state") not in _STATES:
        raise cv.ContractError(f"{name}: state={raw.get('state')!r}: not one of "
                               f"{sorted(_STATES)}")
    for k in DECISION_BOOLS:
        if not isinstance(out.get(k), bool):
            raise cv.ContractError(f"{name}: {k}={raw.get(k)!r}: expected True or False")
    for k in DECISION_NUMBERS:
        v = out.get(k)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or math.isnan(v):
            raise cv.ContractError(f"{name}: {k}={raw.get(k)!r}: expected a number")
    for k in ("v_ff", "yaw_rate_ff"):
        if not math.isfinite(out[k]):
            raise cv.ContractError(f"{name}: {k}={raw[k]!r}: expected a finite number")
    return out


_STATES = frozenset(s.value for s in State)


def _level(out) -> int:
    if out.state is State.FALLEN or out.stop_category == STOP_POWER_OFF:
        return DiagnosticStatus.ERROR
    if out.state is State.PROTECTIVE_STOP:
        return DiagnosticStatus.WARN
    return DiagnosticStatus.OK


class SafetySupervisorNode(ShellNode):
    def __init__(self):
        cfg = safety_config()
        unknown = sorted(set(cfg) - {"safety", "pair_intent", "late_periods", "input_timeout_s"})
        if unknown:
            raise ConfigError(f"{NAME}: config/safety.yaml key {unknown[0]!r}: unknown")
        super().__init__(NAME, [
            ParamSpec("pair_intent", bool(cfg.get("pair_intent", True)), "pair "
                      "/handrail/intent with the sensors of each sample (must be true: false fed the walk "
                      "limiter 0, and a stop stepped the command to 0)"),
            ParamSpec("late_periods", int(cfg.get("late_periods", 1)), "a sample with missing "
                      "inputs is decided this many control periods after its stamp", lo=1,
                      hi=100),
            ParamSpec("input_timeout_s", float(cfg.get("input_timeout_s", 0.06)), "wall s: a "
                      "sample whose inputs are not all in by then is decided with the newest "
                      "of each (a lost input must not stall the mixer, which pairs the "
                      "decision)", lo=1e-3, hi=60.0),
        ])
        if "safety" not in cfg:
            raise ConfigError(f"{NAME}: config/safety.yaml: missing key 'safety'")
        safety = declare_tree(self, cfg["safety"], "safety.", "safety")
        self.stage = build_core(NAME, SafetyStage.from_params, safety, self.dt)
        from twip_control.cores.config import load_control_config
        from twip_control.safety.stage import check_walk_limits_cover_intent
        build_core(NAME, check_walk_limits_cover_intent, self.stage.limiter.p,
                   load_control_config()["handrail_intent"]["intent"])
        if not self.p["pair_intent"]:  # the stop ramp would start from 0: a step, not a ramp
            raise ConfigError(f"{NAME}: pair_intent=false: without /handrail/intent the "
                              "supervisor's walk limiter is fed 0, and a protective stop then "
                              "steps the walk command to 0 in one sample; it must be true")
        self.keys = SENSORS + ("intent",)
        # an input that stopped is not waited for again in every sample (skip_absent): the
        # mixer pairs this decision, so a wait here delays every motor command
        self.join = StampJoin(self.keys, skip_absent=True, may_skip=self._may_skip)
        self.latest: dict = {}  # key -> (stamp_ns, value)
        self.last_stepped = -1
        self.estop_topic = False
        self.estop_pressed = False  # asserted on the topic since the last sample
        self.estop_latch = False
        self.estop_hardware = False  # the MCU's e-stop input (/safety/hardware_estop, a level)
        self.estop_hardware_pressed = False  # asserted since the last sample
        self.requests = {"arm": False, "disarm": False, "reset": False}
        self.pub_state = self.publisher("safety_state")
        self._last_input_wall = -math.inf
        # Ages are judged against the sample being decided (the core's t - stamp), not against
        # this node's clock: off the lockstep path the supervisor may lag the graph, and its own
        # lag must not look like stale sensors. A stamp ahead of the clock is still refused
        # (it would skip samples). Every message is validated (frame, layout, finite, range).
        fut = self._not_ahead
        self.subscribe("imu", lambda m: fut("imu", cv.imu_from_msg(m)), lambda s: self._input(
            "imu", s.stamp_ns, (cv.quat_to_pitch_yaw(s.orientation)[0], s.angular_velocity[1])),
            check_age=False)
        # the cascade's check (velocity required, physical bounds): a sample the cascade refuses
        # (and runs without wheels) must not count as fresh encoders here
        self.subscribe("joint_states", lambda m: fut("joint_states", cv.joints_from_msg(
            m, "joint_states", require=("position", "velocity"), limits=cv.WHEEL_JOINT_LIMITS)),
            lambda s: self._input("joint_states", s.stamp_ns, s.velocity), check_age=False)
        for side in ("left", "right"):
            key = f"handrail_{side}"
            self.subscribe(key, lambda m, key=key: fut(key, cv.force_from_msg(m, key)),
                           lambda s, key=key: self._input(key, s[0], s[1]), check_age=False)
        self.subscribe("intent", lambda m: fut("intent", cv.intent_from_msg(m)),
                       lambda s: self._input("intent", s.stamp_ns, (s.v_ff, s.yaw_rate_ff)),
                       check_age=False)
        self.subscribe("estop", lambda m: bool(m.data), self._on_estop, check_age=False,
                       required=False)
        # a reader history of 10: each change counts, also a pulse that came while this node
        # was busy (the contract's latched depth 1 would keep only its release)
        self.subscribe("hardware_estop", lambda m: bool(m.data), self._on_hardware_estop,
                       check_age=False, required=False, depth=10)
        # forward speed for the standstill flag (optional: not paired, the newest fresh one)
        self.subscribe("odom", lambda m: fut("odom", cv.odom_from_msg(m, "odom")),
                       lambda o: self._newest("odom", o.stamp_ns, o.v), required=False,
                       check_age=False)
        self._srvs = [self.create_service(Trigger, f"~/{contract.SUPERVISOR_SERVICES[n]}", cb)
                      for n, cb in (("arm", lambda q, r: self._request("arm", r)),
                                    ("disarm", lambda q, r: self._request("disarm", r)),
                                    ("reset", lambda q, r: self._request("reset", r)),
                                    ("estop", self._srv_estop),
                                    ("release_estop", self._srv_release))]
        # late samples are decided by the stamps of later inputs; when no input arrives at all
        # (for late_periods control periods of wall time), by the clock: /clock messages under
        # sim time (no ROS timer on a jumping clock), a timer on the system clock otherwise
        if self.get_parameter("use_sim_time").value:
            self.subscribe("clock", lambda m: cv.clock_from_msg(m), self._on_clock,
                           check_age=False, required=False)
        else:
            self.create_timer(self.dt, lambda: self._on_clock(self.now_ns()))
        self.count("steps.paired", 0)
        self.count("steps.late", 0)
        self.count("steps.timeout", 0)
        self.count("steps.without_absent", 0)
        self.timeout_timer(self.p["input_timeout_s"], self._on_wall_tick)

    def _on_wall_tick(self) -> None:
        """Decide the oldest sample whose inputs did not all come in input_timeout_s."""
        stamp = self.join.overdue(time.monotonic(), self.p["input_timeout_s"],
                                  since=self.resumed_at)
        if stamp is not None:
            self._step_forced("steps.timeout", stamp)

    def _may_skip(self, key: str, stamp_ns: int) -> bool:
        """Whether sample ``stamp_ns`` may be decided without its absent input ``key`` now:
        yes unless this is the decision that finds it stale (its age just past the limit).
        That one waits for it up to input_timeout_s, as before skip_absent: a gap of exactly
        the limit (3 lost encoder frames) whose next message comes a little after the other
        inputs was otherwise taken for stale encoders, a protective stop, in some runs of the
        emulated serial-garbage test. Later samples do not wait: the stop is decided."""
        sp = self.stage.supervisor.p
        limit = {"imu": sp.imu_max_age, "joint_states": sp.encoder_max_age}.get(
            key, sp.force_max_age)
        newest = self.latest.get(key)
        if newest is None:
            return True
        age = (stamp_ns - newest[0]) * NS
        return not (limit + 1e-9 < age <= limit + self.dt + 1e-9)

    # ------------------------------------------------------------------ inputs
    def _newest(self, key: str, stamp_ns: int, value) -> None:
        old = self.latest.get(key)
        if old is None or stamp_ns > old[0]:
            self.latest[key] = (stamp_ns, value)

    def _not_ahead(self, key: str, sample):
        """Refuse a stamp further ahead of the node's clock than max_future (names the topic)."""
        stamp = sample[0] if isinstance(sample, tuple) else sample.stamp_ns
        cv.check_stamp(key, stamp, self.now_ns(), math.inf, self.p["max_future"])
        return sample

    def _on_clock(self, now: int) -> None:
        if time.monotonic() - self._last_input_wall > self.p["late_periods"] * self.dt:
            self._decide_late(now)

    def _input(self, key: str, stamp_ns: int, value) -> None:
        self.mark_started()
        self._last_input_wall = time.monotonic()
        self._newest(key, stamp_ns, value)
        if key not in self.keys:
            return
        if stamp_ns <= self.last_stepped:  # its sample was decided without it: it is back
            self.join.saw(key)
            return
        self._decide_late(stamp_ns)  # an input of sample k: time has reached t_k
        got = self.join.add(key, stamp_ns, value, now=time.monotonic())
        if got is not None:
            # complete, or complete but for inputs that stopped (decided by their ages)
            self.count("steps.paired" if None not in got.values() else "steps.without_absent")
            self._step(stamp_ns)

    def _decide_late(self, now: int) -> None:
        """Decide the newest sample at least ``late_periods`` old that was not decided yet.

        Not within RESUME_HOLD_PERIODS control periods (wall time) after a stall of this node
        (``note_running``): the inputs of those samples are still queued, and the stages
        upstream that stalled with it are catching up; deciding them now would take the queue
        for missing inputs (stale IMU: motors off). Complete samples are decided as usual."""
        if self.just_resumed(RESUME_HOLD_PERIODS * self.dt):
            return
        due = (now // self.period_ns - self.p["late_periods"]) * self.period_ns
        if due > self.last_stepped and due >= 0:
            self._step_forced("steps.late", due)

    def _step_forced(self, counter: str, stamp_ns: int) -> None:
        """Decide ``stamp_ns`` with what it has (counted in ``counter``; what it lacked is
        absent, not waited for again), then the waiting samples that are complete but for an
        input now known absent (``steps.without_absent``)."""
        for stamp, _ in self.join.force(stamp_ns):
            self.count(counter if stamp == stamp_ns else "steps.without_absent")
            self._step(stamp)

    def _on_estop(self, asserted: bool) -> None:
        if asserted != self.estop_topic:
            self.get_logger().warning(f"e-stop topic: {'asserted' if asserted else 'released'}")
        self.estop_topic = asserted
        # a press shorter than a sample (or during a gap of inputs) still reaches the next one
        self.estop_pressed = self.estop_pressed or asserted

    def _on_hardware_estop(self, asserted: bool) -> None:
        if asserted != self.estop_hardware:
            self.get_logger().warning("hardware e-stop (the motor controller's input): " +
                                      ("asserted: motors cut" if asserted else "released"))
        self.estop_hardware = asserted
        # a pulse shorter than a sample (contact bounce, a loose connector) has cut the motors
        # too: it reaches the next sample, which stops and needs the reset
        self.estop_hardware_pressed = self.estop_hardware_pressed or asserted

    # ------------------------------------------------------------------ services
    def _decided(self) -> str:
        """Where a request stands: it acts in the first sample decided after the one named
        (``twip safety`` waits for that decision)."""
        return (f"after sample {self.last_stepped // self.period_ns}, state now "
                f"{self.stage.supervisor.state.value}")

    def _request(self, what: str, resp):
        self.requests[what] = True
        resp.success = True
        resp.message = (f"{what} request queued for the next sample ({self._decided()}); "
                        "outcome on /safety/state")
        return resp

    def _srv_estop(self, req, resp):
        self.estop_latch = True
        self.get_logger().warning("e-stop service: asserted (latched until ~/release_estop)")
        resp.success = True
        resp.message = (f"e-stop asserted (latched; ~/release_estop clears it; "
                        f"{self._decided()})")
        return resp

    def _srv_release(self, req, resp):
        self.estop_latch = False
        resp.success = True
        resp.message = ("e-stop latch released" + (
            "; /safety/estop still asserts it" if self.estop_topic else "") +
            f"; a reset is needed to leave the stop ({self._decided()})")
        return resp

    # ------------------------------------------------------------------ one sample
    def _stamp_s(self, key):
        v = self.latest.get(key)
        return None if v is None else v[0] * NS

    def _step(self, stamp_ns: int) -> None:
        self.last_stepped = stamp_ns
        t = stamp_ns * NS
        imu = self.latest.get("imu")
        f_l = self.latest.get("handrail_left")
        f_r = self.latest.get("handrail_right")
        force_stamp = (None if f_l is None or f_r is None else min(f_l[0], f_r[0]) * NS)
        v_ff, w_ff = 0.0, 0.0
        intent = self.latest.get("intent")
        sp = self.stage.supervisor.p
        if intent is not None and t - intent[0] * NS <= sp.force_max_age:
            v_ff, w_ff = intent[1]
        odom = self.latest.get("odom")
        speed = (odom[1] if odom is not None and t - odom[0] * NS <= sp.encoder_max_age
                 else None)
        estop, hw_estop = self._estops()
        self.estop_pressed = self.estop_hardware_pressed = False
        req, self.requests = self.requests, {"arm": False, "disarm": False, "reset": False}
        d = self.stage.step(
            t, None if imu is None else imu[1][0], self._stamp_s("imu"),
            self._stamp_s("joint_states"), force_stamp, 0.0 if f_l is None else f_l[1],
            0.0 if f_r is None else f_r[1], v_ff, w_ff, estop=estop,
            hardware_estop=hw_estop,
            arm_request=req["arm"], reset_request=req["reset"], disarm_request=req["disarm"],
            speed=speed)
        out = d.out
        for tr in out.transitions:
            self.get_logger().warning(f"t={tr.t:.3f} s: {tr.from_state.value} -> "
                                      f"{tr.to_state.value}: {tr.reason}")
        if out.refused:
            self.get_logger().warning(f"t={t:.3f} s: {out.refused}")
            self.last_error = out.refused
        values = dict(out.as_dict())
        values.update({"sample": stamp_ns // self.period_ns, "v_ff": d.v_ff,
                       "yaw_rate_ff": d.yaw_rate_ff, "hands_on": d.hands_on,
                       "imu_age_s": d.ages[0], "encoder_age_s": d.ages[1],
                       "force_age_s": d.ages[2], "estop": estop or hw_estop,
                       "estop_topic": self.estop_topic, "estop_latch": self.estop_latch,
                       "estop_hardware": hw_estop,
                       # the service requests this decision took (twip safety's outcome)
                       "requests": ",".join(k for k, v in req.items() if v)})
        self.state_values = values
        self.pub_state.publish(cv.diagnostics_to_msg(
            stamp_ns, NAME, _level(out), f"{out.state.value}: {out.reason}"[:200], values))
        self.tick_diagnostics(stamp_ns)

    def diagnostics_values(self) -> dict:
        s = self.stage.supervisor
        return {"state": s.state.value, "reason": s.reason,
                "transitions_total": s.transitions_total, "join.fired": self.join.fired,
                "join.dropped": self.join.dropped, "join.late": self.join.late,
                "estop": int(any(self._estops())), "estop_hardware": int(self._estops()[1])}

    def _estops(self) -> tuple:
        """(software, hardware) e-stop asserted now, a pulse since the last sample included."""
        return (self.estop_topic or self.estop_pressed or self.estop_latch,
                self.estop_hardware or self.estop_hardware_pressed)


def main(args=None) -> int:
    return run_node(SafetySupervisorNode, args)


if __name__ == "__main__":
    sys.exit(main())
