"""`twip replay BAG [--topics ...] [--rate R] [--timing receive|stamp]`: republish a recording.

Publishes the recorded (serialized) messages with their original timing, e.g. the recorded
``/sim/hands/*`` of an interactive run into a live ``interactive`` graph, which then reproduces
the run. Timing:
- ``receive`` (default, as ``ros2 bag play``): the bag's log times, i.e. when the recorder got
  each message on the wall clock.
- ``stamp``: the header stamps (``/clock``: its time), i.e. the simulation timeline. Use this for
  bags of lockstep runs, which were recorded faster than real time. A message of a type
  without a stamp (the e-stop levels, std_msgs/Bool) goes at the stamp of the message recorded
  before it, with a note naming the topics.
``--rate R`` plays R times faster. Each topic is published with its contract QoS (or, for a
topic outside the contract, the QoS the bag recorded as offered). A footer-less bag is read
through a recovered copy and left as it is (``twip bag reindex`` repairs it in place).

Time bases (``--timing stamp``): a bag can hold stamps of different clocks, e.g. wall-clock
``/sim/hands/*`` from ``twip teleop`` without ``--sim-time`` among the simulation's stamps, or
readiness /diagnostics stamped 0 in a wall-clock bag; scheduled on one timeline, replay would
wait decades between them. Sorted by stamp, two consecutive stamps more than
``time_base_gap_ns`` apart (100 x the recorded wall duration of the replayed messages, at least
1 h, at most 1 day: a lockstep run goes at most some tens of times faster than real time, and no
run lasts a day) start another time base. Messages stamped exactly 0 that form a time base of
their own (no time set) are skipped with a warning; any other second time base is refused
(exit 2) naming each base's stamp range and topics, unless ``--skip-other-time-bases`` keeps
the one with the most messages (the others are skipped with a warning).
"""
from __future__ import annotations

import collections
import sys
import time

MATCH_SETTLE_S = 0.25  # after our side matched, before the first message (see run())
#: history kept per reliable topic for a subscriber that matches us late (see _late_match_depth)
LATE_MATCH_DEPTH_MAX = 1000
#: how long replay waits, after the last message, for its reliable subscribers to acknowledge
#: everything before it exits (its writer, and with it what a late-matching reader still needs,
#: goes away with the process)
ACK_WAIT_S = 10.0


def message_time(msg) -> int | None:
    """The simulation time of a decoded message (header stamp, or a Clock's time), ns; None
    for a message type without one (std_msgs/Bool: the e-stop levels)."""
    st = getattr(getattr(msg, "header", None), "stamp", None)
    if st is None:
        st = getattr(msg, "clock", None)
    if st is None:
        return None
    return int(st.sec) * 1_000_000_000 + int(st.nanosec)


def schedule(times_ns, rate: float) -> list:
    """Offsets (s, from the first message) at which to publish messages with these times."""
    if not rate > 0:
        raise ValueError(f"--rate must be > 0, got {rate}")
    if not len(times_ns):
        return []
    t0 = min(times_ns)
    return [(t - t0) / 1e9 / rate for t in times_ns]


TIME_BASE_GAP_MIN_S = 3600.0
TIME_BASE_GAP_MAX_S = 86400.0
TIME_BASE_GAP_FACTOR = 100.0
WALL_CLOCK_FROM_S = 946684800  # 2000-01-01: a stamp after this is taken for wall-clock time


def time_base_gap_ns(log_span_ns: int) -> int:
    """The largest gap between consecutive stamps of one time base (module docstring)."""
    s = min(TIME_BASE_GAP_MAX_S, max(TIME_BASE_GAP_MIN_S, TIME_BASE_GAP_FACTOR * log_span_ns / 1e9))
    return int(s * 1e9)


def time_bases(pairs, gap_ns: int) -> list:
    """(message, stamp) pairs sorted by stamp, split where two consecutive stamps are more than
    ``gap_ns`` apart: a list of lists, earliest first."""
    out = []
    for p in pairs:
        if not out or p[1] - out[-1][-1][1] > gap_ns:
            out.append([])
        out[-1].append(p)
    return out


