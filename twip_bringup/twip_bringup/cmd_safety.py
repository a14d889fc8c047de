"""`twip safety`: the safety supervisor's state, and its requests, from the command line.

Why: arming, resetting after a stop and the e-stop are the supervisor's services
(std_srvs/Trigger under /safety_supervisor/); `ros2 service call` reaches them on a full ROS 2
install, but not on a pip install (no ros2cli), and it only says that the request was queued.
This command calls the service and then waits for the decision that carried the request out on
/safety/state, and prints what it did: the transition, the refusal and its reason, or that
nothing changed. Exit status: 0 done (or nothing to change), 1 refused or no answer in time.

  twip safety [state] [--follow]      the newest decision (--follow: each transition after it)
  twip safety arm | disarm | reset | estop | release-estop
"""
from __future__ import annotations

import re
import sys
import time
from typing import Optional

from twip_bringup import cli_types
from twip_msgs_py import contract

#: action -> the supervisor's request (twip_msgs_py.contract.SUPERVISOR_SERVICES)
SERVICES = {"arm": "arm", "disarm": "disarm", "reset": "reset", "estop": "estop",
            "release-estop": "release_estop"}
ACTIONS = ("state", *SERVICES)
#: action -> its name in a decision's ``requests`` (the e-stop latch is not a queued request)
REQUESTS = {"arm": "arm", "disarm": "disarm", "reset": "reset"}
SUPERVISOR = contract.SUPERVISOR_NODE
#: the supervisor's answer names the last sample it decided (nodes/supervisor.py _request)
_AFTER = re.compile(r"after sample (-?\d+)")


def add_parser(sub) -> None:
    p = sub.add_parser("safety", help="the safety supervisor's state; arm, disarm, reset, "
                       "e-stop (its services, with their outcome)",
                       description="The safety supervisor's newest decision (state, motors, "
                       "stop category, e-stops, walk command, input ages), or one of its "
                       "requests and what the supervisor did with it (the transition, or the "
                       "refusal and its reason). Exit status: 0 done or nothing to change, 1 "
                       "refused or no answer within --timeout.")
    p.add_argument("action", nargs="?", default="state", choices=ACTIONS,
                   help="state (default): print the newest decision; the others call the "
                        "supervisor's service and print the outcome")
    p.add_argument("--follow", action="store_true",
                   help="state only: go on printing each transition or refusal until Ctrl-C "
                        "(exit status 130); a silence of --timeout is said on stderr")
    p.add_argument("--timeout", type=cli_types.float_in(0.0, 3600.0, lo_open=True), default=5.0,
                   metavar="S",
                   help="wall seconds to wait for the supervisor and for the outcome "
                        "(default 5)")
    p.set_defaults(func=run)


# ---------------------------------------------------------------------- pure formatting
def _yes(v) -> str:
    return "yes" if v is True else "no"


def describe(d: dict) -> str:
    """A decision (``state_from_msg``'s dict) in three lines for a person."""
    cat = d.get("stop_category", -1)
    stop = "" if cat in (-1, None) else f", stop category {cat}"
    estops = [n for n, k in (("topic", "estop_topic"), ("service latch", "estop_latch"),
                             ("hardware", "estop_hardware")) if d.get(k) is True]
    return "\n".join([
        f"state: {d['state']} (motors {'on' if d.get('motors_enabled') else 'off'}, outer "
        f"loops {'on' if d.get('outer_loops_enabled') else 'off'}{stop}): {d.get('reason', '')}",
        f"sample {d.get('sample', '?')} (t = {d['stamp_ns'] * 1e-9:.3f} s); e-stop "
        f"{'asserted: ' + ', '.join(estops) if estops else 'released'}; hands on "
        f"{_yes(d.get('hands_on'))}; standstill {_yes(d.get('standstill'))}",
        f"walk command: {float(d.get('v_ff', 0.0)):.3f} m/s, "
        f"{float(d.get('yaw_rate_ff', 0.0)):.3f} rad/s; input ages: IMU "
        f"{_ms(d.get('imu_age_s'))}, encoders {_ms(d.get('encoder_age_s'))}, forces "
        f"{_ms(d.get('force_age_s'))}"])


def _ms(age) -> str:
    try:
        a = float(age)
    except (TypeError, ValueError):
        return "?"
    return "never" if a == float("inf") else f"{a * 1e3:.0f} ms"


def outcome(action: str, d: dict) -> tuple:
    """(text, exit status) of the decision that carried ``action`` out."""
    where = f"sample {d.get('sample', '?')}, t = {d['stamp_ns'] * 1e-9:.3f} s"
    if d.get("refused"):
        return f"{action}: {d['refused']} ({where})", 1
    if d.get("transitions"):
        return f"{action}: {d['transitions'].replace('->', ' -> ')} ({where})", 0
    if action == "estop":
        return f"{action}: asserted; state {d['state']}: {d.get('reason', '')} ({where})", 0
    if action == "release-estop":
        still = [n for n, k in (("/safety/estop", "estop_topic"),
                                ("the hardware input", "estop_hardware")) if d.get(k) is True]
        return (f"{action}: the service latch released" + (
            f", but {' and '.join(still)} still asserts the e-stop" if still else "") +
            f"; state {d['state']}" + (" until a reset" if d["state"] == "protective_stop"
                                       else "") + f" ({where})", 0)
    return f"{action}: no change; state {d['state']}: {d.get('reason', '')} ({where})", 0


