"""Offline closed-loop simulator: the cores of every stage, per sample, in the order of
docs/architecture.md, on PlantSimCore (the same objects the ROS graph runs).

Per sample k:
  1. scenario -> plant inputs (hands, push); plant.sample(k) -> device readings stamped t_k
  2. drivers: IMU quaternion/gyro -> ImuSI; encoder counts -> WheelState; FSR ADC -> F_l, F_r
     (/imu/data is passed through its wire format: quaternion round trip, exactly as a node
     receives it)
  3. intent: forces (+ goal, odometry through /odom's wire format) -> MotionCommand
  4. cascade: odometry (phase 1) then position -> velocity -> balance -> V_psi (phase 2)
  5. steering: IMU yaw + MotionCommand -> V_phi
  6. mixer: V_psi, V_phi -> V_l, V_r (pitch priority)
  7. plant.apply_and_advance(V_l, V_r): applied at t_k + actuation_delay, integrated to t_k+1

``run(...)`` returns a ``Result`` with per-sample records and ``Result.metrics`` (metrics.py).
"""
from __future__ import annotations

import dataclasses
import itertools
import math
import time
from typing import Any

import numpy as np

from twip_drivers.cores.imu import to_wire
from twip_msgs_py.frames import attitude_from_wire, pitch_yaw_to_quat, quat_to_pitch_yaw

from . import metrics as MX
from . import scenarios as SC

RECORD = ("t", "v_left", "v_right", "v_psi", "v_phi", "psi_ref", "v_ref", "p_ref", "phi_ref",
          "psi_meas", "v_meas", "p_meas", "phi_meas", "x_meas", "y_meas", "yaw_meas",
          "psi", "dpsi", "v", "p", "phi", "x", "y",
          "f_l", "f_r", "f_l_true", "f_r_true", "force", "torque", "v_ff", "yaw_rate_ff", "w")


# Outer-loop tunings (docs/simulation.md, "Results"). The shipped default (config/design.yaml
# design.velocity/position + config/control.yaml's 0.2 s speed low-pass, 0.15 s tracking time and
# the momentum speed) keeps every plant of the 11^3 grid settling and meets the walk-assist/go-to
# behaviour. The paper's Eq. (15)/(19) gains (design.paper_outer_loops, no speed filter, wheel
# speed) give a velocity loop damping of about 0.2 on this plant: selectable with
# paper_outer_loop_sets(). NOMINAL is tuned on the nominal plant only, on the wheel speed with
# the integral time as tracking time (better Table 2 position errors, but 415 of the 1331 plants
# then do not settle within 15 s).
# The velocity loop as delivered until 2026-12-13: on the wheel speed v (not the momentum speed),
# with the integral time as anti-windup tracking time. The comparison sets below build on it.
WHEEL_SPEED_LOOP = ("cascade.momentum_lever_m=0.0", "cascade.velocity.tracking_time_s=0.0")
NOMINAL_OUTER_LOOPS = ("design.velocity.kp=0.2", "design.velocity.ki=0.15",
                       "design.position.kp=1.0", "cascade.velocity.speed_filter_tc_s=0.2",
                       *WHEEL_SPEED_LOOP)


def paper_outer_loop_sets() -> tuple:
    """``--set`` overrides selecting the paper's C_v (Eq. 15) and C_p (Eq. 19) from
    config/design.yaml ``design.paper_outer_loops``, without the speed low-pass, on the wheel
    speed (Fig. 6a) instead of the momentum speed, the integral time as the anti-windup
    tracking time (the paper specifies none)."""
    from twip_control.design.config import load_design_config
    po = load_design_config()["paper_outer_loops"]
    return (f"design.velocity.kp={po['velocity']['kp']!r}",
            f"design.velocity.ki={po['velocity']['ki']!r}",
            f"design.position.kp={po['position']['kp']!r}",
            "cascade.velocity.speed_filter_tc_s=0.0", *WHEEL_SPEED_LOOP)


