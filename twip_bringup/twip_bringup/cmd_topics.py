"""`twip topics`: print the interface contract (the source of docs/topics.md)."""
from twip_msgs_py import contract


def add_parser(sub):
    p = sub.add_parser("topics", help="print the topic table of the interface contract")
    p.add_argument("--markdown", action="store_true", help="markdown table (docs/topics.md)")
    p.set_defaults(func=run)


def run(args) -> int:
    if args.markdown:
        print(contract.markdown_table(), end="")
    else:
        # the key first: what `twip replay --topics` (and the contract's code) names a topic by
        print(f"{'key':18s} {'topic':28s} {'type':36s} {'QoS':12s} frame")
        for key, t in contract.TOPICS.items():
            print(f"{key:18s} {t.name:28s} {t.msg_type:36s} {t.qos:12s} {t.frame_id or '-'}")
    return 0