def _describe_base(base) -> str:
    import datetime
    lo, hi = base[0][1], base[-1][1]
    if hi == 0:
        when = "stamped 0 (no time set)"
    else:
        when = f"stamps {lo / 1e9:.3f} .. {hi / 1e9:.3f} s"
        if lo / 1e9 > WALL_CLOCK_FROM_S:
            utc = datetime.datetime.fromtimestamp(lo / 1e9, datetime.timezone.utc)
            when += f" (wall clock, from {utc:%Y-%m-%d %H:%M:%S} UTC)"
    return f"{when}: {_topic_counts(base)}"


def _topic_counts(base) -> str:
    """'topic (n), ...' of a time base's messages."""
    counts = collections.Counter(bm.topic for bm, _ in base)
    return ", ".join(f"{t} ({n})" for t, n in sorted(counts.items()))


def one_time_base(pairs, skip_others: bool = False, warn=None) -> list:
    """The (message, stamp) pairs of one time base (module docstring), sorted by stamp.

    Messages stamped 0 that form a base of their own are left out with a warning; another time
    base raises ValueError naming every base (``skip_others``: keep the largest, warn)."""
    warn = warn or (lambda text: print(f"twip replay: warning: {text}", file=sys.stderr))
    pairs = sorted(pairs, key=lambda p: p[1])
    if not pairs:
        return pairs
    logs = [bm.log_time for bm, _ in pairs]
    gap = time_base_gap_ns(max(logs) - min(logs))
    bases = time_bases(pairs, gap)
    if len(bases) == 1:
        return pairs
    timed = [b for b in bases if b[-1][1] != 0]  # (only the first base can be all 0)
    if len(timed) > 1 and not skip_others:
        lines = "\n".join(f"  {_describe_base(b)}" for b in bases)
        raise ValueError(
            f"--timing stamp: the stamps form {len(bases)} time bases (consecutive stamps more "
            f"than {gap / 1e9:g} s apart); on one timeline replay would wait "
            f"{(timed[1][0][1] - timed[0][-1][1]) / 1e9:.6g} s between them:\n{lines}\n"
            "replay one time base with --topics, keep the largest with "
            "--skip-other-time-bases, or use --timing receive")
    keep = max(timed, key=len) if timed else bases[0]
    for b in bases:
        if b is keep:
            continue
        if b[-1][1] == 0:
            warn(f"--timing stamp: skipping {len(b)} message(s) stamped 0 (no time set, e.g. "
                 f"readiness reports before the run) on {_topic_counts(b)}: the other stamps start "
                 f"{keep[0][1] / 1e9:.6g} s later")
        else:
            warn(f"--timing stamp: --skip-other-time-bases: skipping {len(b)} message(s) of "
                 f"another time base, {_describe_base(b)}")
    return keep


def add_parser(sub):
    from twip_bringup import cli_types as T
    p = sub.add_parser("replay", help="republish recorded topics with their original timing")
    p.add_argument("bag", type=T.bag_path, help="bag folder, .mcap file or twip run folder")
    p.add_argument("--topics", nargs="+", metavar="TOPIC",
                   help="contract keys (hands_left; `twip topics` lists them) or topic names "
                        "(/sim/hands/left); default: every topic")
    p.add_argument("--rate", type=T.float_in(1e-3, 1e3), default=1.0,
                   help="speed factor, 0.001..1000 (default 1)")
    p.add_argument("--timing", choices=["receive", "stamp"], default="receive",
                   help="receive: the bag's log times (default); stamp: header stamps")
    p.add_argument("--wait-for-subscribers", type=T.nonneg_float, default=0.0, metavar="S",
                   help="wait up to S seconds until every replayed topic has a subscriber")
    p.add_argument("--skip-other-time-bases", action="store_true",
                   help="--timing stamp: when the stamps form several time bases (e.g. "
                        "wall-clock stamps among sim-time ones), replay only the one with the "
                        "most messages instead of refusing (exit 2)")
    p.set_defaults(func=run, check=check)


def _resolve(bag_topics: dict, wanted) -> list:
    """Topic names of ``wanted``: contract keys (hands_left), topic names (/sim/hands/left) or
    topic names without the leading slash (goal_pose); ValueError lists what the bag has, with
    the keys."""
    from twip_msgs_py import contract
    if not wanted:
        return sorted(bag_topics)
    out = []
    for w in wanted:
        if w in contract.TOPICS:
            name = contract.TOPICS[w].name
        elif w in bag_topics or "/" + w not in bag_topics:
            name = w
        else:
            name = "/" + w
        if name not in bag_topics:
            key = {t.name: k for k, t in contract.TOPICS.items()}
            have = ", ".join(f"{n} ({key[n]})" if n in key else n for n in sorted(bag_topics))
            raise ValueError(f"--topics: {w!r} is not in the bag; give a contract key or a "
                             f"topic name of it: {have or 'no topics'}")
        if name not in out:
            out.append(name)
    return out


