"""The design report: the paper's Section 3/5 numbers next to ours, as a dict and as a table.

``build_report`` takes the plants as coefficient arrays (the caller, twip_bringup.cmd_design,
linearizes helper B's model); twip_control never imports twip_sim. JSON keys are documented in
docs/design.md ("JSON keys").
"""
from __future__ import annotations

import sys
import time

import numpy as np

from . import printed
from .config import load_design_config
from .delivered import LoopDesign, balance_design, steering_design
from .discrete import c2d_tustin, discrete_loop_stable, freq_grid, loop_margins
from .lti import closed_loop, freqresp, series, to_tf
from .ncf import b_margin, ncfsyn
from .cascade import cascade_check, closed_loop_matrices
from .discrete import closed_loop_matrix_batch, zoh_delay_batch
from .sweep import discrete_sweep, gap_sweep, shape_coeffs, ss_batch
from .varying_delay import varying_delay_check


def _say(progress, msg):
    if progress:
        print(msg, file=sys.stderr, flush=True)


def _poles(den) -> list:
    r = np.roots(np.asarray(den, dtype=float))
    r = r[np.lexsort((r.imag, r.real))]
    return [[float(z.real), float(z.imag)] for z in r]


def _tf_dict(g) -> dict:
    num, den = to_tf(g)
    num = np.trim_zeros(np.where(np.abs(num) < 1e-9 * np.max(np.abs(num)), 0.0, num), "f")
    k = den[0]
    return {"num": [float(x) for x in num / k], "den": [float(x) for x in den / k]}


def _cont_margins(plant, K) -> dict:
    w = freq_grid(None, 4000)
    L = freqresp(plant, w)[:, 0, 0] * freqresp(K, w)[:, 0, 0]
    m = loop_margins(L[None], w)
    return {
        "crossover_rad_s": float(m["crossover_max_rad_s"][0]),
        "gain_margin_up_db": float(20 * np.log10(m["gain_margin_up"][0])),
        "gain_margin_low_db": (float(20 * np.log10(m["gain_margin_low"][0]))
                               if m["gain_margin_low"][0] > 0 else None),
        "phase_margin_deg": float(m["phase_margin_deg"][0]),
        "disk_margin": float(m["disk_margin"][0]),
    }


def _weight_form(wc: dict) -> str:
    k, tc, a, p = (wc[x] for x in ("weight_gain", "weight_tc_s", "weight_zero_rad_s",
                                   "weight_pole_rad_s"))
    if a == 0 and p == 0 or a == -p:
        return f"{k:g}/({tc:g} s + 1)"
    return f"{k:g} (s + {a:g})/((s - {p:g})({tc:g} s + 1))"


def period_delays(rate_hz: float) -> list:
    """Delays from 0 to one control period T in T/10 steps: every sample -> command delay a
    realtime run applies (a command later than T is a missed deadline; plant_sim's realtime
    mode applies each command at its arrival, docs/architecture.md "Time")."""
    T = 1.0 / rate_hz
    return [round(i * T / 10, 12) for i in range(11)]


