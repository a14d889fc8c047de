"""plant_sim node: the simulated robot at the drivers' device boundary; it owns time (/clock).

Thin shell over twip_sim.plant.PlantSimCore and a scenario of twip_sim.scenarios, doing per sample
k exactly what the offline simulator does (docs/architecture.md): scenario inputs (or, in
``interactive``, the user's hands from /sim/hands/*) -> /clock t_k, a scripted goal (published and
acknowledged before the sample it belongs to) -> device readings stamped t_k -> wait for the motor
command stamped t_k -> apply it at t_k + actuation_delay and integrate to t_k+1.

Modes:
- ``lockstep``: the next sample goes out as soon as the command of the current one arrives (or
  after ``step_deadline`` s of wall time, counted as a missed deadline): deterministic and as
  fast as the graph computes.
- ``realtime``: one sample per control period of wall time (scaled by ``realtime_factor``); a
  command that has not arrived by the next tick, or more than one period after its sample's
  instant (the tick that stepped the plant to it), is a missed deadline (the previous one is
  held). A command acts when it arrived (``realtime_delay`` arrival: the wall time from its
  sample's instant, in sim time, as on the robot) or at ``actuation_delay`` (fixed); the record
  keeps it per sample (``applied_delay_s``).

A sample without its own command re-applies the last fresh one only while it is younger than
``command_timeout_s`` (sim time), then 0 V: the MCU firmware's 100 ms watchdog
(docs/protocol.md), so a dead mixer never leaves the last voltage on. ``faults`` (a program of
twip_sim.faults) drops, delays or alters the device readings (the fault-injection tests); its
``estop`` kind asserts the MCU's hardware e-stop input: 0 V reaches the motors whatever is
commanded, and the input is published on /safety/hardware_estop as mcu_bridge does.

Sample 0 goes out only when every node of ``wait_for`` has reported on /diagnostics that all its
endpoints are matched, so discovery never costs a sample. At the end the per-sample record (the
offline simulator's RECORD keys it can know) is written to ``record_path`` (.npz + .json). During
the run it streams to ``<record_path>.rows.tmp`` through a fixed ring (row_record.RowRecord), so
an open-ended interactive run keeps a flat memory footprint.
"""
from __future__ import annotations

import json
import os
import pathlib
import sys
import time

import numpy as np
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from std_msgs.msg import Bool

from twip_msgs_py import convert as cv
from twip_msgs_py.node_tools import ParamSpec, ShellNode, build_core, declare_tree, run_node

GRAPH_NODES = ("imu_driver", "encoder_driver", "force_driver", "handrail_intent", "cascade",
               "steering", "mixer", "safety_supervisor")
MODES = ("lockstep", "realtime")
INTERACTIVE = "interactive"


def scenario_names():
    from twip_sim import scenarios as SC
    return tuple(SC.SCENARIOS) + (INTERACTIVE,)


def interactive_scenario(duration_s: float):
    from twip_sim import scenarios as SC
    return SC.Scenario(INTERACTIVE, duration_s, "user forces from /sim/hands/* (teleop)", "-",
                       psi0_deg=0.0, loops="position", intent_mode="walk")


def get_scenario(name: str, duration_s: float = 0.0):
    """The Scenario object for ``name`` (``interactive``: no script); duration_s > 0 overrides."""
    import dataclasses

    from twip_sim import scenarios as SC
    if name == INTERACTIVE:
        return interactive_scenario(duration_s if duration_s > 0 else 1e9)
    sc = SC.get(name)
    return dataclasses.replace(sc, duration_s=duration_s) if duration_s > 0 else sc


