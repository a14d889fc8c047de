"""The ``twip`` command line. Each subcommand lives in its own module and registers itself here.

A subcommand module provides ``add_parser(subparsers)`` that adds its parser and sets
``func=run`` where ``run(args) -> int`` is the exit status.
"""
from __future__ import annotations

import argparse
import importlib
import os
import re
import sys

# module paths of the subcommands, in the order `twip --help` lists them
SUBCOMMANDS = [
    "twip_bringup.cmd_design",
    "twip_bringup.cmd_topics",
    "twip_bringup.cmd_bag",
    "twip_bringup.cmd_teleop",
    "twip_bringup.cmd_safety",
    "twip_bringup.cmd_replay",
    "twip_bringup.cmd_analyze",
    "twip_bringup.cmd_launch",
    "twip_bringup.cmd_sim",
    "twip_bringup.cmd_sweep",
    "twip_bringup.cmd_bench",
    "twip_bringup.cmd_devices",
]


class Parser(argparse.ArgumentParser):
    """argparse reads a value that starts with "-" as an option unless it looks like -1 or -1.5,
    so ``--balance-point -1e1``, ``-inf`` or ``-nan`` gave "expected one argument" instead of the
    option's own check of the value. This parser (and the subcommands' parsers, which argparse
    makes of the same class) takes those for numbers too. It sets argparse's matcher attribute,
    which is not public API (Python 3.13 widened the same matcher to any "-" and a digit); no
    option of ours looks like a negative number, so none is shadowed."""

    NEGATIVE_NUMBER = re.compile(
        r"^-(\d+\.?\d*|\.\d+)(e[-+]?\d+)?$|^-(inf|infinity|nan)$", re.IGNORECASE)

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = self.NEGATIVE_NUMBER


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(
        prog="twip", description="Walk-assist TWIP robot: design, simulate, launch, analyze.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for mod in SUBCOMMANDS:
        importlib.import_module(mod).add_parser(sub)
    return parser


def _stdout_closed() -> bool:
    """Whether stdout is a pipe whose reader has gone (poll reports an error on it)."""
    import select
    try:
        p = select.poll()
        p.register(sys.stdout.fileno(), select.POLLOUT)
        return any(ev & select.POLLERR for _, ev in p.poll(0))
    except (OSError, ValueError):
        return False


def main(argv=None) -> int:
    """Parse, create the missing output folders, run; the exit status follows
    twip_bringup.cli_types (2: input refused, 1: runtime failure, 130: interrupted)."""
    from twip_bringup import cli_types
    # DDS discovery stays on this machine unless the user opted in (see docs/deployment.md).
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    args = build_parser().parse_args(argv)
    prog = f"twip {args.command}"
    import signal
    if signal.getsignal(signal.SIGTERM) is signal.SIG_DFL:
        # SIGTERM (timeout, systemd, kill) ends a command as Ctrl-C does: its cleanups run (a
        # recovered copy of a truncated bag in the temp folder was left behind otherwise)
        signal.signal(signal.SIGTERM, signal.default_int_handler)
    try:
        check = getattr(args, "check", None)  # a subcommand's checks across options: before
        if check is not None:                 # any folder is created or work is announced
            check(args)
        cli_types.prepare_outputs(args, prog)
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError as e:
        if not _stdout_closed():  # a pipe of the work itself (a socket, a child): a failure
            print(f"{prog}: failed: {e} (TWIP_DEBUG=1 shows the traceback)", file=sys.stderr)
            return 1
        # `twip topics | head`: the reader has what it wanted. Python flushes stdout again
        # at exit; point it at /dev/null so that is quiet too
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except cli_types.UsageError as e:  # says all there is to say: no traceback hint
        print(f"{prog}: error: {e}", file=sys.stderr)
        return 2
    except (FileNotFoundError, ValueError) as e:
        # configuration and input errors: one clear line naming the offending value
        if os.environ.get("TWIP_DEBUG"):
            raise
        print(f"{prog}: error: {e} (TWIP_DEBUG=1 shows the traceback)", file=sys.stderr)
        return 2
    except (cli_types.RuntimeFailure, OSError) as e:
        # the work ran and failed (a write refused by the disk, a device gone): say what
        if os.environ.get("TWIP_DEBUG"):
            raise
        print(f"{prog}: failed: {e} (TWIP_DEBUG=1 shows the traceback)", file=sys.stderr)
        return 1

if __name__ == "__main__":
    sys.exit(main())
