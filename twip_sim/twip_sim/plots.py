"""Paper-style figures (PNG, matplotlib Agg) of offline runs: one panel layout per scenario.

balance -> Fig. 4 (psi, v, V_psi for balance point 0 and 1 deg), velocity -> Fig. 6, position_hold
-> Fig. 8, goto -> Fig. 12, walk_assist -> Fig. 14. ``plot(results, path)`` takes one Result (or
several, overlaid / side by side for ``balance``).
"""
from __future__ import annotations

import math

import numpy as np

DEG = 180.0 / math.pi
# the speed the velocity loop regulates (cores/cascade.py): w = v + lambda dpsi
W_SERIES = ("w", "w (C_v input)", 1.0)
# panel: (title, [(record key, legend, scale)], y label)
PANELS = {
    "velocity": [
        ("(c) online psi_ref adjustment", [("psi_ref", "psi_ref", DEG)], "deg"),
        ("(d) psi response", [("psi", "psi (true)", DEG), ("psi_meas", "psi (IMU)", DEG)],
         "deg"),
        ("(e) control signal V_psi", [("v_psi", "V_psi", 1.0)], "V"),
        ("(f) velocity v", [("v", "v", 1.0), W_SERIES], "m/s"),
        ("(g) position p", [("p", "p", 1.0)], "m")],
    "position_hold": [
        ("(c) online V_ref adjustment", [("v_ref", "V_ref", 1.0)], "m/s"),
        ("(d) psi response", [("psi", "psi (true)", DEG), ("psi_ref", "psi_ref", DEG)], "deg"),
        ("(e) control signal V_psi", [("v_psi", "V_psi", 1.0)], "V"),
        ("(f) velocity v", [("v", "v", 1.0), W_SERIES], "m/s"),
        ("(g) position p", [("p", "p", 1.0)], "m"),
        ("(h) position p after 3 s, zoom", [("p", "p", 1e3)], "mm", 3.0)],
    "push": [
        ("psi response", [("psi", "psi (true)", DEG), ("psi_ref", "psi_ref", DEG)], "deg"),
        ("control signal V_psi", [("v_psi", "V_psi", 1.0)], "V"),
        ("velocity v", [("v", "v", 1.0)], "m/s"),
        ("position p", [("p", "p", 1.0)], "m")],
    "goto": [
        ("(a) psi response", [("psi", "psi", DEG)], "deg"),
        ("(b) velocity", [("v", "v", 1.0), ("v_ff", "speed command", 1.0)], "m/s"),
        ("(c) position", [("x", "x", 1.0), ("y", "y", 1.0)], "m"),
        ("(d) phi response", [("phi", "phi", DEG), ("phi_ref", "phi_ref", DEG)], "deg"),
        ("(e) motor voltage V_psi", [("v_psi", "V_psi", 1.0)], "V"),
        ("(f) motor voltage V_phi", [("v_phi", "V_phi", 1.0)], "V")],
    "walk_assist": [
        ("(a) psi response", [("psi", "psi", DEG)], "deg"),
        ("(b) phi response", [("phi", "phi", DEG)], "deg"),
        ("(c) force response", [("f_l", "F_l", 1.0), ("f_r", "F_r", 1.0),
                                ("force", "F (Eq. 32)", 1.0)], "N"),
        ("(d) torque response", [("torque", "T (Eq. 33)", 1.0)], "N m"),
        ("(e) velocity response", [("v", "v", 1.0), ("v_ff", "walk command", 1.0)], "m/s"),
        ("(f) position response", [("x", "x", 1.0), ("y", "y", 1.0)], "m"),
        ("(g) motor voltage V_psi", [("v_psi", "V_psi", 1.0)], "V"),
        ("(h) motor voltage V_phi", [("v_phi", "V_phi", 1.0)], "V")],
}
BALANCE = [("psi response", [("psi", "psi", DEG)], "deg"),
           ("velocity response", [("v", "v", 1.0)], "m/s"),
           ("control signal V_psi", [("v_psi", "V_psi", 1.0)], "V")]


def _panel(ax, r, title, series, unit, t_min=None):
    m = slice(None) if t_min is None else r.rec["t"] >= t_min
    for key, label, scale in series:
        if key not in r.rec:  # e.g. w in a record from before /cascade/state carried it
            continue
        ax.plot(r.rec["t"][m], r.rec[key][m] * scale, label=label, lw=1.0)
    ax.set_title(title, fontsize=9)
    ax.set_xlabel("t (s)", fontsize=8)
    ax.set_ylabel(unit, fontsize=8)
    ax.grid(True, alpha=0.3)
    ax.tick_params(labelsize=7)
    if len(series) > 1:
        ax.legend(fontsize=7)


def plot(results, path) -> str:
    """Write the scenario's figure to ``path`` (PNG); returns the path."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    results = results if isinstance(results, (list, tuple)) else [results]
    r0 = results[0]
    if r0.scenario == "balance":
        fig, axes = plt.subplots(3, len(results), figsize=(5 * len(results), 8), squeeze=False)
        for j, r in enumerate(results):
            for i, (title, series, unit) in enumerate(BALANCE):
                _panel(axes[i, j], r, f"{title}, balance point = {r.balance_point_deg:g} deg",
                       series, unit)
        name = "Fig. 4: balance loop with psi_ref = 0"
    else:
        panels = PANELS[r0.scenario]
        rows = math.ceil(len(panels) / 2)
        fig, axes = plt.subplots(rows, 2, figsize=(11, 2.6 * rows), squeeze=False)
        for ax, spec in zip(axes.flat, panels):
            _panel(ax, r0, *spec)
        for ax in list(axes.flat)[len(panels):]:
            ax.axis("off")
        fig_no = {"velocity": "Fig. 6", "position_hold": "Fig. 8", "goto": "Fig. 12",
                  "walk_assist": "Fig. 14", "push": "Push"}[r0.scenario]
        name = f"{fig_no}: {r0.scenario}"
    bp = "" if r0.scenario == "balance" else f", balance point {r0.balance_point_deg:g} deg"
    fig.suptitle(f"{name} (params {r0.params}, seed {r0.seed}{bp})", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return str(path)


def histogram(values: dict, path, title: str) -> str:
    """Histograms of sweep metrics: values = {label: 1-D array}. A non-finite value (a run that
    fell, or never settled) cannot be drawn: each panel says how many it shows of how many."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    n = len(values)
    fig, axes = plt.subplots(1, n, figsize=(4 * n, 3.2), squeeze=False)
    for ax, (label, v) in zip(axes.flat, values.items()):
        v = np.asarray(v, float)
        shown = v[np.isfinite(v)]
        ax.hist(shown, bins=40)
        ax.set_title(label + (f"\n{shown.size} of {v.size} runs shown ({v.size - shown.size} "
                              "fell or never settled)" if shown.size < v.size else ""),
                     fontsize=9)
        ax.set_ylabel("runs", fontsize=8)
        ax.grid(True, alpha=0.3)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return str(path)
