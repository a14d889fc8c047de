"""Plant parameters of the TWIP (Table 1 symbols, SI units) and the named parameter sets in config/.

A named set lives in ``config/plant_<name>.yaml`` as a ROS 2 parameter file
(``/**: {ros__parameters: {plant: {M: 13.0, ...}}}``), so the plant_sim node and the offline tools
read the very same numbers. ``paper`` (calibrated to Eq. 3 and Eq. 29, see docs/model.md) is the
default; ``table1`` is Table 1 as printed.

Every field may hold a numpy array (a batch of plants, shape (N,)); the model broadcasts.
"""
from __future__ import annotations

import dataclasses
import math
import pathlib
from typing import Any, Mapping

import numpy as np
import yaml

from twip_msgs_py.config_check import load_yaml

DEFAULT_SET = "paper"


@dataclasses.dataclass(frozen=True)
class PlantParams:
    """Physical parameters of one plant (or a batch: any field may be an array of shape (N,)).

    Symbols follow Table 1 of the paper. Yaw-channel effective parameters ``K_t_yaw``,
    ``K_e_yaw`` and ``f_bw_yaw`` exist because no single physical set reproduces both Eq. (3) and
    Eq. (29) (docs/model.md, "Calibration"); for a physically consistent plant they equal
    K_t, K_e and f_bw (``table1`` sets them so).
    """

    M: Any        # body ("cart") mass, kg
    m: Any        # mass of one wheel, kg
    l: Any        # distance wheel axle -> body centre of mass, m
    W: Any        # track width: distance between the wheel contact points, m
    r: Any        # wheel radius, m
    J_psi: Any    # body pitch inertia about its centre of mass, kg m^2
    J_phi: Any    # body yaw inertia about its own axis through the centre of mass, kg m^2
    #               (vertical when upright, passing over the axle centre)
    J_w: Any      # wheel spin inertia (each), kg m^2
    J_m: Any      # motor rotor inertia (motor side of the gear), kg m^2
    R: Any        # motor armature resistance, ohm
    L: Any        # motor armature inductance, H
    K_t: Any      # motor torque constant (motor side), N m / A
    K_e: Any      # motor back-EMF constant (motor side), V s / rad
    n1: Any       # gear ratio (motor turns per wheel turn)
    f_bw: Any     # viscous friction between wheel and body (gear output side), N m s / rad
    g: Any        # gravity, m / s^2
    h_handrail: Any  # handrail (grip sensor) height above the wheel axle, along the body axis, m
    d_handrail: Any  # half distance between the two grip force sensors, m (d of Eq. 33)
    J_roll: Any      # body roll inertia about its centre of mass, kg m^2 (not in Table 1)
    K_t_yaw: Any     # effective torque constant in the differential (yaw) channel, N m / A
    K_e_yaw: Any     # effective back-EMF constant in the differential (yaw) channel, V s / rad
    f_bw_yaw: Any    # effective wheel-body friction in the differential (yaw) channel, N m s / rad

    def replace(self, **kw) -> "PlantParams":
        """A copy with some fields changed (unknown names raise TypeError, like dataclasses)."""
        return dataclasses.replace(self, **kw)

    def as_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}

    def batch_size(self) -> int | None:
        """N if any field is an array of shape (N,), else None (all fields scalar)."""
        sizes = {np.shape(v)[0] for v in self.as_dict().values() if np.ndim(v) > 0}
        if len(sizes) > 1:
            raise ValueError(f"plant parameter arrays have different lengths: {sorted(sizes)}")
        return sizes.pop() if sizes else None

    def index(self, k: int) -> "PlantParams":
        """Plant k of a batch, as scalars."""
        return PlantParams(**{n: (float(np.asarray(v)[k]) if np.ndim(v) > 0 else v)
                              for n, v in self.as_dict().items()})

    @staticmethod
    def stack(plants: "list[PlantParams]") -> "PlantParams":
        """One batched PlantParams from a list of scalar ones."""
        names = [f.name for f in dataclasses.fields(PlantParams)]
        return PlantParams(**{n: np.array([float(getattr(p, n)) for p in plants]) for n in names})


FIELDS = tuple(f.name for f in dataclasses.fields(PlantParams))
# Zero is physical for these (a frictionless plant); everything else must be > 0.
_MAY_BE_ZERO = {"f_bw", "f_bw_yaw", "J_m", "J_w", "m", "J_roll", "d_handrail", "h_handrail"}


def _config_dir() -> pathlib.Path:
    from twip_msgs_py.paths import config_dir
    return config_dir()


def available_param_sets(config_dir: pathlib.Path | None = None) -> list[str]:
    """Names of the parameter sets: the <name> of every config/plant_<name>.yaml."""
    d = pathlib.Path(config_dir) if config_dir else _config_dir()
    return sorted(p.stem[len("plant_"):] for p in d.glob("plant_*.yaml"))