def _loop_report(d: LoopDesign, grid_num, grid_den, delays, progress, grid=None) -> dict:
    Ks = d.Ks
    # ncfsyn ran on -G (negative feedback on G): Ks is a positive-feedback controller for -W G
    b_cont = b_margin(series(d.weight, -d.plant), Ks, sign=+1.0)
    nominal = discrete_sweep(*_rows_of(d.plant), d, delays)
    t0 = time.perf_counter()
    sweep = discrete_sweep(grid_num, grid_den, d, delays)
    _say(progress, f"  {d.name}: discrete loop on {sweep['plants']} plants x {len(delays)} delays "
                   f"({time.perf_counter() - t0:.1f} s): all stable {sweep['all_stable']}, "
                   f"worst b {sweep['worst_margin']:.3f}")
    keep = ("all_stable", "unstable_count", "max_spectral_radius", "worst_margin",
            "worst_disk_margin", "worst_gain_margin_db", "worst_phase_margin_deg",
            "worst_plant_index", "worst_delay_s")
    return {
        "rate_hz": float(d.rate_hz),
        "delay_s": float(max(delays)),
        "delays_checked_s": [float(x) for x in delays],
        "plants": int(sweep["plants"]),
        **{k: sweep[k] for k in keep},
        "worst_plant": {k: float(np.asarray(v)[sweep["worst_plant_index"]])
                        for k, v in (grid or {}).items()},
        "weight_form": _weight_form(d.cfg["balance" if d.name == "psi" else "steering"]),
        "weight": _tf_dict(d.weight),
        "K_inf": _tf_dict(Ks),
        "controller_states": int(d.K_disc.n),
        "origin_pair": d.cfg["balance" if d.name == "psi" else "steering"]["origin_pair"],
        "design_delay_s": float(d.design_delay_s),
        "gamma": float(d.ncf.gamma),
        "gamma_min": float(d.ncf.gamma_min),
        "b_max": float(d.b_max),
        "continuous": {"b": float(b_cont), **_cont_margins(d.plant, d.K_cont)},
        "discrete_nominal": {k: nominal[k] for k in keep[:-2]},
        # worst over the plants at each delay on its own: how the margins shrink with delay
        "by_delay": discrete_sweep(grid_num, grid_den, d, period_delays(d.rate_hz))["by_delay"],
    }


def _varying(res: dict, grid: dict) -> dict:
    """A varying_delay_check result for the report: the per-plant bounds summarized."""
    i = res["worst_plant_index"]
    out = {k: v for k, v in res.items() if k != "bound"}
    out["worst_plant"] = {k: float(np.asarray(v)[i]) for k, v in (grid or {}).items()}
    return out


def _rows_of(g):
    num, den = to_tf(g)
    return num[None], den[None]


def _paper_weight_at_ts(cfg) -> dict:
    """The psi loop as printed (W_psi of Eq. 8, ncfsyn with MATLAB's 1.001) at Ts = 0.025 s."""
    G, W = printed.plant_psi(), printed.weight_psi()
    res = ncfsyn(-G, W, factor=1.001)
    m = _cont_margins(G, res.K)
    out = {"crossover_rad_s": m["crossover_rad_s"], "phase_margin_deg": m["phase_margin_deg"]}
    ts = printed.TS_PRINTED
    for label, kw in (("tustin", {}), ("tustin_prewarp", {"prewarp": m["crossover_rad_s"]})):
        Kd = c2d_tustin(res.K, ts, **kw)
        for tau in (0.0, cfg["delay_budget_s"]):
            ok, rho = discrete_loop_stable(G, Kd, tau)
            out[f"{label}_delay_{tau * 1000:g}ms"] = {"stable": bool(ok), "spectral_radius": rho}
    return out


def _printed_controllers() -> dict:
    Gs, Ws, Ks = printed.plant_psi(), printed.weight_psi(), printed.controller_psi()
    Gp, Wp, Kp = printed.plant_phi(), printed.weight_phi(), printed.controller_phi()
    out = {}
    for name, G, W, K in (("psi", Gs, Ws, Ks), ("phi", Gp, Wp, Kp)):
        shaped = series(W, G)
        neg = closed_loop(shaped, K, -1.0).poles()
        pos = closed_loop(shaped, K, +1.0).poles()
        sn, sp = bool(np.max(neg.real) < 0), bool(np.max(pos.real) < 0)
        b_neg = b_margin(shaped, K, -1.0)
        b_pos = b_margin(shaped, K, +1.0)
        out[name] = {
            "closed_loop_stable": sn or sp,
            "stable_negative_feedback": sn,
            "stable_positive_feedback": sp,
            "max_real_pole_negative_feedback": float(np.max(neg.real)),
            "max_real_pole_positive_feedback": float(np.max(pos.real)),
            "b": float(max(b_neg, b_pos)),
            "controller_poles": _poles(to_tf(K)[1]),
        }
    return out