def parse_sets(items, no_noise: bool = False) -> tuple:
    """``KEY=VALUE`` overrides -> (design_cfg, control_overrides, sim_overrides).

    KEY starts with ``design.`` (config/design.yaml), a control node (``cascade.``, ``steering.``,
    ``mixer.``, ``handrail_intent.``, ...: config/control.yaml) or ``plant_sim.``
    (config/sim.yaml); VALUE is YAML (numbers, true/false, words). ``no_noise``: the command's
    --no-noise, which a ``plant_sim.noise`` override would contradict (it won silently).
    """
    import yaml
    from twip_control.cores.config import NODES
    from twip_msgs_py.units import out_of_range
    design, control, sim = {}, {}, {}
    defaults = []  # config/control.yaml, read once for every control key checked
    for item in items or ():
        key, sep, raw = item.partition("=")
        parts = key.strip().split(".")
        if not sep or len(parts) < 2 or not all(parts):
            raise ValueError(f"--set {item!r}: expected FILE_SECTION.KEY=VALUE, e.g. "
                             "design.velocity.kp=0.2")
        value = yaml.safe_load(raw)
        if no_noise and parts == ["plant_sim", "noise"]:
            raise ValueError(f"--set {item!r}: contradicts --no-noise; give one of them")
        if parts[0] == "plant_sim" and parts[1:] in (["params"], ["balance_point_deg"]):
            flag = ("--params" if parts[1] == "params" else
                    "--balance-point (sweep: --balance-points; default: the scenario's)")
            raise ValueError(f"--set {item!r}: the run's {parts[1]} is set by {flag}, not by "
                             "--set")
        bad = out_of_range(".".join(parts), value)
        if bad:  # the node declaring this key would refuse it too (twip_msgs_py.units)
            raise ValueError(f"--set {item!r}: {bad}")
        if parts[0] == "design":
            tgt, path = design, parts[1:]
        elif parts[0] == "plant_sim":
            tgt, path = sim, parts[1:]
        elif parts[0] in NODES:
            tgt, path = control, parts
        else:
            raise ValueError(f"--set {item!r}: unknown section {parts[0]!r}; use design, "
                             f"plant_sim or one of {list(NODES)}")
        if tgt is control:
            if not defaults:
                from twip_control.cores.config import load_control_config
                defaults.append(load_control_config())
            _check_control_key(defaults[0], item, parts, value)
        for p in path[:-1]:
            tgt = tgt.setdefault(p, {})
        tgt[path[-1]] = value
    return design or None, control or None, sim or None


def name_the_set(message: str, items) -> str:
    """A config error that names the key of a ``--set KEY=VALUE`` item, said as that item's
    error: the design and plant_sim loaders check values after parse_sets and name only the
    key (``config key design.rate_hz=0: must be > 0``)."""
    for item in items or ():
        key = item.partition("=")[0].strip()
        if key and f"{key}=" in message and "--set" not in message:
            return f"--set {item!r}: {message}"
    return message


def _check_control_key(defaults: dict, item: str, parts: list, value) -> None:
    """A control override must name a key of config/control.yaml (an unknown one, e.g.
    ``imu_driver.pitch_offset_deg`` for ``imu_driver.devices.imu.pitch_offset_deg``, changed
    nothing while the run's JSON listed it) and carry a value of that key's kind (a bool is
    not a count, a word is not a number). ``defaults``: load_control_config()."""
    node = defaults[parts[0]]
    where = parts[0]
    for k in parts[1:-1]:
        node = node.get(k) if isinstance(node, dict) else None
        if not isinstance(node, dict):
            raise ValueError(f"--set {item!r}: {where} has no section {k!r}")
        where += f".{k}"
    leaf = parts[-1]
    if leaf not in node:
        raise ValueError(f"--set {item!r}: unknown key {leaf!r} in {where}; it has "
                         f"{sorted(node)}")
    default = node[leaf]
    if isinstance(default, dict):
        raise ValueError(f"--set {item!r}: {where}.{leaf} is a section; name one of its keys: "
                         f"{sorted(default)}")
    if isinstance(default, bool):
        ok = isinstance(value, bool)
    elif isinstance(default, (int, float)):
        ok = isinstance(value, (int, float)) and not isinstance(value, bool)
    else:
        ok = isinstance(value, type(default))
    if not ok:
        kind = ("true or false" if isinstance(default, bool) else "a number"
                if isinstance(default, (int, float)) else f"a {type(default).__name__}")
        raise ValueError(f"--set {item!r}: expected {kind}, like the default "
                         f"{where}.{leaf}={default!r}")