def _nothing_to_replay(names, pairs, counts, wanted) -> list:
    """Warnings for the selected topics without a message; the first says that the selection
    holds none at all (then replay exits 1), else one per empty topic named by --topics."""
    got = collections.Counter(bm.topic for bm, _ in pairs)
    empty = [n for n in names if not got[n]]
    if not pairs:
        which = f"--topics {' '.join(wanted)} ({', '.join(names)})" if wanted else \
            "the bag"
        why = [f"{n}: {counts.get(n, 0)} recorded" for n in names][:8]
        return [f"{which}: no message to replay ({'; '.join(why) or 'no topics'}); "
                "nothing was published"]
    if wanted:
        return [f"{n}: no message in the bag, nothing will be published there" for n in empty]
    return []


def _qos(name: str, channel):
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    import yaml

    from twip_msgs_py import contract
    from twip_msgs_py.qos import qos_profile
    for t in contract.TOPICS.values():
        if t.name == name:
            return qos_profile(t)
    offered = yaml.safe_load(channel.metadata.get("offered_qos_profiles", "") or "[]") or []
    if not offered:
        return QoSProfile(depth=10)
    o = offered[0]
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=max(1, int(o.get("depth", 10))),
        reliability=ReliabilityPolicy.BEST_EFFORT if o.get("reliability") == "best_effort"
        else ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if o.get("durability") == "transient_local"
        else DurabilityPolicy.VOLATILE)


def _late_match_depth(qos, n_messages: int):
    """The QoS with a writer history deep enough that a late-matching reliable subscriber
    loses nothing.

    DDS matching is not symmetric: a subscriber may learn of our writer hundreds of ms after we
    learnt of it (longer under load, up to a participant announcement period when its first
    announcements were missed). Until then it drops what it gets; the reliable protocol resends
    what is still in the writer's history once it matches, but a KEEP_LAST history of the
    contract's depth (10) has by then overwritten the first messages. A deeper history (only
    this publisher's: depth is not part of QoS matching) keeps them; they then arrive late, in
    one burst, and the rest on time. Bounded, so a long bag does not reserve a huge history."""
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    if qos.reliability != ReliabilityPolicy.RELIABLE:
        return qos  # best effort: nothing is resent anyway
    if qos.durability != DurabilityPolicy.VOLATILE:
        return qos  # transient local: the depth is what a late joiner gets (the last value)
    return QoSProfile(history=qos.history,
                      depth=max(qos.depth, min(n_messages, LATE_MATCH_DEPTH_MAX)),
                      reliability=qos.reliability, durability=qos.durability)


def _stamped(reader, names):
    """(message, stamp ns) pairs for --timing stamp; None (reported) if some message cannot be
    decoded: replaying the rest would silently leave it out."""
    from rclpy.serialization import deserialize_message

    from twip_bringup.bag.reader import msg_class
    pairs, bad, first = [], {}, {}
    unstamped = collections.Counter()
    for bm in reader.messages(names):  # in log order
        try:
            m = deserialize_message(bm.data, msg_class(bm.msg_type))
        except Exception as e:  # noqa: BLE001 - whatever the reason, it has no usable stamp
            bad[bm.topic] = bad.get(bm.topic, 0) + 1
            first.setdefault(bm.topic, f"log time {bm.log_time / 1e9:.6f} s: {e}")
            continue
        t = message_time(m)
        if t is None:
            unstamped[bm.topic] += 1
        pairs.append((bm, t))
    if unstamped:
        # a type without a stamp (the e-stop levels, std_msgs/Bool) goes at the stamp of the
        # message logged before it (the first stamp, if it came first): the bag of every
        # e-stop fault run was refused ("Bool has no header stamp")
        which = ", ".join(f"{t} ({n})" for t, n in sorted(unstamped.items()))
        stamps = [t for _, t in pairs if t is not None]
        if not stamps:  # nothing to place them by: they would all go out at one instant
            raise ValueError(f"--timing stamp: {which}: message(s) of a type without a stamp "
                             "and no stamped topic selected to place them by; use --timing "
                             "receive, or select a stamped topic too")
        last = stamps[0]
        for i, (bm, t) in enumerate(pairs):
            if t is None:
                pairs[i] = (bm, last)
            else:
                last = t
        print(f"twip replay: note: --timing stamp: {which}: message(s) of a type without a "
              "stamp, placed at the stamp of the message recorded before each", file=sys.stderr)
    for t, n in sorted(bad.items()):
        print(f"twip replay: {t}: {n} message(s) cannot be decoded, so they have no stamp for "
              f"--timing stamp (first: {first[t]}); --timing receive republishes them as "
              "recorded", file=sys.stderr)
    return None if bad else pairs


