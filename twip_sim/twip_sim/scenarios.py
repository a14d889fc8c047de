"""Scenarios: pure descriptions of a run (duration, initial state, scripted hands, goals, pushes).

A Scenario holds no state and no simulator: the offline simulator (offline.py) and the ROS graph's
plant_sim node both ask it, at every sample time t_k, for the user's grip forces
(``hand_forces_at``), an external push (``push_at``) and whether a go-to goal is issued at this
sample (``goal_at_sample``), and configure the controllers with ``loops`` and ``intent_mode``.

Hand forces are piecewise linear between keyframes (t, F_l, F_r); pushes are rectangular pulses.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Optional

import numpy as np


@dataclasses.dataclass(frozen=True)
class Scenario:
    name: str
    duration_s: float
    description: str
    figure: str                       # the paper's figure it reproduces
    psi0_deg: float = 0.0             # initial IMU pitch (the paper's psi(0))
    loops: str = "position"           # cascade outer loops: position | velocity | balance
    intent_mode: str = "walk"         # walk | goto
    balance_point_deg: float = 1.0    # default balance point (issue 4 behaviour: 1 deg)
    hand_keyframes: tuple = ()        # ((t, F_l, F_r), ...), piecewise linear, 0 outside
    goal: Optional[tuple] = None      # (t, x, y, yaw) issued at the first sample t_k >= t
    pushes: tuple = ()                # ((t0, t1, force_n, height_m), ...)
    windows: dict = dataclasses.field(default_factory=dict)  # named analysis windows (t0, t1)
    holds_position: bool = False      # the robot is to stay put: P's Table 2 metrics are a hold
    #                                   error (otherwise they measure the distance travelled)

    def hand_forces_at(self, t: float) -> tuple:
        """(F_l, F_r) in N at time t (forward push positive)."""
        kf = self.hand_keyframes
        if not kf or t < kf[0][0] or t > kf[-1][0]:
            return 0.0, 0.0
        for (t0, l0, r0), (t1, l1, r1) in zip(kf, kf[1:]):
            if t0 <= t <= t1:
                a = (t - t0) / (t1 - t0) if t1 > t0 else 1.0
                return l0 + a * (l1 - l0), r0 + a * (r1 - r0)
        ts = [k[0] for k in kf]
        return (float(np.interp(t, ts, [k[1] for k in kf])),
                float(np.interp(t, ts, [k[2] for k in kf])))

    def push_at(self, t: float) -> tuple:
        """(force N, height m) of an external push at time t."""
        if not self.pushes:
            return 0.0, 0.0
        for t0, t1, f, h in self.pushes:
            if t0 <= t < t1:
                return float(f), float(h)
        return 0.0, 0.0

    def goal_at_sample(self, k: int, dt: float) -> Optional[tuple]:
        """(x, y, yaw) if the go-to goal is issued at sample k, else None."""
        if self.goal is None:
            return None
        k_goal = math.ceil(self.goal[0] / dt - 1e-9)
        return tuple(self.goal[1:]) if k == k_goal else None

    def n_samples(self, dt: float) -> int:
        return int(round(self.duration_s / dt)) + 1


_D45 = math.radians(45.0)

SCENARIOS = {
    "balance": Scenario(
        "balance", 15.0, "balance loop only, psi_ref = 0 (run with balance point 0 and 1 deg: "
        "the velocity drifts when they differ)", "Fig. 4", psi0_deg=-9.5, loops="balance"),
    "velocity": Scenario(
        "velocity", 30.0, "velocity loop, V_ref = 0: psi_ref finds the balance point",
        "Fig. 6", psi0_deg=-9.5, loops="velocity"),
    "position_hold": Scenario(
        "position_hold", 15.0, "position loop, P_ref = 0, from psi(0) = -9.5 deg (Table 2)",
        "Fig. 8, Table 2", psi0_deg=-9.5, loops="position", holds_position=True),
    "goto": Scenario(
        "goto", 60.0, "balanced, then at t = 10 s a target 1 m away at 45 deg forward-left",
        "Fig. 12", psi0_deg=1.0, intent_mode="goto",
        goal=(10.0, math.cos(_D45), math.sin(_D45), _D45), windows={"final": (50.0, 60.0)}),
    "push": Scenario(
        "push", 25.0, "holding position, a 30 N push for 0.2 s at handrail height at t = 5 s",
        "(issue 6: a push at handrail height)", psi0_deg=1.0, pushes=((5.0, 5.2, 30.0, 0.75),),
        holds_position=True),
    "walk_assist": Scenario(
        "walk_assist", 34.0, "push 15 N (walk), let go; twist -0.5 Nm with F_r < 2 N (turn right "
        "on the spot, 90 deg); walk again; let go (stop, hold)", "Fig. 14", psi0_deg=1.0,
        hand_keyframes=(
            (2.0, 0.0, 0.0), (3.0, 7.5, 7.5), (10.0, 7.5, 7.5),      # walk: F = 15 N
            (10.5, 0.0, 0.0), (12.0, 0.0, 0.0),                       # hands off: stop
            (12.5, 3.0, 0.5), (18.0, 3.0, 0.5), (18.5, 0.0, 0.0),     # T = -0.5 Nm, F = 0: 90 deg
            (19.0, 0.0, 0.0), (20.0, 7.5, 7.5), (25.0, 7.5, 7.5),     # walk again
            (25.0001, 0.0, 0.0), (34.0, 0.0, 0.0)),                   # let go at 25 s
        windows={"walk": (6.0, 10.0), "turn": (13.5, 17.5), "release": (25.0, 34.0),
                 "hold": (31.0, 34.0)}),
}


POSITION_NOTE = ("P's overshoot / MAE / RMSE are Table 2's hold metrics; this scenario moves "
                 "the robot, so they measure the distance travelled, not a hold error")


def position_note(name: str) -> Optional[str]:
    """The caveat a summary prints under P's Table 2 metrics when the run's scenario moves the
    robot (a walk gave "overshoot 5623 mm"), None when it holds position or is unknown (a bag
    without a scenario). ``interactive`` (plant_sim, no script) is a user walking it."""
    sc = SCENARIOS.get(name)
    if sc is None:
        return POSITION_NOTE if name == "interactive" else None
    return None if sc.holds_position else POSITION_NOTE


def get(name: str) -> Scenario:
    try:
        return SCENARIOS[name]
    except KeyError:
        raise ValueError(f"unknown scenario {name!r}; known: {sorted(SCENARIOS)}") from None