SPECS = [
    ParamSpec("scenario", "walk_assist", "scenario to execute (twip_sim.scenarios or interactive)",
              choices=scenario_names()),
    ParamSpec("mode", "lockstep", "lockstep: advance when the command arrives; realtime: "
              "paced by the wall clock", choices=MODES),
    ParamSpec("seed", 0, "sensor-noise seed", lo=0, hi=2**31 - 1),
    ParamSpec("duration_s", 0.0, "run length, s (0: the scenario's; interactive: until stopped)",
              lo=0.0, hi=1e7),
    ParamSpec("step_deadline", 1.0, "lockstep: wall time to wait for the command of a sample "
              "before counting a miss and advancing with the previous command, s",
              lo=1e-3, hi=60.0),
    ParamSpec("realtime_factor", 1.0, "realtime: simulated seconds per wall second",
              lo=0.01, hi=100.0),
    ParamSpec("realtime_delay", "arrival", "realtime: apply each motor command when it arrived "
              "(arrival: the wall time from its sample's instant, scaled to sim time, as the "
              "hardware would) or at actuation_delay_s as lockstep does (fixed)",
              choices=("arrival", "fixed")),
    ParamSpec("scenario_balance_point", True, "use the scenario's balance point (as the offline "
              "simulator does) instead of balance_point_deg"),
    ParamSpec("hands_timeout", 0.5, "interactive: a hand force older than this (wall s) is "
              "taken as released (0 N)", lo=0.0, hi=60.0),
    ParamSpec("ready_timeout", 60.0, "wall s to wait for every node of wait_for to be ready",
              lo=0.1, hi=600.0),
    ParamSpec("min_subscribers", 1, "matched subscribers each device topic needs before sample "
              "0 (a recorder is waited for through recorder_node)", lo=1, hi=100),
    ParamSpec("record_path", "", "write the per-sample record here (.npz and .json; '' = none)"),
    ParamSpec("wait_for", ",".join(GRAPH_NODES), "comma-separated nodes that must report ready "
              "on /diagnostics before sample 0"),
    ParamSpec("command_timeout_s", 0.1, "MCU watchdog: a sample without its own motor command "
              "re-applies the last one only while it is younger than this (sim s), then 0 V",
              lo=1e-3, hi=10.0),
    ParamSpec("faults", "", "fault injection (twip_sim.faults): JSON list or .json/.yaml path; "
              "'' = none"),
]