@dataclasses.dataclass
class Stack:
    """Every core of the pipeline, built from config (one per node of the graph)."""
    plant: Any
    imu: Any
    enc: Any
    force: Any
    intent: Any
    cascade: Any
    steering: Any
    mixer: Any
    dt: float


def build(scenario, params="paper", seed=0, balance_point_deg=None, noise=None,
          control_overrides=None, sim_overrides=None, design_cfg=None, plant_overrides=None):
    """The cores for one run of ``scenario`` (a name or a Scenario)."""
    from twip_control.cores import config as CC
    from twip_control.design.config import load_design_config
    from twip_drivers.cores.encoder import EncoderConverter
    from twip_drivers.cores.force import ForceConverter
    from twip_drivers.cores.imu import ImuConverter
    from ._cfg import load_sim_config
    from .params import load_plant_params
    from .plant import PlantSimCore

    sc = SC.get(scenario) if isinstance(scenario, str) else scenario
    over = {"cascade": {"loops": sc.loops}, "handrail_intent": {"intent": {"mode":
                                                                           sc.intent_mode}}}
    for node, o in (control_overrides or {}).items():
        over.setdefault(node, {}).update(o)
    cfg = CC.load_control_config(overrides=over)
    dcfg = load_design_config(design_cfg)
    dt = 1.0 / dcfg["rate_hz"]
    scfg = load_sim_config(overrides=sim_overrides)
    pp = params if not isinstance(params, str) else load_plant_params(
        params, overrides=plant_overrides)
    bp = sc.balance_point_deg if balance_point_deg is None else balance_point_deg
    plant = PlantSimCore(pp, scfg, cfg["cascade"]["devices"], dt, seed=seed,
                         balance_point_deg=bp, psi0_deg=sc.psi0_deg, noise=noise)
    dev = cfg["imu_driver"]["devices"]
    return sc, Stack(plant, ImuConverter.from_params(dev["imu"]),
                     EncoderConverter.from_params(dev["encoder"], dt),
                     ForceConverter.from_params(dev["fsr"]), CC.build_intent(cfg),
                     CC.build_cascade(cfg, design_cfg), CC.build_steering(cfg, design_cfg),
                     CC.build_mixer(cfg), dt), bp


class _Odom:
    """What a subscriber of /odom reconstructs (convert.odom_from_msg): yaw via the quaternion."""
    __slots__ = ("x", "y", "yaw", "v", "yaw_rate", "pitch", "pitch_rate")

    def __init__(self, od):
        self.pitch, self.yaw = quat_to_pitch_yaw(pitch_yaw_to_quat(od.pitch, od.yaw))
        self.x, self.y, self.v, self.yaw_rate, self.pitch_rate = (
            od.x, od.y, od.v, od.yaw_rate, od.pitch_rate)


@dataclasses.dataclass
class Result:
    scenario: str
    params: str
    seed: int
    balance_point_deg: float
    dt: float
    rec: dict  # name -> np.ndarray (n_samples,)
    wall_s: float
    windows: dict

    @property
    def metrics(self) -> dict:
        """Table 2 metrics (psi against the balance point, P against the start) plus the
        scenario's own figures."""
        r = self.rec
        m = MX.table2(r["t"], r["psi"], r["p"], psi_target=math.radians(self.balance_point_deg))
        m.update(scenario_figures(self))
        return m

    def summary(self) -> dict:
        """The ``twip sim --json`` object."""
        return {"scenario": self.scenario, "params": self.params, "seed": self.seed,
                "balance_point_deg": self.balance_point_deg, "metrics": self.metrics,
                "samples": int(len(self.rec["t"])), "wall_s": self.wall_s,
                "realtime_factor": (self.rec["t"][-1] / self.wall_s) if self.wall_s else None}


