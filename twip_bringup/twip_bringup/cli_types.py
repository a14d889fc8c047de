"""argparse value types shared by every `twip` subcommand: bad values are refused at parse time.

Why one module: the same option means the same range everywhere (a seed is a seed in `sim`,
`sweep` and `launch`), and a refusal always reads the same way. Each type raises
argparse.ArgumentTypeError, so argparse prints ``twip CMD: error: argument --opt: <value>: <why>``
and exits with status 2 before any work starts.

Exit statuses of every subcommand (docs/running.md, "Exit status"):
- 2: the input was refused before any work (an option value, an unknown name, a missing input
  path, an output path that cannot be written, a configuration error);
- 1: the work ran and failed (a node died, a bag could not be read, a target was not met);
- 130: interrupted (Ctrl-C).

Output paths are checked up front (``output_file``, ``output_dir``): the nearest existing folder
on the way must be a writable folder; ``prepare_outputs`` (called by cli.main after parsing)
then creates missing parent folders and says so on stderr, so hours of computation never end in
"No such file or directory".
"""
from __future__ import annotations

import argparse
import contextlib
import math
import os
import pathlib
import signal
import sys
from typing import Callable, Iterator, Optional

SEED_MAX = 2**31 - 1  # plant_sim's seed parameter range (twip_sim.nodes.plant_sim SPECS)


@contextlib.contextmanager
def ctrl_c_flag() -> Iterator[list]:
    """A list that Ctrl-C (SIGINT) appends to instead of raising KeyboardInterrupt, for a loop
    around rclpy's ``spin_once`` to test between two spins; the previous handler is back on exit.
    Raised inside ``spin_once``, the KeyboardInterrupt can land in rclpy's conversion of a
    message for a callback and arrive as pybind11's "Unable to convert call argument" (exit
    status 1, not 130)."""
    seen: list = []
    old = signal.signal(signal.SIGINT, lambda *_: seen.append(True))
    try:
        yield seen
    finally:
        signal.signal(signal.SIGINT, old)


class UsageError(ValueError):
    """Input refused before any work (exit status 2); the text names the offending value."""


class RuntimeFailure(RuntimeError):
    """The work ran and failed (exit status 1); the text says what failed."""


def _bounds_text(lo, hi, lo_open, hi_open) -> str:
    def num(v):
        return str(v) if isinstance(v, int) else f"{v:g}"
    parts = []
    if lo is not None:
        parts.append(f"{'>' if lo_open else '>='} {num(lo)}")
    if hi is not None:
        parts.append(f"{'<' if hi_open else '<='} {num(hi)}")
    return " and ".join(parts)


def int_in(lo: Optional[int] = None, hi: Optional[int] = None) -> Callable[[str], int]:
    """An integer in [lo, hi] (either bound optional)."""
    def conv(text: str) -> int:
        try:
            v = int(text, 10)
        except (TypeError, ValueError):
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if (lo is not None and v < lo) or (hi is not None and v > hi):
            raise argparse.ArgumentTypeError(
                f"{v} is out of range: must be {_bounds_text(lo, hi, False, False)}")
        return v
    conv.__name__ = "integer"
    return conv


def float_in(lo: Optional[float] = None, hi: Optional[float] = None, lo_open: bool = False,
             hi_open: bool = False) -> Callable[[str], float]:
    """A finite float in the range (closed bounds unless ``*_open``); nan and inf refused."""
    def conv(text: str) -> float:
        try:
            v = float(text)
        except (TypeError, ValueError):
            raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
        if not math.isfinite(v):
            raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
        if (lo is not None and (v < lo or (lo_open and v == lo))) or \
                (hi is not None and (v > hi or (hi_open and v == hi))):
            raise argparse.ArgumentTypeError(
                f"{text} is out of range: must be {_bounds_text(lo, hi, lo_open, hi_open)}")
        return v
    conv.__name__ = "number"
    return conv


seed = int_in(0, SEED_MAX)
positive_int = int_in(1)
positive_float = float_in(0.0, lo_open=True)
nonneg_float = float_in(0.0)
finite_float = float_in()


DURATION_MAX_S = 1e7  # plant_sim's duration_s parameter range (twip_sim.nodes.plant_sim SPECS)
MIN_RUN_SAMPLES = 2  # the fewest samples the run metrics take (twip launch's summary)


