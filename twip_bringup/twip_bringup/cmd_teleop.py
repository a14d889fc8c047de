"""`twip teleop`: the user's hands on the handrail, from the keyboard (simulation input).

Publishes the left and right grip forces (geometry_msgs/WrenchStamped, force.x in N, forward
positive) on the contract's ``hands_left`` / ``hands_right`` topics at a steady rate, so the
simulated handrail sensors, the force driver and the intent node run exactly as on the robot.

Keys (a plain terminal or tmux; termios cbreak mode, no curses):
  Up / w / k      push harder with both hands (+step N each)
  Down / s / j    push less (-step; negative = pull: the FSRs sense compression only, as
                  the paper's [38] do, so a pull reads 0 N and does not walk the robot
                  backwards, while it still pulls on the simulated body)
  Left / a / h    more force on the right grip: F_r - F_l += step  (T = (F_r - F_l) d, Eq. 33)
  Right / d / l   more force on the left grip:  F_r - F_l -= step
  space           let go (both forces 0)
  e               e-stop: assert /safety/estop (a level: the supervisor's controlled stop,
                  category 2); pressing it again, or holding it, keeps it asserted
  r               release the e-stop (then `twip safety reset` leaves the stop)
  q / Ctrl-C      quit (publishes a final let-go first; an asserted e-stop stays asserted)
The status line shows F_l, F_r, their sum F (Eq. 32 before its 2 N dead zone), F_r - F_l and
E-STOP while asserted ("no supervisor!" when nothing subscribes, so the press reached nobody).
The e-stop is published on a change, and while asserted at the steady rate too: the topic is
volatile (a `ros2 topic pub` of it must match), so a supervisor that starts, restarts or
matches after the press hears the level within a period (published once, it never did). A
release is published once. It is one level per topic: a release here clears /safety/estop
whoever asserted it (the supervisor's ~/estop service is a separate latch).

Why a steady rate rather than on key press: the plant simulator holds the latest force, and a
steady stream makes a dead operator station visible (watchdogs see the stream stop).
"""
from __future__ import annotations

import dataclasses
import os
import select
import sys
import termios
import time
import tty

ARROWS = {"A": "up", "B": "down", "C": "right", "D": "left"}
KEYS = {"w": "up", "k": "up", "s": "down", "j": "down", "a": "left", "h": "left",
        "d": "right", "l": "right", " ": "release", "q": "quit", "Q": "quit", "\x03": "quit",
        "\x04": "quit", "e": "estop", "r": "estop_release"}


def decode_keys(buf: str) -> tuple[list[str], str]:
    """Actions in ``buf`` and the unfinished rest (an escape sequence cut between reads).

    Arrows arrive as ESC [ A..D (normal mode) or ESC O A..D (application mode, e.g. tmux).
    """
    out, i = [], 0
    while i < len(buf):
        c = buf[i]
        if c == "\x1b":
            if i + 1 >= len(buf) or (buf[i + 1] in "[O" and i + 2 >= len(buf)):
                break  # incomplete: wait for the rest
            if buf[i + 1] in "[O":
                j = i + 2
                while j < len(buf) and not buf[j].isalpha() and buf[j] != "~":
                    j += 1
                if j >= len(buf):
                    break
                if buf[j] in ARROWS:
                    out.append(ARROWS[buf[j]])
                i = j + 1
                continue
            i += 1  # lone ESC followed by something else: ignore the ESC
            continue
        if c in KEYS:
            out.append(KEYS[c])
        i += 1
    return out, buf[i:]


@dataclasses.dataclass
class HandForces:
    """The two grip forces, driven by actions; both kept within +-max_force (N)."""

    step: float = 1.0
    max_force: float = 40.0
    push: float = 0.0  # mean of the two forces
    diff: float = 0.0  # F_r - F_l

    def __post_init__(self):
        if not self.step > 0:
            raise ValueError(f"--step must be > 0 N, got {self.step}")
        if not self.max_force > 0:
            raise ValueError(f"--max-force must be > 0 N, got {self.max_force}")

    @property
    def left(self) -> float:
        return self.push - self.diff / 2

    @property
    def right(self) -> float:
        return self.push + self.diff / 2

    def apply(self, action: str) -> None:
        push, diff = self.push, self.diff
        if action == "up":
            push += self.step
        elif action == "down":
            push -= self.step
        elif action == "left":
            diff += self.step
        elif action == "right":
            diff -= self.step
        elif action == "release":
            push = diff = 0.0
        else:
            return
        if max(abs(push - diff / 2), abs(push + diff / 2)) <= self.max_force + 1e-9:
            self.push, self.diff = push, diff

    def status(self, estop: bool = False, heard: bool = True) -> str:
        total = self.left + self.right
        flag = ("E-STOP  " + ("" if heard else "(no supervisor!)  ")) if estop else ""
        return (f"F_l {self.left:+6.1f} N  F_r {self.right:+6.1f} N  |  F {total:+6.1f} N  "
                f"F_r-F_l {self.diff:+6.1f} N  {flag}"
                "[arrows/wasd, space=let go, e=e-stop, r=release, q=quit]")