def check(args) -> None:
    """Checks across options, run by cli.main before any work."""
    from twip_bringup.cli_types import UsageError
    if args.skip_other_time_bases and args.timing != "stamp":
        raise UsageError("--skip-other-time-bases needs --timing stamp (receive times are one "
                           "time base)")


def run(args) -> int:
    from twip_bringup.bag.reader import BagReader, msg_class
    try:
        r = BagReader(args.bag)
    except (FileNotFoundError, ValueError) as e:  # a bag that cannot be read: a runtime failure
        print(f"twip replay: {e}", file=sys.stderr)
        return 1
    try:
        names = _resolve(r.topics, args.topics)
        if args.timing == "stamp":
            pairs = _stamped(r, names)
            if pairs is None:
                return 1
            pairs = one_time_base(pairs, getattr(args, "skip_other_time_bases", False))
        else:
            pairs = [(bm, bm.log_time) for bm in r.messages(names)]
        pairs.sort(key=lambda p: p[1])
        offsets = schedule([t for _, t in pairs], args.rate)
    except (ValueError, KeyError) as e:  # a topic not in the bag, --timing stamp without stamps
        print(f"twip replay: {e}", file=sys.stderr)
        return 2
    warnings = _nothing_to_replay(names, pairs, r.counts, args.topics)
    for w in warnings:
        print(f"twip replay: {'error' if not pairs else 'warning'}: {w}", file=sys.stderr)
    if not pairs:  # the selection holds no message: say so, not "0 messages" and success
        return 1

    import rclpy
    from rclpy.signals import SignalHandlerOptions
    rclpy.init(args=[], signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("replay")
    channels = {c.topic: c for c in r.channels.values()}
    per_topic = collections.Counter(bm.topic for bm, _ in pairs)
    pubs = {n: node.create_publisher(msg_class(r.topics[n]), n,
                                     _late_match_depth(_qos(n, channels[n]), per_topic[n]))
            for n in names}
    try:
        if args.wait_for_subscribers > 0:
            t_end = time.monotonic() + args.wait_for_subscribers
            while time.monotonic() < t_end and \
                    any(p.get_subscription_count() == 0 for p in pubs.values()):
                time.sleep(0.02)
            alone = sorted(n for n, p in pubs.items() if p.get_subscription_count() == 0)
            if alone:  # what is published there now reaches nobody: say so
                print(f"twip replay: warning: no subscriber on {', '.join(alone)} after "
                      f"--wait-for-subscribers {args.wait_for_subscribers:g} s; publishing "
                      "anyway", file=sys.stderr)
            # matching is not symmetric: the subscriber may learn of us a little later, and a
            # volatile reader misses what was written before; give its side time to finish
            time.sleep(MATCH_SETTLE_S)
        print(f"twip replay: {len(pairs)} messages on {len(names)} topics, "
              f"{offsets[-1] if offsets else 0:.2f} s", file=sys.stderr)
        t0 = time.monotonic()
        for (bm, _), off in zip(pairs, offsets):
            delay = t0 + off - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            pubs[bm.topic].publish(bm.data)
        ack_by = time.monotonic() + ACK_WAIT_S
        unacked = [n for n, p in pubs.items() if not p.wait_for_all_acked(
            rclpy.duration.Duration(seconds=max(0.0, ack_by - time.monotonic())))]
        if unacked:  # a reliable subscriber had not confirmed everything in time
            print(f"twip replay: warning: not every message was acknowledged within "
                  f"{ACK_WAIT_S:g} s on "
                  f"{', '.join(sorted(unacked))}", file=sys.stderr)
    except KeyboardInterrupt:
        return 130
    finally:
        node.destroy_node()
        rclpy.shutdown()
    return 0
