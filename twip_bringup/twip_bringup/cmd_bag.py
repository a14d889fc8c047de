"""`twip bag info|reindex BAG`: inspect a recorded bag; repair one whose recorder was killed."""
from __future__ import annotations

import sys


def add_parser(sub):
    from twip_bringup.cli_types import bag_path
    p = sub.add_parser("bag", help="inspect or repair a recorded bag (rosbag2 MCAP)")
    bsub = p.add_subparsers(dest="bag_command", metavar="ACTION", required=True)
    i = bsub.add_parser("info", help="topics, message counts, duration, attachments")
    i.add_argument("bag", type=bag_path, help="bag folder, .mcap file or twip run folder")
    r = bsub.add_parser("reindex", help="rewrite a truncated MCAP (killed recorder) into a "
                                        "complete one and refresh metadata.yaml (refused while "
                                        "its recorder runs)")
    r.add_argument("bag", nargs="+", type=bag_path,
                   help="bag folder(s), .mcap file(s) or twip run folder(s)")
    r.add_argument("--force", action="store_true", help="rewrite even a complete file")
    p.set_defaults(func=run)


def run(args) -> int:
    from twip_bringup.bag import metadata as md
    from twip_bringup.bag import reader, reindex
    if args.bag_command == "reindex":
        rc = 0
        for b in args.bag:
            try:
                print(reindex.reindex(b, force=args.force).summary())
            except (OSError, ValueError) as e:  # said, and the next bag is still done
                print(f"twip bag reindex: {e}", file=sys.stderr)
                rc = 1
        return rc
    try:
        r = reader.BagReader(args.bag)
    except (OSError, ValueError) as e:
        print(f"twip bag info: {e}", file=sys.stderr)
        return 1
    dur = (r.end_ns - r.start_ns) / 1e9 if r.message_count else 0.0
    print(f"file:      {r.source}")
    if r.path != r.source:  # a footer-less bag: what was read (the bag is left as it is)
        print(f"read from: {r.path} (recovered copy; `twip bag reindex` repairs the bag)")
    print(f"profile:   {r.header.profile}   library: {r.header.library}")
    print(f"messages:  {r.message_count}   duration: {dur:.3f} s")
    for name, typ in sorted(r.topics.items()):
        print(f"  {name:28s} {typ:38s} {r.counts.get(name, 0):8d}")
    for name, a in sorted(r.attachments.items()):
        print(f"attachment {name} ({a.media_type}, {len(a.data)} bytes)")
    for name in sorted(r.metadata):
        print(f"metadata   {name}: {sorted(r.metadata[name])}")
    try:
        loss = r.recorder_loss()
    except ValueError as e:
        print(f"twip bag info: {e}", file=sys.stderr)
        return 1
    print(md.loss_line(loss) if loss else "recorder: no loss counts in the bag (not recorded "
          "by the twip recorder)")
    return 0
