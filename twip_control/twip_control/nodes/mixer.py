"""mixer node: /balance/voltage + /steering/voltage (+ /safety/state) -> /device/motor_cmd.

Thin shell over twip_control.cores.mixer.Mixer (Eq. 23-26, pitch-priority saturation), gated by
the safety supervisor and guarded by a command watchdog (docs/safety.md):

- Sample k fires when V_psi, V_phi *and* the supervisor's decision of stamp k are in (paired by
  stamp: deterministic in lockstep; the supervisor reads the drivers' outputs in parallel with
  intent/cascade, so it adds no hop to the critical path). Motors disabled -> 0 V. A disabled
  decision that comes late because a sensor input of its sample never came (an input age > 0,
  e.g. a dead IMU: the controllers cannot compute that sample) gives 0 V at once for the sample
  of the clock, the one plant_sim waits for; any other waits for V_psi, V_phi of its stamp,
  keeping the lockstep pace.
- ``auto_arm`` (simulated scenarios: the offline simulator starts balancing): the mixer asks the
  supervisor to arm before it reports ready (so sample 0 is decided armed), and passes the
  command while the supervisor is idle/armed before it first engages; from then on only
  ``motors_enabled`` lets voltage through. Without auto_arm (the robot) idle/armed is 0 V.
- ``CommandWatchdog`` (``watchdog_timeout_s``, 0.1 s of sample time): a sample whose inputs are
  still incomplete ``input_timeout_s`` of wall time after its first one (a dead controller)
  is answered with the last complete command while it is at most 0.1 s old, else 0 V.
- ``use_supervisor: false``: no /safety/state, the mixer works as before (plus the watchdog).

Parameter defaults: config/safety.yaml, section ``mixer``.
"""
from __future__ import annotations

import sys
import time

from twip_control.cores.mixer import Mixer as MixerCore
from twip_control.nodes._common import control_section, join_values
from twip_control.safety.watchdog import CommandWatchdog
from twip_msgs_py import contract
from twip_msgs_py import convert as cv
from twip_msgs_py.join import StampJoin
from twip_msgs_py.node_tools import (ConfigError, ParamSpec, ShellNode, Stage, build_core,
                                     declare_tree, run_node)

NS = 1e-9
PRE_ENGAGE = ("idle", "armed")


def voltage_enabled(decision: dict, auto_arm: bool, closed_at) -> bool:
    """Whether the supervisor's decision (a /safety/state dict) lets voltage through: motors on,
    or -- auto_arm only (simulation) -- in idle/armed without an e-stop while the start-up window
    is open (``closed_at``: the stamp that closed it, None while open; ``closes_window``), so the
    loops drive the robot from sample 0 as in the offline simulator."""
    if decision["motors_enabled"]:
        return True
    return (auto_arm and decision["state"] in PRE_ENGAGE and not decision.get("estop", False)
            and (closed_at is None or decision["stamp_ns"] < closed_at))


def arm_refusal(decision: dict) -> str:
    """``transient`` when the decision refused an arm request for an input not in yet (no fresh
    IMU or encoder sample: the mixer asks again), ``final`` for any other arm refusal (lying
    past the fall angle, a latch), else ""."""
    refused = str(decision.get("refused", "") or "")
    if not refused.startswith("arm refused"):
        return ""
    return "transient" if "no fresh" in refused else "final"


def closes_window(decision: dict, armed_seen: bool) -> bool:
    """The start-up window of auto_arm ends for good at the first engagement (motors on), at
    an e-stop, at any state but idle/armed (a fall while armed: fallen), at idle after armed
    (an e-stop or a disarm) and at an arm request refused for the robot's state (``final``):
    from then on only the supervisor's ``motors_enabled`` counts, and after a reset the robot
    must be armed by hand. Idle has no fall or stale-IMU rule, so the loops must not drive the
    robot from there for the whole run; a refusal for an input not in yet is asked again
    (Mixer.MAX_ARM_RETRIES, then the window closes too)."""
    return (decision["motors_enabled"] or decision.get("estop", False)
            or decision["state"] not in PRE_ENGAGE
            or (decision["state"] == "idle" and armed_seen)
            or arm_refusal(decision) == "final")


SUPERVISOR = contract.SUPERVISOR_NODE


def mixer_safety_config() -> dict:
    """The ``mixer`` section of config/safety.yaml ({} if absent)."""
    from twip_control.cores.config import read_param_file
    from twip_msgs_py.paths import config_dir
    path = config_dir() / "safety.yaml"
    try:
        cfg = read_param_file(path).get("mixer", {})
    except (OSError, ValueError) as e:
        raise ConfigError(f"mixer: {path}: {e}") from None
    unknown = sorted(set(cfg) - {"use_supervisor", "auto_arm", "watchdog_timeout_s",
                                 "input_timeout_s"})
    if unknown:
        raise ConfigError(f"mixer: config/safety.yaml key mixer.{unknown[0]!r}: unknown")
    return cfg