def build_report(plants: dict, cfg=None, progress: bool = True,
                 speed_filter_tc_s: float = 0.0, momentum_lever_m: float = 0.0) -> dict:
    """All numbers of the design report.

    plants: {"params_name", "pitch_nominal": (num, den), "yaw_nominal": (num, den),
             "pitch_grid": (num (P, k), den (P, n)), "yaw_grid": (...), "grid": {f_bw, l, M}}
    speed_filter_tc_s: the velocity core's speed low-pass that runs with the delivered outer
    loops (config/control.yaml cascade.velocity); momentum_lever_m: the speed the velocity loop
    regulates, w = v + lambda dpsi (cascade.momentum_lever_m). The paper's loops are checked
    without either (the wheel speed, unfiltered, as Fig. 6a).
    """
    t_start = time.perf_counter()
    c = load_design_config(cfg)
    rep: dict = {"params": plants.get("params_name"), "config": {
        "rate_hz": c["rate_hz"], "delay_budget_s": c["delay_budget_s"],
        "suboptimality": c["suboptimality"], "discretization": c["discretization"],
        "include_sampling_delay": c["include_sampling_delay"]}}
    pn, pd = plants["pitch_nominal"]
    yn, yd = plants["yaw_nominal"]
    rep["poles"] = {
        "eq3_printed": _poles(printed.G_S_DEN), "eq29_printed": _poles(printed.G_PHI_DEN),
        "pitch_ours": _poles(np.ravel(pd)), "yaw_ours": _poles(np.ravel(yd)),
        "pitch_ours_tf": {"num": [float(x) for x in np.ravel(pn)],
                          "den": [float(x) for x in np.ravel(pd)]},
        "yaw_ours_tf": {"num": [float(x) for x in np.ravel(yn)],
                        "den": [float(x) for x in np.ravel(yd)]},
    }
    _say(progress, "design: ncfsyn on the printed plants")
    r_psi = ncfsyn(-printed.plant_psi(), printed.weight_psi(), factor=1.001)
    r_phi = ncfsyn(-printed.plant_phi(), printed.weight_phi(), factor=1.001)
    rep["gamma_min"] = {"psi_paper_weight": r_psi.gamma_min, "phi": r_phi.gamma_min}
    rep["b_max"] = {"psi_paper_weight": r_psi.b_max, "phi": r_phi.b_max}
    rep["printed"] = _printed_controllers()
    rep["paper_weight_at_ts"] = _paper_weight_at_ts(c)

    dpsi, dphi = balance_design(c), steering_design(c)
    rep["gamma_min"]["psi_delivered"] = dpsi.ncf.gamma_min
    rep["gamma_min"]["phi_delivered"] = dphi.ncf.gamma_min
    rep["b_max"]["psi_delivered"] = dpsi.b_max
    rep["b_max"]["phi_delivered"] = dphi.b_max

    gnum, gden = plants["pitch_grid"]
    ynum, yden = plants["yaw_grid"]
    P = int(np.atleast_2d(gden).shape[0])
    _say(progress, f"design: gap and nu-gap over {P} perturbed pitch plants (Section 3)")
    t0 = time.perf_counter()
    gs = gap_sweep(pn, pd, gnum, gden, exact=True, progress="pitch" if progress else None)
    i = int(np.argmax(gs["gap"]))
    grid = plants.get("grid") or {}
    rep["gap_sweep"] = {
        "plants": P, "max_gap": float(np.max(gs["gap"])), "max_nugap": float(np.max(gs["nugap"])),
        "paper": printed.GAP_PRINTED,
        "argmax": {k: float(np.asarray(v)[i]) for k, v in grid.items()},
        "winding_ok_all": bool(np.all(gs["winding_ok"])),
        "nominal": "our linearization at the nominal parameters of the set",
        "seconds": time.perf_counter() - t0,
    }
    _say(progress, f"  max gap {rep['gap_sweep']['max_gap']:.4f}, max nu-gap "
                   f"{rep['gap_sweep']['max_nugap']:.4f} ({rep['gap_sweep']['seconds']:.1f} s)")
    # like with like: margins of shaped loops against gaps between shaped plants (nu-gap)
    shaped = {}
    for key, W, num, den, nom, bref in (
            ("psi_paper_weight", printed.weight_psi(), gnum, gden, (pn, pd), r_psi.b_max),
            ("psi_delivered", dpsi.weight, gnum, gden, (pn, pd), dpsi.b_max),
            ("phi_paper_weight", printed.weight_phi(), ynum, yden, (yn, yd), r_phi.b_max),
            ("phi_delivered", dphi.weight, ynum, yden, (yn, yd), dphi.b_max)):
        wn, wd = to_tf(W)
        sn, sd = shape_coeffs(num, den, wn, wd)
        nn, nd = shape_coeffs(nom[0], nom[1], wn, wd)
        r = gap_sweep(nn[0], nd[0], sn, sd, exact=False)
        shaped[key] = {"max_nugap": float(np.max(r["nugap"])), "b_max": float(bref),
                       "guaranteed": bool(np.max(r["nugap"]) < bref)}
    ys = gap_sweep(yn, yd, ynum, yden, exact=False)
    rep["gap_sweep"]["shaped"] = shaped
    rep["gap_sweep"]["yaw_max_nugap"] = float(np.max(ys["nugap"]))
    _say(progress, "design: delivered controllers, ZOH plant + computation delay, all plants")
    delays = sorted({0.0, 0.5 * c["delay_budget_s"], c["delay_budget_s"]})
    rep["delivered"] = {"psi": _loop_report(dpsi, gnum, gden, delays, progress, grid),
                        "phi": _loop_report(dphi, ynum, yden, delays, progress, grid)}
    po = c["paper_outer_loops"]
    sets = {"cascade": (c["velocity"]["kp"], c["velocity"]["ki"], c["position"]["kp"],
                        speed_filter_tc_s, momentum_lever_m),
            "cascade_paper": (po["velocity"]["kp"], po["velocity"]["ki"], po["position"]["kp"],
                              0.0, 0.0)}
    if "pitch_modes" in plants:
        for key, (kv, ki, kpp, tc, lev) in sets.items():
            t0 = time.perf_counter()
            args = (dpsi.K_disc, kv, ki, kpp, delays)
            rep[key] = {
                "nominal": cascade_check(plants["pitch_modes_nominal"], *args, margins=True,
                                         speed_filter_tc_s=tc, momentum_lever_m=lev),
                "grid": cascade_check(plants["pitch_modes"], *args, margins=False,
                                      speed_filter_tc_s=tc, momentum_lever_m=lev),
            }
            rep[key]["grid"]["plants"] = P
            rep[key]["grid_to_period"] = cascade_check(
                plants["pitch_modes"], dpsi.K_disc, kv, ki, kpp, period_delays(c["rate_hz"]),
                margins=False, speed_filter_tc_s=tc, momentum_lever_m=lev)
            ok = all(v["all_stable"] for v in rep[key]["grid"].values() if isinstance(v, dict))
            _say(progress, f"  {key} (balance + velocity + position loops, C_v {kv:g} + {ki:g}/s, "
                           f"C_p {kpp:g}, speed filter {tc:g} s, speed v + {lev:g} m dpsi) on "
                           f"{P} plants "
                           f"({time.perf_counter() - t0:.1f} s): all stable {ok}; with delays "
                           f"up to one period: all stable "
                           f"{all(v['all_stable'] for v in rep[key]['grid_to_period'].values())}")
    vmax = c["varying_delay_max_s"]
    _say(progress, f"design: every delay sequence in [0, {vmax * 1e3:g}] ms (small gain), "
                   f"{P} plants")
    t0 = time.perf_counter()
    kv, ki, kpp, tc, lev = sets["cascade"]
    loops = {"psi": (dpsi.K_disc, gnum, gden), "phi": (dphi.K_disc, ynum, yden)}
    rep["varying_delay"] = {}
    for key, (K, num, den) in loops.items():
        A, B, C, D = ss_batch(num, den)
        rep["varying_delay"][key] = _varying(varying_delay_check(
            lambda t, A=A, B=B, C=C, D=D, K=K: closed_loop_matrix_batch(
                *zoh_delay_batch(A, B, C, D, K.dt, t), K), A.shape[1], 0.0, vmax, K.dt), grid)
    if "pitch_modes" in plants:
        A, B, C = plants["pitch_modes"]["position"]
        rep["varying_delay"]["cascade"] = _varying(varying_delay_check(
            lambda t: closed_loop_matrices(A, B, C, dpsi.K_disc, kv, ki, kpp, "position", t, tc,
                                           lev), A.shape[1], 0.0, vmax, dpsi.K_disc.dt), grid)
    _say(progress, "  " + ", ".join(
        f"{k}: {v['certified']}/{v['plants']} certified, worst {v['worst_bound']:.3f}"
        for k, v in rep["varying_delay"].items()) + f" ({time.perf_counter() - t0:.1f} s)")
    rep["outer"] = {"C_v": {"kp": c["velocity"]["kp"], "ki": c["velocity"]["ki"],
                            "paper": "0.0335 (s + 1)/s, Eq. (15)",
                            "paper_kp": po["velocity"]["kp"], "paper_ki": po["velocity"]["ki"]},
                    "C_p": {"kp": c["position"]["kp"], "paper": "0.09, Eq. (19)",
                            "paper_kp": po["position"]["kp"]},
                    "speed_filter_tc_s": float(speed_filter_tc_s),
                    "momentum_lever_m": float(momentum_lever_m)}
    rep["wall_s"] = time.perf_counter() - t_start
    return rep