def min_run_duration_s() -> float:
    """The shortest run length plant_sim turns into MIN_RUN_SAMPLES samples: one control period
    (n = round(duration / dt) + 1, twip_sim.scenarios.Scenario.n_samples; dt from
    config/design.yaml design.rate_hz)."""
    from twip_msgs_py.node_tools import design_rate_hz
    return (MIN_RUN_SAMPLES - 1) / design_rate_hz()


def run_duration(text: str) -> float:
    """A graph run's length in simulated s: 0 (the scenario's; interactive: until stopped) or
    at least min_run_duration_s(), so the run ends with samples enough for its metrics."""
    v = float_in(0.0, DURATION_MAX_S)(text)
    if v == 0.0:
        return v
    try:
        lo = min_run_duration_s()
    except (OSError, ValueError) as e:  # a broken config/design.yaml: say so, exit 2
        raise argparse.ArgumentTypeError(f"{text}: cannot check the minimum run length: {e}") \
            from None
    if v < lo - 1e-12:
        raise argparse.ArgumentTypeError(
            f"{text} is too short: a run needs at least {MIN_RUN_SAMPLES} samples, i.e. "
            f">= {lo:g} s (one control period at design.rate_hz {1.0 / lo:g} Hz), or 0 for "
            "the scenario's length")
    return v


run_duration.__name__ = "duration"


def balance_point_deg(text: str) -> float:
    """A balance point (deg) inside twip_sim's fall angle: beyond it the robot lies on the floor
    (twip_sim.sweep counts such a run as fallen), so no controller result means anything."""
    from twip_sim.sweep import FALL_DEG
    return float_in(-FALL_DEG, FALL_DEG, lo_open=True, hi_open=True)(text)


def set_item(text: str) -> str:
    """``--set KEY=VALUE`` (twip_sim.offline.parse_sets reads VALUE as YAML): refuses a VALUE
    that is not YAML or a non-finite number, and writes a number YAML 1.1 would read as a
    string (``5e-3``, ``1e9``: no dot) so that it reads as the number it is. The KEY=VALUE
    shape and the key are checked by parse_sets, which names the key."""
    import yaml
    key, sep, raw = text.partition("=")
    if not sep:
        return text
    try:
        v = yaml.safe_load(raw)
    except yaml.YAMLError as e:
        raise argparse.ArgumentTypeError(
            f"{text!r}: VALUE {raw!r} is not YAML ({getattr(e, 'problem', None) or e})") from None
    if isinstance(v, str):
        try:
            v = float(raw)
        except ValueError:
            return text  # a word (true/false/mode names are YAML already)
        if math.isfinite(v):
            return f"{key}={v!r}"
    if isinstance(v, float) and not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"{text!r}: {raw.strip()} is not a finite number")
    return text


def param_set(text: str) -> str:
    """--params NAME: a plant parameter set of config/ (config/plant_NAME.yaml)."""
    from twip_sim.params import available_param_sets
    try:
        names = available_param_sets()
    except OSError:  # no config/ folder: the command says so itself
        return text
    if text not in names:
        raise argparse.ArgumentTypeError(f"{text!r}: unknown plant parameter set; one of "
                                         f"{names} (config/plant_NAME.yaml)")
    return text


def _writable_folder_on_the_way(p: pathlib.Path) -> Optional[str]:
    """Why files under folder ``p`` (existing or not) cannot be written, or None if they can."""
    q = p
    while not q.exists():
        if q.is_symlink():  # a dangling symlink
            return f"{q} is a broken symbolic link"
        q = q.parent
    if not q.is_dir():
        return f"{q} is not a folder"
    if not os.access(q, os.W_OK | os.X_OK):
        return f"folder {q} is not writable" if q == p else \
            f"cannot create {p}: folder {q} is not writable"
    return None


def _path_errors(check: Callable[[str], str]) -> Callable[[str], str]:
    """A path check whose OSError (a name too long, an I/O error) or RuntimeError (``~user``
    without that user) is refused as the option's value, not raised as a traceback."""
    def checked(text: str):
        try:
            return check(text)
        except (OSError, RuntimeError) as e:
            shown = text if len(text) <= 80 else text[:77] + "..."
            raise argparse.ArgumentTypeError(
                f"{shown}: {getattr(e, 'strerror', None) or e}") from None
    checked.__name__, checked.__doc__ = check.__name__, check.__doc__
    return checked


class OutputPath(str):
    """A checked output path; ``kind`` is 'file' or 'dir'. cli.main creates what is missing."""
    kind = "file"


class OutputDir(OutputPath):
    kind = "dir"


