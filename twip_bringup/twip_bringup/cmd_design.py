"""`twip design`: reproduce the paper's robust design (Sections 3, 5) and verify ours.

Glue between helper B's plant model (twip_sim: linearized pitch/yaw channels of a named
parameter set) and the design toolkit (twip_control.design, which never imports twip_sim).
``design_report(params_name)`` is what `twip bench` times.
"""
from __future__ import annotations

import json
import sys
import time

import numpy as np

from twip_bringup import cli_types as T


def _limit_blas_threads():
    """Small matrices in long loops: BLAS threading only adds contention (8x slower here)."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # optional: correct results either way
        return None
    import scipy.linalg  # noqa: F401  (load the BLAS scipy uses before limiting it)
    return threadpool_limits(1)


def sweep_plants(params_name: str, cfg: dict, friction: str = "lumped") -> dict:
    """Nominal and 11^3 perturbed pitch/yaw channel coefficients for the named parameter set.

    The grid varies f_bw, l and M (Section 3), built by helper B's ``params.section3_grid``: the
    paper's f_bw in [0, 3] is the lumped friction of Eq. (3) and maps to our per-motor friction
    with PAPER_FRICTION_SHARE (docs/model.md); the yaw-mode friction scales with it.
    friction="per_motor" instead runs our per-motor f_bw itself over [0, 3] (twice the friction:
    a harsher set, used in docs/design.md to show the delivered loops survive it too).
    """
    from twip_control.design.sweep import grid
    from twip_sim import model, params

    p0 = params.load_plant_params(params_name)
    sw = cfg["sweep"]
    g = grid(sw)
    if friction == "lumped":
        pb, _ = params.section3_grid(p0, f_bw_paper=sw["f_bw"], l=sw["l"], M=sw["M"],
                                     sections=sw["sections"])
    elif friction == "per_motor":
        ratio = (float(p0.f_bw_yaw) / float(p0.f_bw)) if float(p0.f_bw) > 0 else 1.0
        pb = p0.replace(f_bw=g["f_bw"], l=g["l"], M=g["M"], f_bw_yaw=g["f_bw"] * ratio)
    else:
        raise ValueError(f"friction must be 'lumped' or 'per_motor', got {friction!r}")
    pn, pd = model.pitch_channel_coeffs(p0)
    yn, yd = model.yaw_channel_coeffs(p0)
    grid_models = pitch_mode_models(pb)
    return {
        "pitch_modes": grid_models,
        "pitch_modes_nominal": pitch_mode_models(p0),
        "params_name": params_name,
        "friction": friction,
        "pitch_nominal": (np.ravel(pn), np.ravel(pd)),
        "yaw_nominal": (np.ravel(yn), np.ravel(yd)),
        "pitch_grid": model.pitch_channel_coeffs(pb),
        "yaw_grid": model.yaw_channel_coeffs(pb),
        "grid": {"f_bw_paper" if friction == "lumped" else "f_bw": g["f_bw"], "l": g["l"],
                 "M": g["M"]},
    }


def pitch_mode_models(p) -> dict:
    """Pitch-mode state space of twip_sim's linearization for the cascade check (batched).

    States [s, psi, v, dpsi, i_c] with i_l = i_r = i_c and x = s (the Section 5 mixer gives V_l = V_r =
    V_psi / 2, so the differential mode stays at rest), input V_psi, outputs [psi, v, p]. The
    velocity-level model drops the path length s (nothing feeds it back there).
    Returns {"position": (A, B, C), "velocity": (...), "balance": (...)}.
    """
    from twip_sim import model

    A, B = model.jacobians(p)
    if A.ndim == 2:
        A, B = A[None], B[None]
    ix = {n: i for i, n in enumerate(model.STATE_NAMES)}
    n_full = A.shape[-1]
    keep = ["s", "psi", "v", "dpsi"]
    T = np.zeros((n_full, 5))
    for j, name in enumerate(keep):
        T[ix[name], j] = 1.0
    T[ix["i_l"], 4] = T[ix["i_r"], 4] = 1.0
    T[ix["x"], 0] = 1.0                               # heading 0: x moves with the path length s
    Tl = np.linalg.pinv(T)
    Ar = Tl @ A @ T
    resid = np.max(np.abs(A @ T - T @ Ar))
    if resid > 1e-6 * max(1.0, np.max(np.abs(A))):
        raise ValueError(f"pitch mode is not invariant under the linearization (residual {resid:g})")
    Br = Tl @ B @ np.array([[0.5], [0.5]])
    C = np.zeros((3, 5))
    C[0, 1] = C[1, 2] = C[2, 0] = 1.0                 # psi, v, p = s
    P = Ar.shape[0]
    Cb = np.broadcast_to(C, (P, 3, 5)).copy()
    sub = [1, 2, 3, 4]                                # without s
    As, Bs, Cs = Ar[:, sub][:, :, sub], Br[:, sub], Cb[:, :, sub].copy()
    Cs[:, 2, :] = 0.0
    return {"position": (Ar, Br, Cb), "velocity": (As, Bs, Cs), "balance": (As, Bs, Cs)}


def design_report(params_name: str = "paper", cfg=None, progress: bool = False,
                  friction: str = "lumped") -> dict:
    """The full report dict (see docs/design.md, "JSON keys"), 11^3 sweep included."""
    from twip_control.design.config import load_design_config
    from twip_control.design.report import build_report

    t0 = time.perf_counter()
    limiter = _limit_blas_threads()
    try:
        c = load_design_config(cfg)
        plants = sweep_plants(params_name, c, friction)
        from twip_control.cores.config import load_control_config
        casc = load_control_config()["cascade"]
        rep = build_report(plants, c, progress=progress,
                           speed_filter_tc_s=float(casc["velocity"]["speed_filter_tc_s"]),
                           momentum_lever_m=float(casc["momentum_lever_m"]))
        rep["gap_sweep"]["friction"] = friction
    finally:
        if limiter is not None:
            limiter.unregister() if hasattr(limiter, "unregister") else limiter.restore_original_limits()
    rep["wall_s"] = time.perf_counter() - t0
    return rep


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, (np.bool_,)):
        return bool(x)
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (np.floating, float)):
        v = float(x)
        return v if np.isfinite(v) else (None if np.isnan(v) else ("inf" if v > 0 else "-inf"))
    return x


def add_parser(sub):
    p = sub.add_parser("design", help="robust design report: paper vs ours, 11^3 plant sweep")
    p.add_argument("--params", type=T.param_set, default="paper",
                   help="plant parameter set (config/plant_<name>.yaml): paper (default) or table1")
    p.add_argument("--json", action="store_true", help="print the report as JSON (docs/design.md)")
    p.add_argument("--friction", choices=("lumped", "per_motor"), default="lumped",
                   help="how Section 3's f_bw range maps to the model (docs/design.md)")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.set_defaults(func=run)


def run(args) -> int:
    try:
        rep = design_report(args.params, progress=not args.quiet, friction=args.friction)
    except (ValueError, FileNotFoundError) as e:
        print(f"twip design: {e}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(_jsonable(rep), indent=2))
    else:
        from twip_control.design.report import format_table
        print(format_table(rep), end="")
    d = rep["delivered"]
    print(f"design: params {rep['params']}, {rep['gap_sweep']['plants']} plants, max gap "
          f"{rep['gap_sweep']['max_gap']:.4f} (paper 0.180); delivered psi all stable "
          f"{d['psi']['all_stable']} (worst b {d['psi']['worst_margin']:.3f}), phi all stable "
          f"{d['phi']['all_stable']} (worst b {d['phi']['worst_margin']:.3f}); "
          f"{rep['wall_s']:.1f} s", file=sys.stderr)
    return 0