# --- table -----------------------------------------------------------------------------------

def _fmt_poles(p) -> str:
    out = []
    for re, im in p:
        if abs(im) < 1e-9 * max(1.0, abs(re)):
            out.append(f"{re:.4g}")
        elif im > 0:
            out.append(f"{re:.4g}±{im:.4g}j")
    return ", ".join(out)


def _fmt_tf(d) -> str:
    def poly(c):
        n = len(c) - 1
        terms = []
        for k, x in enumerate(c):
            e = n - k
            if x == 0:
                continue
            s = "" if e == 0 else ("s" if e == 1 else f"s^{e}")
            terms.append(f"{x:.4g}{(' ' + s) if s else ''}")
        return " + ".join(terms).replace("+ -", "- ") or "0"
    return f"({poly(d['num'])}) / ({poly(d['den'])})"


def table_rows(rep: dict) -> list:
    """(quantity, paper, ours, note) rows of the report."""
    rows = []
    P, D = rep["printed"], rep["delivered"]
    gsw = rep["gap_sweep"]
    rows.append(("poles of Eq. (3) G_S", _fmt_poles(rep["poles"]["eq3_printed"]),
                 _fmt_poles(rep["poles"]["pitch_ours"]),
                 f"ours: linearization of twip_sim.model, params '{rep['params']}'"))
    rows.append(("poles of Eq. (29) G_phi", _fmt_poles(rep["poles"]["eq29_printed"]),
                 _fmt_poles(rep["poles"]["yaw_ours"]), "same"))
    rows.append(("gamma_min, W_psi G_S (Eq. 8, 3)", "1/0.4018 = 2.489 (implied)",
                 f"{rep['gamma_min']['psi_paper_weight']:.4f}", "two Riccati equations"))
    rows.append(("b_max, W_psi G_S", "0.4018", f"{rep['b_max']['psi_paper_weight']:.4f}",
                 "the printed 0.4018 is not the balance loop's"))
    rows.append(("gamma_min, W_phi G_phi (Eq. 30, 29)", "-", f"{rep['gamma_min']['phi']:.4f}", ""))
    rows.append(("b_max, W_phi G_phi", "(0.4018 printed for psi)", f"{rep['b_max']['phi']:.4f}",
                 "the printed margin belongs to the steering loop"))
    rows.append(("printed K_inf^psi (9) stabilizes W_psi G_S", "yes, b = 0.4018",
                 "no" if not P["psi"]["closed_loop_stable"] else "yes",
                 f"max Re(pole) {P['psi']['max_real_pole_negative_feedback']:+.1f} (neg. fb), "
                 f"{P['psi']['max_real_pole_positive_feedback']:+.1f} (pos. fb)"))
    rows.append(("printed K_inf^phi (31) on W_phi G_phi", "-",
                 ("stable" if P["phi"]["closed_loop_stable"] else "unstable")
                 + f", b = {P['phi']['b']:.4f}",
                 "negative feedback" if P["phi"]["stable_negative_feedback"] else "positive feedback"))
    pw = rep["paper_weight_at_ts"]
    rows.append(("psi loop with W_psi at Ts = 0.025 s", "balanced (Sec. 3)",
                 f"crossover {pw['crossover_rad_s']:.1f} rad/s, PM {pw['phase_margin_deg']:.1f} deg; "
                 + ", ".join(f"{k}: rho {v['spectral_radius']:.4f}" for k, v in pw.items()
                             if isinstance(v, dict)),
                 "rho >= 1: unstable discrete loop"))
    rows.append((f"max gap over {gsw['plants']} plants (f_bw, l, M grid)", f"{gsw['paper']:.3f}",
                 f"gap {gsw['max_gap']:.4f}, nu-gap {gsw['max_nugap']:.4f}",
                 "argmax " + ", ".join(f"{k}={v:g}" for k, v in gsw["argmax"].items())))
    for key, s in gsw["shaped"].items():
        rows.append((f"max nu-gap of shaped plants, {key}", "-",
                     f"{s['max_nugap']:.4f} vs b_max {s['b_max']:.4f}",
                     "robust stability guaranteed" if s["guaranteed"] else
                     "no guarantee from the gap (check the plants directly, below)"))
    for name, label in (("psi", "balance"), ("phi", "steering")):
        d = D[name]
        rows.append((f"our {label} weight W_{name}",
                     "200/(0.01 s + 1), Eq. (8)" if name == "psi" else "10/(0.01 s + 1), Eq. (30)",
                     d["weight_form"], "config/design.yaml"))
        rows.append((f"our K_inf^{name} (gamma = {d['gamma']:.4f})",
                     "Eq. (9)" if name == "psi" else "Eq. (31)", _fmt_tf(d["K_inf"]),
                     f"b_max {d['b_max']:.4f}; controller C = W K_inf, {d['controller_states']} states"
                     + (f"; ncfsyn's near-origin pole/zero pair: {d['origin_pair']}"
                        if d["origin_pair"] != "keep" else "")))
        cm = d["continuous"]
        rows.append((f"our {label} loop, continuous margins", "-",
                     f"b {cm['b']:.3f}, disk {cm['disk_margin']:.3f}, GM +{cm['gain_margin_up_db']:.1f}"
                     + (f"/{cm['gain_margin_low_db']:.1f}" if cm["gain_margin_low_db"] is not None else "")
                     + f" dB, PM {cm['phase_margin_deg']:.1f} deg, wc {cm['crossover_rad_s']:.1f} rad/s",
                     "on the printed plant"))
        dn = d["discrete_nominal"]
        rows.append((f"our {label} loop, discrete margins", "-",
                     f"b {dn['worst_margin']:.3f}, disk {dn['worst_disk_margin']:.3f}, "
                     f"GM +{dn['worst_gain_margin_db']:.1f} dB, PM {dn['worst_phase_margin_deg']:.1f} deg",
                     f"{d['rate_hz']:g} Hz, ZOH plant, delay 0..{d['delay_s'] * 1000:g} ms (worst)"))
        rows.append((f"our {label} loop on all {d['plants']} plants", "-",
                     ("all stable" if d["all_stable"] else f"{d['unstable_count']} unstable")
                     + f", worst b {d['worst_margin']:.3f}, disk {d['worst_disk_margin']:.3f}, "
                       f"GM +{d['worst_gain_margin_db']:.1f} dB, PM {d['worst_phase_margin_deg']:.1f} deg",
                     f"max spectral radius {d['max_spectral_radius']:.6f}; worst plant "
                     + ", ".join(f"{k}={v:g}" for k, v in d["worst_plant"].items())))
        by = d.get("by_delay")
        if by:
            rows.append((f"our {label} loop on all plants, delay 0..{by[-1]['delay_s'] * 1e3:g} ms",
                         "-", ("all stable" if all(x["all_stable"] for x in by) else
                               "UNSTABLE at " + ", ".join(f"{x['delay_s'] * 1e3:g}" for x in by
                                                          if not x["all_stable"]) + " ms")
                         + "; worst GM/PM at " + ", ".join(
                             f"{x['delay_s'] * 1e3:g} ms +{x['worst_gain_margin_db']:.1f} dB/"
                             f"{x['worst_phase_margin_deg']:.0f} deg" for x in by[::2]),
                         "up to one control period: every delay a realtime run applies"))
    o = rep["outer"]
    for key, label, (kv, ki, kpp, tc, lev) in (
            ("cascade_paper", "paper gains",
             (o["C_v"].get("paper_kp"), o["C_v"].get("paper_ki"), o["C_p"].get("paper_kp"), 0.0,
              0.0)),
            ("cascade", "delivered",
             (o["C_v"]["kp"], o["C_v"]["ki"], o["C_p"]["kp"], o.get("speed_filter_tc_s", 0.0),
              o.get("momentum_lever_m", 0.0)))):
        cas = rep.get(key)
        if kv is None:
            continue
        for lvl, paper, gains in (("velocity", "0.0335 (s + 1)/s, Eq. (15)",
                                   f"kp {kv:g}, ki {ki:g} 1/s" + (f", speed low-pass {tc:g} s"
                                                                  if tc else "")
                                   + (f", on v + {lev:g} m dpsi" if lev else "")),
                                  ("position", "0.09, Eq. (19)", f"kp {kpp:g}")):
            if cas is None:
                rows.append((f"{lvl} loop ({label})", paper, gains, "config/design.yaml"))
                continue
            n, g = cas["nominal"][lvl], cas["grid"][lvl]
            rows.append((f"{lvl} loop over our balance loop ({label})", paper,
                         f"{gains}: " + ("stable" if n["all_stable"] else "UNSTABLE")
                         + f", GM +{n['worst_gain_margin_db']:.1f} dB, "
                           f"PM {n['worst_phase_margin_deg']:.1f} deg"
                         + f", wc {n['crossover_rad_s_range'][1]:.2f} rad/s",
                         f"discrete, linear (no saturation), delay 0..{D['psi']['delay_s'] * 1000:g} ms; all "
                         f"{cas['grid']['plants']} plants: "
                         + ("stable" if g["all_stable"] else f"{g['unstable_count']} unstable")
                         + f", max spectral radius {g['max_spectral_radius']:.6f}"
                         + ("" if "grid_to_period" not in cas else
                            "; delay up to one period: " + (
                                "stable" if cas["grid_to_period"][lvl]["all_stable"] else
                                f"{cas['grid_to_period'][lvl]['unstable_count']} unstable"))))
    for key, label in (("psi", "balance loop"), ("phi", "steering loop"),
                       ("cascade", "delivered cascade")):
        v = rep.get("varying_delay", {}).get(key)
        if v is None:
            continue
        lo, hi = v["delay_range_s"]
        rows.append((f"our {label}, delay varying in {lo * 1e3:g}..{hi * 1e3:g} ms", "-",
                     ("stable for every delay sequence" if v["all_certified"] else
                      f"certified on {v['certified']} of {v['plants']} plants")
                     + f" (worst small-gain product {v['worst_bound']:.3f}, "
                     + ("< 1)" if v["all_certified"] else ">= 1: not proven)"),
                     f"all {v['plants']} plants, any delay from sample to sample (docs/design.md)"))
    rows.append(("report wall time", "-", f"{rep['wall_s']:.1f} s", "budget 60 s"))
    return rows


def format_table(rep: dict) -> str:
    rows = [("quantity", "paper", "ours", "note")] + table_rows(rep)
    widths = [min(max(len(r[i]) for r in rows), cap) for i, cap in enumerate((44, 30, 200, 80))]
    lines = []
    for j, r in enumerate(rows):
        lines.append(" | ".join(str(x).ljust(widths[i]) if i < 3 else str(x)
                                for i, x in enumerate(r)).rstrip())
        if j == 0:
            lines.append("-+-".join("-" * w for w in widths))
    return "\n".join(lines) + "\n"