def windows_within(windows: dict, t_end: float) -> dict:
    """A scenario's analysis windows for a run that ends at ``t_end`` (a shortened run, a bag):
    windows that start after its end do not apply, except the one the go-to figures always read
    ("final"), which shrinks to the last sample."""
    out = {k: tuple(v) for k, v in windows.items() if v[0] < t_end}
    if "final" in windows and "final" not in out:
        out["final"] = (t_end, t_end)
    return out


def _window(r, w):
    return (r["t"] >= w[0]) & (r["t"] <= w[1])


def scenario_figures(res: Result) -> dict:
    r, w = res.rec, res.windows
    out = MX.fall_figures(r["psi"])
    tail = r["t"] >= r["t"][-1] - 5.0
    out["final_speed_mps"] = float(np.mean(np.abs(r["v"][tail])))
    out["final_psi_ref_deg"] = float(np.degrees(np.mean(r["psi_ref"][tail])))
    if res.scenario == "balance":
        # velocity drift: slope of v over the last 10 s (Fig. 4f)
        m = r["t"] >= r["t"][-1] - 10.0
        out["drift_accel_mps2"] = float(np.polyfit(r["t"][m], r["v"][m], 1)[0])
        out["final_velocity_mps"] = float(r["v"][-1])
    if "walk" in w:
        m = _window(r, w["walk"])
        out["steady_speed_mps"] = float(np.mean(r["v"][m]))
    if "turn" in w:
        m = _window(r, w["turn"])
        out["turn_rate_dps"] = float(np.degrees(np.polyfit(r["t"][m], r["phi"][m], 1)[0]))
        out["turn_drift_m"] = float(np.max(np.hypot(r["x"][m] - r["x"][m][0],
                                                    r["y"][m] - r["y"][m][0])))
    if "release" in w:
        m = _window(r, w["release"])
        x0, y0 = r["x"][m][0], r["y"][m][0]
        out["stop_distance_m"] = float(np.max(np.hypot(r["x"][m] - x0, r["y"][m] - y0)))
        out["release_speed_mps"] = float(r["v"][m][0])
        # how far it then rolls back towards the walker
        out["release_rollback_m"] = float(MX.roll_back(r["p"][m], r["v"][m][0]))
    if "hold" in w:
        m = _window(r, w["hold"])
        out["hold_drift_m"] = float(np.max(np.hypot(r["x"][m] - r["x"][m][0],
                                                    r["y"][m] - r["y"][m][0])))
        out["hold_speed_mps"] = float(np.max(np.abs(r["v"][m])))
    if res.scenario == "goto":
        sc = SC.get("goto")
        gx, gy, gyaw = sc.goal[1:]
        err = np.hypot(r["x"] - gx, r["y"] - gy)
        herr = np.degrees(np.abs((r["phi"] - gyaw + math.pi) % (2 * math.pi) - math.pi))
        m = _window(r, w["final"])
        out["final_error_m"] = float(err[-1])
        out["final_heading_error_deg"] = float(herr[-1])
        out["max_final_error_m"] = float(np.max(err[m]))
        out["max_final_heading_error_deg"] = float(np.max(herr[m]))
    return out