def _input_missing(d: dict) -> bool:
    """The decision's sample lacked a sensor input (its age is not 0: decided with an older one)."""
    for k in ("imu_age_s", "encoder_age_s", "force_age_s"):
        v = d.get(k)
        if not isinstance(v, (int, float)) or not 0.0 <= v < 1e-9:
            return True
    return False


class Mixer(ShellNode):
    def __init__(self):
        cfg = mixer_safety_config()
        super().__init__("mixer", [
            ParamSpec("use_supervisor", bool(cfg.get("use_supervisor", True)),
                      "gate the motors with /safety/state of the same stamp"),
            ParamSpec("auto_arm", bool(cfg.get("auto_arm", False)),
                      "arm the supervisor at start and drive until it first engages "
                      "(simulated scenarios)"),
            ParamSpec("watchdog_timeout_s", float(cfg.get("watchdog_timeout_s", 0.1)),
                      "command watchdog: a command older than this (sample time, s) is 0 V",
                      lo=1e-3, hi=0.5),
            ParamSpec("input_timeout_s", float(cfg.get("input_timeout_s", 0.5)),
                      "wall s an incomplete sample waits before the watchdog answers it",
                      lo=1e-3, hi=60.0),
        ])
        params = declare_tree(self, control_section("mixer"), "", "mixer")
        self.core = build_core(self.get_name(), MixerCore.from_params, params)
        self.wd = build_core(self.get_name(), CommandWatchdog, self.p["watchdog_timeout_s"], 2,
                             "mixer.watchdog_timeout_s")
        self.use_sup = bool(self.p["use_supervisor"])
        self.auto_arm = self.use_sup and bool(self.p["auto_arm"])
        if self.auto_arm and not self.get_parameter("use_sim_time").value:
            raise ConfigError("mixer: auto_arm=true (voltage before the supervisor engages) is "
                              "for simulation only and needs use_sim_time:=true")
        self.pub = self.publisher("device_motor_cmd")
        self.join = StampJoin(("v_psi", "v_phi") + (("safety",) if self.use_sup else ()))
        self.stage = Stage(self)
        self.last_pub = -1  # stamp of the last command published
        self.first_in: dict = {}  # stamp -> wall time of its first input (watchdog timeout)
        self.engaged_at = None  # stamp of the first motors-on decision (/diagnostics)
        self.window_closed_at = None  # the stamp that closed auto_arm's start-up window
        self._armed_seen = False
        self.last_decision = None
        for k in ("gated", "disabled_early", "watchdog_outputs", "watchdog_zero"):
            self.count(k, 0)
        self.subscribe("balance_voltage",
                       lambda m, **kw: cv.voltage_from_msg(m, "balance_voltage", **kw),
                       lambda s: self._in("v_psi", *s))
        self.subscribe("steering_voltage",
                       lambda m, **kw: cv.voltage_from_msg(m, "steering_voltage", **kw),
                       lambda s: self._in("v_phi", *s))
        self._arm_state = "off"
        if self.use_sup:
            from twip_control.nodes.supervisor import state_from_msg
            self.subscribe("safety_state", state_from_msg, self._on_safety, check_age="future")
            if self.auto_arm:
                from std_srvs.srv import Trigger
                self._trigger = Trigger
                self._arm_cli = self.create_client(Trigger, contract.supervisor_service("arm"))
                self._arm_state = "waiting"
        from rclpy.clock import Clock, ClockType
        self.guarded_timer(0.01, self._on_wall_tick, Clock(clock_type=ClockType.STEADY_TIME))

    # ------------------------------------------------------------------ readiness / arming
    def ready(self) -> bool:
        """Ready only once the auto-arm request is queued: sample 0 is then decided armed."""
        return super().ready() and self._arm_state in ("off", "answered")

    ARM_RETRY_S = 1.0  # wall s without an answer before the arm request is sent again

    def _arm(self):
        if self._arm_state == "calling" and time.monotonic() - self._arm_sent > self.ARM_RETRY_S:
            # a service is "ready" once the request reaches it; the response can still be lost
            # while discovery matches the reply path (seen on a loaded machine): ask again
            # (arming twice is harmless: the supervisor queues one request per sample)
            self.count("auto_arm.retries")
            self._arm_state = "waiting"
        if self._arm_state != "waiting" or not self._arm_cli.service_is_ready():
            return
        self._arm_state = "calling"
        self._arm_sent = time.monotonic()
        fut = self._arm_cli.call_async(self._trigger.Request())

        def done(f):
            if self._arm_state == "answered":
                return
            r = f.result()
            self._arm_state = "answered"
            self.get_logger().info(f"auto_arm: {r.message if r else 'no answer'}")
        fut.add_done_callback(done)

    # ------------------------------------------------------------------ gating
    def _enabled(self, d: dict) -> bool:
        return voltage_enabled(d, self.auto_arm, self.window_closed_at)

    MAX_ARM_RETRIES = 20  # arm requests refused for an input not in yet, then the window closes

    def _on_safety(self, d: dict):
        stamp = d["stamp_ns"]
        if d["motors_enabled"] and self.engaged_at is None:
            self.engaged_at = stamp
        if self.window_closed_at is None and closes_window(d, self._armed_seen):
            self.window_closed_at = stamp
        if self.auto_arm and self.window_closed_at is None and arm_refusal(d) == "transient":
            self.count("auto_arm.refused")
            if self.counts["auto_arm.refused"] > self.MAX_ARM_RETRIES:
                self.window_closed_at = stamp  # a sensor dead from the start: 0 V in idle
                self.get_logger().warning(f"auto_arm: refused {self.MAX_ARM_RETRIES + 1} "
                                          f"times ({d['refused']}): not armed, 0 V")
            elif self._arm_state == "answered":
                self._arm_state = "waiting"  # ask again (the wall tick sends it)
        self._armed_seen = self._armed_seen or d["state"] == "armed"
        self.last_decision = d
        clock = self._clock_sample()
        if (not self._enabled(d) and stamp < clock and clock > self.last_pub
                and _input_missing(d)):
            # decided late because an input of its sample never came (e.g. a dead IMU): the
            # controllers could not compute that sample, plant_sim waits for the clock's: 0 V
            # for it now. Any other decision waits for V_psi, V_phi of its stamp (0 V then), so
            # the graph keeps its lockstep pace
            self.count("disabled_early")
            self._publish(clock, 0.0, 0.0)
        self._in("safety", stamp, d)

    def _clock_sample(self) -> int:
        return (self.now_ns() // self.period_ns) * self.period_ns

    # ------------------------------------------------------------------ one sample
    def _in(self, key, stamp, value):
        self.mark_started()
        self.stage.input(stamp)
        self.first_in.setdefault(stamp, time.monotonic())
        got = self.join.add(key, stamp, value)
        if got is None:
            return
        t = stamp * NS
        self.wd.feed(t, (got["v_psi"], got["v_phi"]), stamp=t)
        if self.use_sup and not self._enabled(got["safety"]):
            self.count("gated")
            self._publish(stamp, 0.0, 0.0)
            return
        v_psi, v_phi = self.wd.output(t)
        mo = self.core.step(v_psi, v_phi)
        self._publish(stamp, mo.v_left, mo.v_right)

    def _publish(self, stamp, vl, vr):
        for s in [s for s in self.first_in if s <= stamp]:
            del self.first_in[s]
        if stamp <= self.last_pub:
            return
        self.last_pub = stamp
        self.pub.publish(cv.motor_cmd_to_msg(stamp, vl, vr))
        self.stage.done(stamp)
        self.tick_diagnostics(stamp)

    def _on_wall_tick(self):
        self.note_running()
        if self._arm_state in ("waiting", "calling"):
            self._arm()
        if not self.first_in:
            return
        stamp = min(self.first_in)
        if time.monotonic() - max(self.first_in[stamp], self.resumed_at) < \
                self.p["input_timeout_s"]:
            return
        # an incomplete sample (a controller died or is stuck): the watchdog answers it
        t = stamp * NS
        self.count("watchdog_outputs")
        d = self.last_decision
        v_psi, v_phi = self.wd.output(t)
        if (self.use_sup and (d is None or not self._enabled(d))) or not self.wd.fresh(t):
            self.count("watchdog_zero")
            self._publish(stamp, 0.0, 0.0)
        else:
            mo = self.core.step(v_psi, v_phi)
            self._publish(stamp, mo.v_left, mo.v_right)
        self.join.discard_before(stamp + 1)

    def diagnostics_values(self):
        out = join_values("join", self.join)
        out.update({f"watchdog.{k}": v for k, v in self.wd.counters.as_dict().items()})
        out["supervisor_engaged"] = int(self.engaged_at is not None)
        return out


def main(args=None) -> int:
    return run_node(Mixer, args)


if __name__ == "__main__":
    sys.exit(main())
