"""`twip replay BAG [--topics ...] [--rate R] [--timing receive|stamp]`: republish a recording.

Publishes the recorded (serialized) messages with their original timing, e.g. the recorded
``/sim/hands/*`` of an interactive run into a live ``interactive`` graph, which then reproduces
the run. Timing:
- ``receive`` (default, as ``ros2 bag play``): the bag's log times, i.e. when the recorder got
  each message on the wall clock.
- ``stamp``: the header stamps (``/clock``: its time), i.e. the simulation timeline. Use this for
  bags of lockstep runs, which were recorded faster than real time.
``--rate R`` plays R times faster. Each topic is published with its contract QoS (or, for a
topic outside the contract, the QoS the bag recorded as offered). A footer-less bag is repaired
first (see ``twip bag reindex``).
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


def message_time(msg) -> int:
    """The simulation time of a decoded message (header stamp, or a Clock's time), ns."""
    st = getattr(getattr(msg, "header", None), "stamp", None)
    if st is None:
        st = getattr(msg, "clock", None)
    if st is None:
        raise ValueError(f"{type(msg).__name__} has no header stamp: use --timing receive")
    return int(st.sec) * 1_000_000_000 + int(st.nanosec)


def schedule(times_ns, rate: float) -> list:
    """Offsets (s, from the first message) at which to publish messages with these times."""
    if not rate > 0:
        raise ValueError(f"--rate must be > 0, got {rate}")
    if not len(times_ns):
        return []
    t0 = min(times_ns)
    return [(t - t0) / 1e9 / rate for t in times_ns]


def add_parser(sub):
    from twip_bringup import cli_types as T
    p = sub.add_parser("replay", help="republish recorded topics with their original timing")
    p.add_argument("bag", type=T.bag_path, help="bag folder, .mcap file or twip run folder")
    p.add_argument("--topics", nargs="+", metavar="TOPIC",
                   help="contract keys (hands_left) or topic names; default: every topic")
    p.add_argument("--rate", type=T.positive_float, default=1.0,
                   help="speed factor, > 0 (default 1)")
    p.add_argument("--timing", choices=["receive", "stamp"], default="receive",
                   help="receive: the bag's log times (default); stamp: header stamps")
    p.add_argument("--wait-for-subscribers", type=T.nonneg_float, default=0.0, metavar="S",
                   help="wait up to S seconds until every replayed topic has a subscriber")
    p.set_defaults(func=run)


def _resolve(bag_topics: dict, wanted) -> list:
    from twip_msgs_py import contract
    if not wanted:
        return sorted(bag_topics)
    out = []
    for w in wanted:
        name = contract.TOPICS[w].name if w in contract.TOPICS else w
        if name not in bag_topics:
            raise ValueError(f"--topics: {w!r} is not in the bag (it has {sorted(bag_topics)})")
        out.append(name)
    return out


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
    for bm in reader.messages(names):
        try:
            m = deserialize_message(bm.data, msg_class(bm.msg_type))
        except Exception as e:  # noqa: BLE001 - whatever the reason, it has no usable stamp
            bad[bm.topic] = bad.get(bm.topic, 0) + 1
            first.setdefault(bm.topic, f"log time {bm.log_time / 1e9:.6f} s: {e}")
            continue
        pairs.append((bm, message_time(m)))
    for t, n in sorted(bad.items()):
        print(f"twip replay: {t}: {n} message(s) cannot be decoded, so they have no stamp for "
              f"--timing stamp (first: {first[t]}); --timing receive republishes them as "
              "recorded", file=sys.stderr)
    return None if bad else pairs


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
        else:
            pairs = [(bm, bm.log_time) for bm in r.messages(names)]
        pairs.sort(key=lambda p: p[1])
        offsets = schedule([t for _, t in pairs], args.rate)
    except (ValueError, KeyError) as e:  # a topic not in the bag, --timing stamp without stamps
        print(f"twip replay: {e}", file=sys.stderr)
        return 2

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