def run(scenario, params="paper", seed=0, balance_point_deg=None, noise=None,
        control_overrides=None, sim_overrides=None, design_cfg=None, stack=None) -> Result:
    """Run one scenario through the whole pipeline; see the module doc for the order."""
    if stack is None:
        sc, st, bp = build(scenario, params, seed, balance_point_deg, noise, control_overrides,
                           sim_overrides, design_cfg)
    else:
        sc, st, bp = stack
    n = sc.n_samples(st.dt)
    rows = []
    plant, imu_c, enc_c, force_c = st.plant, st.imu, st.enc, st.force
    intent, cascade, steering, mixer = st.intent, st.cascade, st.steering, st.mixer
    dt = st.dt
    # the scenario's inputs per sample (pure functions of t_k, evaluated before the loop)
    inputs = [(k * dt, *sc.hand_forces_at(k * dt), *sc.push_at(k * dt), sc.goal_at_sample(k, dt))
              for k in range(n)]
    t_wall = time.perf_counter()
    for k in range(n):
        t, hl, hr, pf, ph, goal = inputs[k]
        plant.set_inputs(hl, hr, pf, ph)
        if goal is not None:  # /goal_pose carries the yaw as a quaternion (convert.goal_to_msg)
            q = pitch_yaw_to_quat(0.0, goal[2])
            intent.set_goal(goal[0], goal[1], quat_to_pitch_yaw((0.0, 0.0, q[2], q[3]))[1])
        tr = plant.truth()
        dev = plant.sample(k)
        # 2. drivers
        s = imu_c.step(dev.imu_orientation, dev.imu_angular_velocity)
        whl = enc_c.step(*dev.encoder_counts)
        f_l, f_r = force_c.step(*dev.handrail_adc)
        # /imu/data wire format: orientation quaternion, angular_velocity the body rates
        psi, dpsi, phi, dphi = attitude_from_wire(*to_wire(s))
        # 4a. cascade phase 1: odometry (/odom)
        od = cascade.odometry(psi, dpsi, phi, dphi, *whl)
        # 3. intent
        cmd = intent.step(f_l, f_r, _Odom(od) if intent.mode == "goto" else None)
        # 4b. cascade phase 2
        co = cascade.step(cmd.v_ff, cmd.e_p)
        # 5. steering
        so = steering.step(phi, cmd.yaw_rate_ff, cmd.phi_cmd)
        # 6. mixer
        mo = mixer.step(co.v_psi, so.v_phi)
        # 7. plant
        plant.apply_and_advance(mo.v_left, mo.v_right)
        rows.append((t, mo.v_left, mo.v_right, mo.v_psi, mo.v_phi, co.psi_ref, co.v_ref,
                     co.p_ref, so.phi_ref, psi, od.v, od.s, so.phi, od.x, od.y, od.yaw, tr.psi,
                     tr.dpsi, tr.v, tr.s, tr.phi, tr.x, tr.y, f_l, f_r, hl, hr, intent.force,
                     intent.torque, cmd.v_ff, cmd.yaw_rate_ff, co.w))
    wall = time.perf_counter() - t_wall
    arr = np.fromiter(itertools.chain.from_iterable(rows), float, len(rows) * len(RECORD))
    arr = arr.reshape(len(rows), len(RECORD))
    rec = {key: arr[:, i].copy() for i, key in enumerate(RECORD)}
    pname = params if isinstance(params, str) else "custom"
    return Result(sc.name, pname, seed, float(bp), dt, rec, wall, dict(sc.windows))


BATCH_RECORD = ("psi", "p", "v", "v_left", "v_right", "psi_ref", "v_ref", "phi")