def add_parser(sub):
    from twip_bringup import cli_types as T
    import argparse
    doc = __doc__ or ""
    keys = doc[doc.find("Keys"):doc.find("Why a steady rate")].rstrip()  # the key table above
    p = sub.add_parser("teleop", help="keyboard handrail forces for an interactive graph",
                       description="The user's hands on the handrail, from the keyboard: "
                       "grip forces on /sim/hands/left and right for a running `interactive` "
                       "graph.", epilog=keys or None,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--rate", type=T.float_in(0.5, 1000.0), default=20.0,
                   help="publish rate, Hz, in [0.5, 1000] (default 20)")
    p.add_argument("--step", type=T.positive_float, default=1.0,
                   help="force change per key press, N, > 0 (default 1)")
    p.add_argument("--max-force", type=T.positive_float, default=40.0,
                   help="limit per grip, N, > 0 and within the contract's force limit "
                        "(default 40)")
    p.add_argument("--sim-time", action="store_true",
                   help="stamp with the graph's /clock (use_sim_time) instead of wall time")
    p.set_defaults(func=run)


def run(args) -> int:
    from twip_msgs_py.convert import FORCE_LIMIT
    if args.max_force > FORCE_LIMIT:  # the force driver would refuse every such message
        print(f"twip teleop: --max-force {args.max_force:g}: above the contract's force limit "
              f"{FORCE_LIMIT:g} N", file=sys.stderr)
        return 2
    if args.step > args.max_force:  # no key press could change anything
        print(f"twip teleop: --step {args.step:g} is larger than --max-force {args.max_force:g}",
              file=sys.stderr)
        return 2
    try:
        hands = HandForces(step=args.step, max_force=args.max_force)
    except ValueError as e:
        print(f"twip teleop: {e}", file=sys.stderr)
        return 2
    fd = sys.stdin.fileno()
    if not os.isatty(fd):
        print("twip teleop: stdin is not a terminal (run it in a terminal or tmux pane; "
              "scripts can publish with `ros2 topic pub`, see docs/recording.md)",
              file=sys.stderr)
        return 2

    import rclpy
    from geometry_msgs.msg import WrenchStamped
    from rclpy.parameter import Parameter
    from rclpy.signals import SignalHandlerOptions
    from std_msgs.msg import Bool

    from twip_msgs_py import contract
    from twip_msgs_py.qos import qos_profile

    rclpy.init(args=[], signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("teleop", parameter_overrides=[
        Parameter("use_sim_time", Parameter.Type.BOOL, bool(args.sim_time))])
    sides = [(contract.topic("hands_left"), lambda: hands.left),
             (contract.topic("hands_right"), lambda: hands.right)]
    pubs = [(node.create_publisher(WrenchStamped, t.name, qos_profile(t)), t.frame_id, f)
            for t, f in sides]
    te = contract.topic("estop")
    pub_estop = node.create_publisher(Bool, te.name, qos_profile(te))
    estop = False

    def publish():
        stamp = node.get_clock().now().to_msg()
        for pub, frame, force in pubs:
            m = WrenchStamped()
            m.header.stamp, m.header.frame_id = stamp, frame
            m.wrench.force.x = float(force())
            pub.publish(m)

    old = termios.tcgetattr(fd)
    # keys one by one, no echo; Ctrl-C still raises SIGINT; TCSANOW keeps keys typed during
    # start-up (the default TCSAFLUSH would drop them)
    tty.setcbreak(fd, termios.TCSANOW)
    out = sys.stdout
    period, pending = 1.0 / args.rate, ""
    next_t = time.monotonic()
    try:
        out.write(hands.status())
        out.flush()
        while True:
            now = time.monotonic()
            if now >= next_t:
                publish()
                if estop:  # the level again while asserted: a supervisor that (re)starts or
                    pub_estop.publish(Bool(data=True))  # matches late hears it (volatile QoS)
                next_t += period
                if next_t < now:  # fell behind (suspended terminal): do not burst
                    next_t = now + period
            r, _, _ = select.select([fd], [], [], max(0.0, next_t - time.monotonic()))
            if not r:
                continue
            data = os.read(fd, 64)
            if not data:
                break  # terminal closed
            actions, pending = decode_keys(pending + data.decode(errors="ignore"))
            quit_ = "quit" in actions
            if quit_:
                actions = actions[:actions.index("quit")]
            for a in actions:
                if a in ("estop", "estop_release") and estop != (a == "estop"):
                    estop = a == "estop"
                    pub_estop.publish(Bool(data=estop))
                hands.apply(a)
            if quit_:
                break
            out.write("\r\x1b[K" + hands.status(estop, pub_estop.get_subscription_count() > 0))
            out.flush()
    except KeyboardInterrupt:
        pass
    finally:
        termios.tcsetattr(fd, termios.TCSADRAIN, old)
        hands.apply("release")
        publish()
        for pub in [p for p, _, _ in pubs] + [pub_estop]:
            pub.wait_for_all_acked(rclpy.duration.Duration(seconds=1.0))
        out.write("\r\x1b[K" + hands.status(estop) + "\n")
        if estop:
            out.write(f"e-stop still asserted on {te.name}: release it (r in a new teleop) "
                      "before `twip safety reset`\n")
        out.flush()
        node.destroy_node()
        rclpy.shutdown()
    return 0