@_path_errors
def output_file(text: str) -> OutputPath:
    """A file to write: not a folder; its folder exists or can be created, and is writable."""
    if not text:
        raise argparse.ArgumentTypeError("empty path")
    p = pathlib.Path(text).expanduser()
    if p.is_dir():
        raise argparse.ArgumentTypeError(f"{text}: is a folder, expected a file name")
    if p.is_symlink() and not p.exists():
        raise argparse.ArgumentTypeError(f"{text}: is a broken symbolic link")
    if p.exists() and not os.access(p, os.W_OK):
        raise argparse.ArgumentTypeError(f"{text}: file is not writable")
    why = _writable_folder_on_the_way(p.parent if str(p.parent) else pathlib.Path("."))
    if why:
        raise argparse.ArgumentTypeError(f"{text}: {why}")
    return OutputPath(str(p))


def image_file(text: str) -> OutputPath:
    """output_file whose suffix is an image format matplotlib writes (it would otherwise fail
    after the computation, or append '.png' to a name without suffix, so the printed path
    would be wrong)."""
    p = output_file(text)
    from matplotlib.backend_bases import FigureCanvasBase
    formats = sorted(FigureCanvasBase.get_supported_filetypes())
    suffix = pathlib.Path(p).suffix.lower().lstrip(".")
    if suffix not in formats:
        raise argparse.ArgumentTypeError(
            f"{text}: expected an image file name ending in .png (or ." + ", .".join(
                f for f in formats if f != "png") + ")")
    return p


def optional_image_file(text: str):
    """image_file, or '' for none."""
    return "" if text == "" else image_file(text)


@_path_errors
def output_dir(text: str) -> OutputDir:
    """A folder to write into: an existing writable folder, or one that can be created."""
    if not text:
        raise argparse.ArgumentTypeError("empty path")
    p = pathlib.Path(text).expanduser()
    why = _writable_folder_on_the_way(p)
    if why:
        raise argparse.ArgumentTypeError(f"{text}: {why}")
    return OutputDir(str(p))


@_path_errors
def existing_path(text: str) -> str:
    """An input file or folder that exists (a bag: its folder or .mcap file)."""
    if not text:
        raise argparse.ArgumentTypeError("empty path")
    if not pathlib.Path(text).expanduser().exists():
        raise argparse.ArgumentTypeError(f"{text}: no such file or folder")
    return text


@_path_errors
def bag_path(text: str) -> str:
    """A bag: its folder, its .mcap file, or the run folder of `twip launch --record DIR` /
    `make demo` (which holds the bag in DIR/bag)."""
    text = existing_path(text)
    p = pathlib.Path(text).expanduser()
    if p.is_dir() and not any(p.glob("*.mcap")) and not (p / "metadata.yaml").exists() \
            and (p / "bag").is_dir():
        return str(p / "bag")
    return text


def prepare_outputs(args: argparse.Namespace, prog: str, log=None) -> list:
    """Create the missing folders of the parsed OutputPath values and say so; the created
    folders in order. Called once by cli.main after parsing, before the command runs."""
    log = log or (lambda msg: print(msg, file=sys.stderr))
    made = []
    for name, v in sorted(vars(args).items()):
        for item in (v if isinstance(v, list) else [v]):
            if not isinstance(item, OutputPath):
                continue
            opt = f"--{name.replace('_', '-')} {item}"
            folder = pathlib.Path(item) if item.kind == "dir" else pathlib.Path(item).parent
            if not folder.exists():
                try:
                    folder.mkdir(parents=True, exist_ok=True)
                except OSError as e:
                    raise UsageError(f"{opt}: cannot create folder {folder}: "
                                     f"{e.strerror or e}") from None
                made.append(folder)
                log(f"{prog}: created folder {folder} for {opt}")
            why = _probe_write(pathlib.Path(item), item.kind)
            if why:
                raise UsageError(f"{opt}: cannot write: {why}")
    return made


def _probe_write(p: pathlib.Path, kind: str) -> Optional[str]:
    """Try the write now (os.access says yes to root everywhere, /proc included): create and
    remove a file where the output goes; an existing file is opened for appending, untouched."""
    import tempfile
    try:
        if kind == "dir":
            fd, tmp = tempfile.mkstemp(dir=p, prefix=".twip-write-check-")
            os.close(fd)
            os.unlink(tmp)
        elif p.exists():
            with open(p, "ab"):
                pass
        else:
            with open(p, "xb"):
                pass
            p.unlink()
    except OSError as e:
        return f"{e.filename or p}: {e.strerror or e}"
    return None