class PlantSim(ShellNode):
    def __init__(self):
        super().__init__("plant_sim", SPECS)
        from twip_control.cores.config import load_control_config
        from twip_sim._cfg import load_sim_config
        from twip_sim.params import load_plant_params
        from twip_sim.plant import PlantSimCore

        scfg = declare_tree(self, load_sim_config(), "", "plant_sim")
        devices = declare_tree(self, {"devices": load_control_config()["cascade"]["devices"]},
                               "", "device")["devices"]
        p = self.p
        self.sc = build_core(self.get_name(), get_scenario, p["scenario"], p["duration_s"])
        self.interactive = p["scenario"] == INTERACTIVE
        pp = build_core(self.get_name(), load_plant_params, scfg["params"])
        self.bp = self.sc.balance_point_deg if p["scenario_balance_point"] else \
            scfg["balance_point_deg"]
        # the core checks its configuration, then loads the compiled kernel; numba compiles it
        # first in a new venv or after _kernel.py changed (1-3 s here; 16-18 s before its
        # inlining was cut), a silent pause between the other nodes' "ready" and this node's
        # start: say so
        from twip_sim._kernel import is_cached
        compiling = is_cached(parallel=False) is False
        if compiling:
            self.get_logger().info("compiling the plant kernel (a new venv or a changed "
                                   "_kernel.py: a few seconds; numba then caches it) ...")
        t0 = time.monotonic()
        self.core = build_core(self.get_name(), PlantSimCore, pp,
                               build_core(self.get_name(), load_sim_config, overrides=scfg),
                               devices, self.dt, seed=p["seed"], balance_point_deg=self.bp,
                               psi0_deg=self.sc.psi0_deg)
        if compiling:
            self.get_logger().info(f"plant kernel compiled in {time.monotonic() - t0:.1f} s")
        self.n = self.sc.n_samples(self.dt)
        from twip_sim.faults import FaultProgram
        self.faults = build_core(self.get_name(), FaultProgram.from_spec, p["faults"])
        self.counts_per_rev = int(devices["encoder"]["counts_per_rev"])
        self.fresh_cmd = None  # (t, v_l, v_r) of the last sample whose own command arrived
        self.wait_for = tuple(x for x in p["wait_for"].split(",") if x)
        self.pub_clock = self.publisher("clock", required=False)
        self.pub_imu = self.publisher("device_imu")
        self.pub_enc = self.publisher("device_encoders")
        self.pub_hand = self.publisher("device_handrail")
        self.pub_truth = self.publisher("ground_truth", required=False)
        self.pub_goal = self.publisher("goal", required=self.sc.goal is not None)
        # the MCU's hardware e-stop input, as mcu_bridge publishes it (latched, on a change),
        # only when the fault program models it: behind the emulated devices mcu_bridge
        # publishes the emulated MCU's input, and a second source would override it
        self.pub_hw_estop = self.publisher("hardware_estop", required=False)
        self.models_estop = self.faults.has("estop")
        self.hw_estop = None
        self.subscribe("device_motor_cmd", cv.motor_cmd_from_msg, self._on_cmd, check_age=False)
        self.subscribe("cascade_state", cv.cascade_state_from_msg, self._on_state,
                       check_age=False, required=False)
        self.ready_nodes: set = set()
        self.subscribe("diagnostics", lambda m: cv.diagnostics_from_msg(m), self._on_diag,
                       check_age=False, required=False)
        self.hands = {"left": (0.0, 0.0), "right": (0.0, 0.0)}  # (force, wall time)
        if self.interactive:
            for side in ("left", "right"):
                self.subscribe(f"hands_{side}",
                               lambda m, side=side: cv.force_from_msg(m, f"hands_{side}"),
                               lambda s, side=side: self._on_hand(side, s), check_age=False,
                               required=False)
        # run state
        self.k = 0
        self.waiting = False
        self.done = False
        self.finishing_since = None
        self.cmd_for_k = None
        self.last_cmd = (0.0, 0.0)
        self.t_sent = 0.0
        self.t_instant = 0.0  # realtime: wall time of the tick that stepped to the current sample
        self.t_start_wall = None
        self.wall_s = 0.0
        from twip_sim.nodes.row_record import RowRecord
        rows = (pathlib.Path(p["record_path"] + ".rows.tmp") if p["record_path"] else None)
        # per sample k: the record keys, the latency (wall s, sample-out -> command-in) and
        # when the sample left (CLOCK_MONOTONIC, the same in every process: misses can be
        # lined up with a stall probe's gaps, graph_bench.attribute_misses)
        self.rec = RowRecord(_REC_KEYS + _TIMING_KEYS, rows)
        self.n_states = 0  # cascade states recorded (the end of a run waits for all)
        self._recorded = False
        wall = Clock(clock_type=ClockType.STEADY_TIME)
        self._start_timer = self.create_timer(0.02, self._try_start, clock=wall)
        self._t_ready0 = time.monotonic()
        # the wall tick: every 5 ms it checks the step deadline (lockstep, and realtime until
        # sample 0 is answered: the first message through each node pays one-time costs that
        # are start-up, not control latency); then realtime paces on a timer of the period
        # phase-locked to that answer (_begin_pacing; a 1 ms polling timer cost a thousand
        # wake-ups a second on a 2-core machine)
        self._wall = wall
        self._tick = self.create_timer(0.005, self._on_tick, clock=wall)
        self.get_logger().info(
            f"scenario {self.sc.name} ({self.n} samples, {self.n * self.dt:.1f} s), mode "
            f"{p['mode']}, seed {p['seed']}, balance point {self.bp} deg; waiting for "
            f"{', '.join(self.wait_for)}")

    def _on_diag(self, d: dict):
        for name, values in d.items():
            if values.get("ready") == "1":
                self.ready_nodes.add(name)

    def _try_start(self):
        if self.started:
            return
        missing = [n for n in self.wait_for if n not in self.ready_nodes]
        short = [k for k, pub in (("device_imu", self.pub_imu), ("device_encoders", self.pub_enc),
                                  ("device_handrail", self.pub_hand))
                 if pub.get_subscription_count() < self.p["min_subscribers"]]
        if missing or short or not self.ready():
            if time.monotonic() - self._t_ready0 > self.p["ready_timeout"]:
                self.get_logger().error(f"graph not ready after {self.p['ready_timeout']} s: "
                                        f"waiting for {missing}, endpoints {self.matched()}, "
                                        f"short of subscribers: {short}")
                self._t_ready0 = time.monotonic()
            return
        self._start_timer.cancel()
        self.mark_started()
        self.get_logger().info(f"graph ready after {time.monotonic() - self._t_ready0:.2f} s;"
                               " starting")
        self.t_start_wall = time.perf_counter()
        self._publish_sample()

    # ------------------------------------------------------------------ one sample
    def _hand_forces(self):
        now = time.monotonic()
        out = []
        for side in ("left", "right"):
            f, t = self.hands[side]
            out.append(f if now - t <= self.p["hands_timeout"] else 0.0)
        return tuple(out)

    def _publish_sample(self):
        k, dt, sc, core = self.k, self.dt, self.sc, self.core
        t = k * dt
        stamp = cv.sample_stamp_ns(k, self.period_ns)
        if self.interactive:
            hl, hr = self._hand_forces()
            pf, ph = 0.0, 0.0
        else:
            hl, hr = sc.hand_forces_at(t)
            pf, ph = sc.push_at(t)
        core.set_inputs(hl, hr, pf, ph)
        hold = self.faults.pause(t) if self.faults else 0.0
        if hold > 0:
            self.get_logger().warning(f"fault pause: holding sample {k} (t={t:.3f} s) for "
                                      f"{hold:g} s wall")
            time.sleep(hold)  # sim time stands still; the graph waits for this sample
            self.t_instant += hold  # the sample's instant is after the pause
            self.count("fault.paused")
        self.pub_clock.publish(cv.clock_to_msg(stamp))
        goal = sc.goal_at_sample(k, dt)
        if goal is not None:
            self.pub_goal.publish(cv.goal_to_msg(stamp, *goal))
            t_wait = time.perf_counter()
            if not self.pub_goal.wait_for_all_acked(Duration(seconds=5.0)):
                self.get_logger().error("goal not acknowledged by every subscriber in 5 s")
            self.t_instant += time.perf_counter() - t_wait  # sim time stood still meanwhile
        estop = self.models_estop and self.faults.estop(t)
        if self.models_estop and estop != self.hw_estop:  # before the readings: sample k's
            # decision has it
            self.hw_estop = estop
            self.pub_hw_estop.publish(Bool(data=estop))
            if estop:
                self.get_logger().warning(f"fault estop: the MCU's hardware e-stop input "
                                          f"asserted at t={t:.3f} s: 0 V to the motors")
        tr = core.truth()
        dev = core.sample(k)
        self.cmd_for_k = None
        self.waiting = True
        self.t_sent = time.perf_counter()  # sample k leaves the simulator
        if self.faults:
            self._publish_faulty(t, stamp, dev)
        else:
            # messages first, then the device readings back to back, the handrail first (its
            # chain force_driver -> handrail_intent -> cascade -> mixer is the longest); the
            # bookkeeping and the ground truth (analysis only) after the sample has left
            m_hand = cv.joints_to_msg("device_handrail", stamp, effort=dev.handrail_adc)
            m_imu = cv.imu_to_msg(stamp, dev.imu_orientation, dev.imu_angular_velocity,
                                  dev.imu_linear_acceleration, key="device_imu")
            m_enc = cv.joints_to_msg("device_encoders", stamp, position=dev.encoder_counts)
            self.t_sent = time.perf_counter()
            self.pub_hand.publish(m_hand)
            self.pub_imu.publish(m_imu)
            self.pub_enc.publish(m_enc)
        self.rec.begin(k)
        self.rec.set_many(k, {"t": t, "psi": tr.psi, "dpsi": tr.dpsi, "v": tr.v, "p": tr.s,
                              "phi": tr.phi, "x": tr.x, "y": tr.y, "f_l_true": hl,
                              "f_r_true": hr, "sent_wall_s": self.t_sent})
        self.pub_truth.publish(cv.odom_to_msg("ground_truth", cv.OdomSample(
            stamp, tr.x, tr.y, tr.phi, tr.v, tr.dphi, tr.psi, tr.dpsi)))

    def _publish_faulty(self, t, stamp, dev):
        """The device readings through the fault program: dropped, altered, or held back."""
        fp = self.faults
        msgs = {
            "imu": (self.pub_imu, lambda: cv.imu_to_msg(
                stamp, fp.imu(t, dev.imu_orientation), dev.imu_angular_velocity,
                dev.imu_linear_acceleration, key="device_imu")),
            "encoders": (self.pub_enc, lambda: cv.joints_to_msg(
                "device_encoders", stamp,
                position=fp.encoders(t, dev.encoder_counts, self.counts_per_rev))),
            "handrail": (self.pub_hand, lambda: cv.joints_to_msg(
                "device_handrail", stamp, effort=fp.handrail(t, dev.handrail_adc))),
        }
        late = []
        for target, (pub, make) in msgs.items():
            if fp.dropped(target, t):
                self.count(f"fault.dropped.{target}")
                continue
            d = fp.delay(target, t)
            if d > 0:
                late.append((d, target, pub, make))
            else:
                pub.publish(make())
        sent = time.monotonic()  # the other readings went out now; each late one d after it
        for d, target, pub, make in sorted(late, key=lambda x: x[0]):
            # sim only: the plant waits for this sample's command anyway. Until `sent + d`, not
            # d after the previous late one: 0.3 + 0.3 + 0.5 s went out at 0.3, 0.6, 1.1 s and
            # passed the 1 s step deadline the 0.5 s bound on a delay is meant to stay under
            time.sleep(max(0.0, sent + d - time.monotonic()))
            self.count(f"fault.delayed.{target}")
            pub.publish(make())

    def _held(self):
        """The MCU watchdog: the last fresh command while younger than command_timeout_s, then
        0 V (100 ms after the last command, no command has come within 100 ms)."""
        f = self.fresh_cmd
        if f is not None and self.k * self.dt - f[0] < self.p["command_timeout_s"] - 1e-9:
            self.count("mcu_watchdog.held")
            return f[1], f[2]
        self.count("mcu_watchdog.zero")
        return 0.0, 0.0

    def _on_cmd(self, c):
        stamp, vl, vr = c
        if not self.waiting or stamp != cv.sample_stamp_ns(self.k, self.period_ns):
            # a late one (realtime: the tick already held the last command) or a stray one
            self.reject("device_motor_cmd.unexpected_stamp",
                        f"/device/motor_cmd stamped {stamp / 1e9:.3f} s while "
                        + (f"waiting for sample {self.k} ({self.k * self.dt:.3f} s)"
                           if self.waiting else "no sample waits for one"))
            return
        now = time.perf_counter()
        self.rec.set(self.k, "latency_s", now - self.t_sent)
        if self.p["mode"] == "lockstep":
            self._advance(vl, vr)
        elif self.k == 0:
            self._begin_pacing(vl, vr, fresh=True)
        else:
            # sim seconds since the sample's instant: the tick that stepped the plant to t_k
            # (plant_sim's own integration and publishing count; a schedule that slipped
            # behind the wall clock in a pause does not make every later command late)
            since = (now - self.t_instant) * self.p["realtime_factor"]
            if since > self.dt:  # after the next sample's instant: a miss, the tick holds
                self.reject("device_motor_cmd.late",
                            f"/device/motor_cmd of sample {self.k} came {since:.4f} s after "
                            "its instant, past the next one: the plant holds the last command")
                return
            self.cmd_for_k = (vl, vr, max(since, 0.0)
                              if self.p["realtime_delay"] == "arrival" else None)

    def _begin_pacing(self, vl, vr, fresh):
        """Realtime: apply sample 0's command now and pace the rest on a timer of the period,
        phase-locked to this moment (sample 1 leaves now, sample k+1 is due k periods later)."""
        period = self.dt / self.p["realtime_factor"]
        self._tick.cancel()
        self.t_start_wall = time.perf_counter() - period
        self._tick = self.create_timer(period, self._on_tick, clock=self._wall)
        self._advance(vl, vr, fresh=fresh)

    def _on_tick(self):
        if self.finishing_since is not None:
            self._finish_when_complete()
            return
        if not self.waiting:
            return
        if self.p["mode"] == "lockstep" or self.k == 0:
            if time.perf_counter() - self.t_sent > self.p["step_deadline"]:
                self.missed_deadlines += 1
                self.get_logger().warning(f"no motor command for sample {self.k} within "
                                          f"{self.p['step_deadline']} s: missed deadline")
                if self.p["mode"] == "lockstep":
                    self._advance(*self._held(), fresh=False)
                else:
                    self._begin_pacing(*self._held(), fresh=False)
            return
        due = self.t_start_wall + (self.k + 1) * self.dt / self.p["realtime_factor"]
        early = due - time.perf_counter()
        if early > 0.002:
            return  # not this period's tick (a late tick already advanced it)
        if early > 0:
            time.sleep(early)  # a tick a hair early: do not lose a whole period
        if self.cmd_for_k is None:
            self.missed_deadlines += 1
            self._advance(*self._held(), fresh=False)
        else:
            self._advance(*self.cmd_for_k)

    def _advance(self, vl, vr, delay_s=None, fresh=True):
        """Apply (vl, vr) to sample k (at t_k + delay_s, default actuation_delay_s) and move on."""
        self.t_instant = time.perf_counter()  # realtime: the wall moment of t_k+1
        self.waiting = False
        k = self.k
        if fresh:
            self.fresh_cmd = (k * self.dt, vl, vr)
        self.rec.set_many(k, {"v_left": vl, "v_right": vr, "cmd_fresh": 1.0 if fresh else 0.0,
                              "applied_delay_s": self.core.delay if delay_s is None else delay_s})
        self.last_cmd = (vl, vr)
        if self.hw_estop:  # the H-bridges are cut: the command reaches no motor
            self.count("fault.estop_zeroed")
            vl, vr = 0.0, 0.0
        self.core.apply_and_advance(vl, vr, delay_s)
        self.k += 1
        self.tick_diagnostics(cv.sample_stamp_ns(k, self.period_ns))
        if self.k % max(1, round(PROGRESS_S / self.dt)) == 0 and self.k < self.n:  # progress
            of = f" of {self.n * self.dt:.0f} s" if self.n < 10 ** 7 else ""
            self.get_logger().info(f"sim time {self.k * self.dt:.0f} s{of} (sample {self.k}), "
                                   f"{self.missed_deadlines} missed deadlines so far")
        if self.k >= self.n:
            self.wall_s = time.perf_counter() - self.t_start_wall
            self.finishing_since = time.monotonic()
            self.get_logger().info(f"run complete: {self.n} samples in {self.wall_s:.2f} s wall "
                                   f"({self.n * self.dt / self.wall_s:.1f}x real time), "
                                   f"{self.missed_deadlines} missed deadlines")
            return
        self._publish_sample()  # lockstep: at once; realtime: _advance runs on the wall tick

    # ------------------------------------------------------------------ other inputs
    def _on_state(self, s):
        stamp, values = s
        i, off = divmod(stamp, self.period_ns)
        if off:  # was rounded to the nearest sample: a 13 ms stamp was recorded as sample 1
            self.reject("cascade_state.rejected", f"/cascade/state stamped {stamp} ns: not a "
                        f"sample instant (a multiple of {self.period_ns} ns)")
            return
        before = self.rec.get(i, _STATE_KEYS[0])
        if before is None:
            self.reject("cascade_state.unrecorded", f"/cascade/state of sample {i}: outside "
                        "the run, or too late for the record")
            return
        self.rec.set_many(i, {name: values[name] for name in _STATE_KEYS})
        if before == before:  # set already: a repeat must not count towards the end of the run
            self.count("cascade_state.repeated")
        else:
            self.n_states += 1

    def _on_hand(self, side, s):
        self.hands[side] = (s[1], time.monotonic())

    # ------------------------------------------------------------------ end of run
    def _finish_when_complete(self):
        """Wait (at most 1 s) for the last cascade states, then write the record and stop."""
        if self.n_states < self.n and time.monotonic() - self.finishing_since < 1.0:
            return
        self._tick.cancel()
        self.write_record()
        self.publish_diagnostics(cv.sample_stamp_ns(self.n, self.period_ns))
        self.done = True

    def run_info(self, lat_s=()) -> dict:
        lat = np.asarray(lat_s, dtype=float) * 1e3
        lat = lat[np.isfinite(lat)]
        return {"scenario": self.sc.name, "mode": self.p["mode"], "seed": self.p["seed"],
                "params": self.get_parameter("params").value,
                "balance_point_deg": float(self.bp), "dt": self.dt, "samples": self.k,
                "wall_s": self.wall_s, "missed_deadlines": self.missed_deadlines,
                "windows": {k: list(v) for k, v in self.sc.windows.items()},
                "latency_ms": ({"p50": float(np.percentile(lat, 50)),
                                "p99": float(np.percentile(lat, 99)),
                                "max": float(lat.max()), "n": int(lat.size)}
                               if lat.size else None)}

    def write_record(self):
        path = self.p["record_path"]
        if not path or self._recorded:
            return
        self._recorded = True
        rows = self.rec.finish()
        k = self.k  # samples whose command was applied
        col = self.rec.col
        # column views of the memmap: savez streams them, the run never sits in memory at once
        out = {key: rows[:k, col[key]] for key in _REC_KEYS + _TIMING_KEYS}
        base = pathlib.Path(path)
        base.parent.mkdir(parents=True, exist_ok=True)
        # both files atomically, the .json first: a record whose .npz exists is complete (a
        # kill between the two left a .npz beside a missing or torn .json, which the tools
        # then refused as bad input)
        tmp_json = base.with_name(base.name + ".tmp.json")
        tmp_json.write_text(json.dumps(self.run_info(rows[:k, col["latency_s"]]), indent=1))
        os.replace(tmp_json, base.with_suffix(".json"))
        tmp = base.with_name(base.name + ".tmp.npz")
        np.savez(tmp, **out)
        os.replace(tmp, base.with_suffix(".npz"))
        del out, rows
        self.rec.discard()
        self.get_logger().info(f"record written: {base.with_suffix('.npz')}")

    def on_shutdown(self):
        if not self.done and self.k > 0:  # stopped early (Ctrl-C): keep what ran
            if self.t_start_wall is not None and not self.wall_s:
                self.wall_s = time.perf_counter() - self.t_start_wall
            self.write_record()

    def diagnostics_values(self):
        return {"sample": self.k, "samples": self.n, "mode": self.p["mode"]}

    def diagnostics_stamp(self) -> int:
        """The stamp of a /diagnostics report published without one (the final report after
        on_shutdown, a report on a clock jump): the sim time of the current sample, t_k (0
        before sample 0; t_n after the last). Why not the node clock: plant_sim owns sim time
        and runs on the wall clock (use_sim_time false), so that report was the one wall-clock
        stamp in a bag of sim-time stamps and `twip replay --timing stamp` refused every
        recorded run ("2 time bases")."""
        return cv.sample_stamp_ns(self.k, self.period_ns)


_STATE_KEYS = ("psi_ref", "v_ref", "p_ref", "w")  # from /cascade/state
PROGRESS_S = 10.0  # sim seconds between progress log lines (a long run says where it is)
_REC_KEYS = ("t", "v_left", "v_right", "psi", "dpsi", "v", "p", "phi", "x", "y", "f_l_true",
             "f_r_true", "cmd_fresh") + _STATE_KEYS
# timing columns (not simulation results; the lockstep == offline comparisons skip them):
# latency_s = sample out -> its command in, wall s (NaN: no command), sent_wall_s =
# time.perf_counter() (CLOCK_MONOTONIC) when the sample left, applied_delay_s = when its command
# acted, sim s after t_k (realtime_delay arrival: its measured arrival; else actuation_delay_s)
_TIMING_KEYS = ("latency_s", "sent_wall_s", "applied_delay_s")


def main(args=None) -> int:
    return run_node(PlantSim, args)


if __name__ == "__main__":
    sys.exit(main())