def transition_line(d: dict) -> str:
    """One line for a decision that changed the state or refused a request (``--follow``)."""
    what = d["transitions"].replace("->", " -> ") if d.get("transitions") else d["refused"]
    return f"t = {d['stamp_ns'] * 1e-9:.3f} s (sample {d.get('sample', '?')}): {what}"


def after_sample(message: str) -> Optional[int]:
    """The last sample decided before the request (from the service's answer), if named."""
    m = _AFTER.search(message or "")
    return int(m.group(1)) if m else None


# ---------------------------------------------------------------------- the ROS side
def run(args) -> int:
    if args.follow and args.action != "state":
        raise cli_types.UsageError(f"--follow is for 'state', not {args.action!r}")
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions
    from std_srvs.srv import Trigger

    from twip_control.nodes.supervisor import state_from_msg
    from twip_msgs_py import convert as cv
    from twip_msgs_py.qos import qos_profile

    rclpy.init(args=[], signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("twip_safety")
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    decisions: list = []
    refused = []

    def on_state(msg):
        try:
            decisions.append(state_from_msg(msg))
        except cv.ContractError as e:  # counted and named, never taken as a decision
            refused.append(str(e))

    t = contract.topic("safety_state")
    qos = qos_profile(t)
    qos.depth = 200  # a lockstep graph decides ~100-250 samples/s: none lost while we are busy
    node.create_subscription(t.msg_class(), t.name, on_state, qos)

    def spin_until(cond, what: str, after: str = "") -> None:
        t_end = time.monotonic() + args.timeout
        while not cond():
            if time.monotonic() > t_end:
                bad = f" ({len(refused)} refused: {refused[-1]})" if refused else ""
                hint = after or (f"is the {SUPERVISOR} running, with samples flowing, in "
                                 "this ROS_DOMAIN_ID?")
                raise cli_types.RuntimeFailure(
                    f"no {what} within --timeout {args.timeout:g} s{bad}: {hint}")
            ex.spin_once(timeout_sec=0.02)

    try:
        if args.action == "state":
            spin_until(lambda: decisions, "decision on /safety/state")
            print(describe(decisions[-1]))
            sys.stdout.flush()
            last, quiet = time.monotonic(), False
            if args.follow:
                with cli_types.ctrl_c_flag() as interrupted:  # Ctrl-C ends it between spins
                    while not interrupted:
                        seen = len(decisions)
                        ex.spin_once(timeout_sec=0.1)
                        for d in decisions[seen:]:
                            if d.get("transitions") or d.get("refused"):
                                print(transition_line(d))
                                sys.stdout.flush()
                        if len(decisions) > seen:
                            last, quiet = time.monotonic(), False
                        elif not quiet and time.monotonic() - last > args.timeout:
                            quiet = True  # said once per silence: the supervisor or samples stopped
                            print(f"twip safety: no decision for {args.timeout:g} s (still "
                                  "following)", file=sys.stderr)
                        del decisions[:-1]
                raise KeyboardInterrupt  # exit status 130, as --follow's help says
            return 0
        # the decisions flowing first: the outcome must not be lost to a subscription that
        # matches after the request was decided
        spin_until(lambda: decisions, "decision on /safety/state")
        srv = contract.supervisor_service(SERVICES[args.action])
        cli = node.create_client(Trigger, srv)
        spin_until(cli.service_is_ready, f"service {srv}")
        fut = cli.call_async(Trigger.Request())
        spin_until(fut.done, f"answer from {srv}")
        answer = fut.result()
        if not answer.success:
            print(f"twip safety: {args.action}: {answer.message}", file=sys.stderr)
            return 1
        after = after_sample(answer.message)
        if after is None:
            raise cli_types.RuntimeFailure(f"the {SUPERVISOR}'s answer names no sample "
                                           f"({answer.message!r}): an older supervisor?")
        request = REQUESTS.get(args.action)

        def deciding(d) -> bool:  # the decision that took the request (or the latch)
            return d.get("sample", -1) > after and (
                request is None or request in str(d.get("requests", "")).split(","))
        spin_until(lambda: any(deciding(d) for d in decisions),
                   f"decision taking the {args.action} request on /safety/state",
                   "the request stays queued in the supervisor and acts on the next sample "
                   "it decides" if request else "")
        text, status = outcome(args.action, next(d for d in decisions if deciding(d)))
        print(text)
        return status
    finally:
        node.destroy_node()
        rclpy.shutdown()