def build_batch(scenario, plants, seeds, balance_points_deg, noise=None, control_overrides=None,
                sim_overrides=None, design_cfg=None):
    """The cores for a batch of runs: plants (batched PlantParams), one seed and one balance
    point per run. The cores are the same classes as in ``build``, holding (N,) states."""
    from twip_control.cores import config as CC
    from twip_control.design.config import load_design_config
    from twip_drivers.cores.encoder import EncoderConverter
    from twip_drivers.cores.force import ForceConverter
    from twip_drivers.cores.imu import ImuConverter
    from ._cfg import load_sim_config
    from .plant import PlantSimCore

    sc = SC.get(scenario) if isinstance(scenario, str) else scenario
    if sc.intent_mode != "walk":
        raise ValueError(f"batch runs support walk-mode scenarios, not {sc.name!r}")
    n = len(seeds)
    over = {"cascade": {"loops": sc.loops}}
    for node, o in (control_overrides or {}).items():
        over.setdefault(node, {}).update(o)
    cfg = CC.load_control_config(overrides=over)
    dcfg = load_design_config(design_cfg)
    dt = 1.0 / dcfg["rate_hz"]
    scfg = load_sim_config(overrides=sim_overrides)
    plant = PlantSimCore(plants, scfg, cfg["cascade"]["devices"], dt, seed=list(seeds),
                         balance_point_deg=np.asarray(balance_points_deg, float),
                         psi0_deg=sc.psi0_deg, noise=noise)
    dev = cfg["imu_driver"]["devices"]
    return sc, Stack(plant, ImuConverter.from_params(dev["imu"]),
                     EncoderConverter.from_params(dev["encoder"], dt),
                     ForceConverter.from_params(dev["fsr"]), CC.build_intent(cfg),
                     CC.build_cascade(cfg, design_cfg, batch=n),
                     CC.build_steering(cfg, design_cfg, batch=n), CC.build_mixer(cfg), dt), n


def run_batch(scenario, plants, seeds, balance_points_deg, noise=None, control_overrides=None,
              sim_overrides=None, design_cfg=None, stack=None) -> dict:
    """Vectorized twin of ``run`` over N runs (the sweep): same cores, same order, (N,) arrays.

    Returns {name: (n_samples, N) array} for BATCH_RECORD plus "t" and "wall_s". The quaternion
    wire format uses numpy twins of the contract's functions (equal to rounding).
    """
    from twip_drivers.cores.imu import pitch_yaw_to_quat_batch, quat_to_pitch_yaw_batch
    if stack is None:
        sc, st, nb = build_batch(scenario, plants, seeds, balance_points_deg, noise,
                                 control_overrides, sim_overrides, design_cfg)
    else:
        sc, st, nb = stack
    n = sc.n_samples(st.dt)
    rec = {k: np.empty((n, nb)) for k in BATCH_RECORD}
    plant, imu_c, enc_c, force_c = st.plant, st.imu, st.enc, st.force
    intent, cascade, steering, mixer = st.intent, st.cascade, st.steering, st.mixer
    dt = st.dt
    t_wall = time.perf_counter()
    for k in range(n):
        t = k * dt
        hl, hr = sc.hand_forces_at(t)
        pf, ph = sc.push_at(t)
        plant.set_inputs(hl, hr, pf, ph)
        tr = plant.truth()
        dev = plant.sample(k)
        s = imu_c.step(dev.imu_orientation, dev.imu_angular_velocity)
        whl = enc_c.step(*dev.encoder_counts)
        f_l, f_r = force_c.step(*dev.handrail_adc)
        psi, phi = quat_to_pitch_yaw_batch(pitch_yaw_to_quat_batch(s.psi, s.phi))
        dphi = np.cos(s.psi) * s.dphi / np.cos(psi)  # through the body rates, as on the wire
        od = cascade.odometry(psi, s.dpsi, phi, dphi, *whl)
        cmd = intent.step(f_l, f_r, None)
        co = cascade.step(cmd.v_ff, cmd.e_p)
        so = steering.step(phi, cmd.yaw_rate_ff, cmd.phi_cmd)
        mo = mixer.step(co.v_psi, so.v_phi)
        plant.apply_and_advance(mo.v_left, mo.v_right)
        rec["psi"][k], rec["p"][k], rec["v"][k], rec["phi"][k] = tr.psi, tr.s, tr.v, tr.phi
        rec["v_left"][k], rec["v_right"][k] = mo.v_left, mo.v_right
        rec["psi_ref"][k], rec["v_ref"][k] = co.psi_ref, co.v_ref
    rec["t"] = np.arange(n) * dt
    rec["wall_s"] = time.perf_counter() - t_wall
    return rec