def validate(values: Mapping[str, Any], source: str = "plant parameters") -> dict:
    """Checked float dict: every field present, no unknown key, finite, positive (or >= 0)."""
    unknown = sorted(set(values) - set(FIELDS))
    if unknown:
        raise ValueError(f"{source}: unknown plant parameter key(s) {unknown}; "
                         f"known: {list(FIELDS)}")
    missing = [k for k in FIELDS if k not in values]
    if missing:
        raise ValueError(f"{source}: missing plant parameter key(s) {missing}")
    out = {}
    for k in FIELDS:
        v = values[k]
        if isinstance(v, bool):
            raise ValueError(f"{source}: plant parameter {k}={v!r} is not a number")
        try:
            x = float(v)
        except (TypeError, ValueError):
            raise ValueError(f"{source}: plant parameter {k}={v!r} is not a number") from None
        if not math.isfinite(x):
            raise ValueError(f"{source}: plant parameter {k}={v!r} is not finite")
        if x < 0 or (x == 0 and k not in _MAY_BE_ZERO):
            need = ">= 0" if k in _MAY_BE_ZERO else "> 0"
            raise ValueError(f"{source}: plant parameter {k}={v!r} must be {need}")
        out[k] = x
    return out


def read_param_file(path: pathlib.Path) -> dict:
    """The raw ``plant:`` mapping of a ROS 2 parameter file (``/**`` or any node-name key)."""
    doc = load_yaml(path)
    if not isinstance(doc, dict) or not doc:
        raise ValueError(f"{path}: not a ROS 2 parameter file (expected '/**: ros__parameters:')")
    for node_key, body in doc.items():
        rp = body.get("ros__parameters") if isinstance(body, dict) else None
        if isinstance(rp, dict) and isinstance(rp.get("plant"), dict):
            return dict(rp["plant"])
    raise ValueError(f"{path}: no '<node>: ros__parameters: plant:' mapping found")


def load_plant_params(name: str = DEFAULT_SET, overrides: Mapping[str, Any] | None = None,
                      config_dir: pathlib.Path | None = None) -> PlantParams:
    """The named parameter set from config/plant_<name>.yaml, with optional overrides applied."""
    d = pathlib.Path(config_dir) if config_dir else _config_dir()
    path = d / f"plant_{name}.yaml"
    if not path.is_file():
        raise ValueError(f"unknown plant parameter set {name!r}; available: "
                         f"{available_param_sets(d)} (files plant_<name>.yaml in {d})")
    values = read_param_file(path)
    if overrides:
        unknown = sorted(set(overrides) - set(FIELDS))
        if unknown:
            raise ValueError(f"override: unknown plant parameter key(s) {unknown}; "
                             f"known: {list(FIELDS)}")
        values.update(overrides)
    return PlantParams(**validate(values, source=str(path)))


def param_file_text(p: PlantParams, header: str = "") -> str:
    """A ROS 2 parameter file holding ``p`` (used by calibration to write config/plant_paper.yaml)."""
    body = {"/**": {"ros__parameters": {"plant": {k: float(v) for k, v in p.as_dict().items()}}}}
    lines = "".join(f"# {h}\n" if h else "#\n" for h in header.splitlines())
    return lines + yaml.safe_dump(body, sort_keys=False)


# Eq. (3) counts the wheel-body friction once for both motors (docs/model.md, "Calibration"): the
# paper's f_bw is the lumped value, our per-motor f_bw is that value times this share.
PAPER_FRICTION_SHARE = 0.5


def batch(p: PlantParams, n: int, **arrays) -> PlantParams:
    """A batch of n copies of p (every field an array of shape (n,)), with some fields replaced."""
    full = {k: np.full(n, float(v)) if np.ndim(v) == 0 else np.asarray(v, float)
            for k, v in p.as_dict().items()}
    full.update({k: np.broadcast_to(np.asarray(v, float), (n,)).copy() for k, v in arrays.items()})
    return PlantParams(**full)


def section3_grid(nominal: PlantParams, f_bw_paper=(0.0, 3.0), l=(0.2, 0.4), M=(13.0, 15.0),
                  sections: int = 10):
    """The perturbed plants of Section 3: (batched PlantParams, axes dict), (sections+1)^3 plants.

    ``f_bw_paper`` is in the paper's (lumped, Eq. 3) units and is mapped to our per-motor
    friction with PAPER_FRICTION_SHARE; the yaw-mode friction f_bw_yaw scales with it (same
    physical friction). Plant k = (i, j, q) in C order over (f_bw, l, M): k = (i * n + j) * n + q.
    Pass the ranges from config (the defaults are Section 3's).
    """
    n = sections + 1
    fa = np.linspace(*map(float, f_bw_paper), n)
    la = np.linspace(*map(float, l), n)
    Ma = np.linspace(*map(float, M), n)
    F, Lg, Mg = (a.ravel() for a in np.meshgrid(fa, la, Ma, indexing="ij"))
    f_motor = F * PAPER_FRICTION_SHARE
    f0 = float(nominal.f_bw)
    f_yaw = (f_motor * (float(nominal.f_bw_yaw) / f0) if f0 > 0
             else np.full(F.shape, float(nominal.f_bw_yaw)))
    grid = batch(nominal, F.size, f_bw=f_motor, f_bw_yaw=f_yaw, l=Lg, M=Mg)
    return grid, {"f_bw_paper": fa, "l": la, "M": Ma}
