"""Read a bag folder (or a bare .mcap) written by the recorder, ``ros2 bag`` or rosbags.

A bag without footer (its recorder was killed, or it is still being recorded) is never modified
here: the reader recovers a copy of it into a temporary folder (``reindex.recover_into``,
announced on stderr) and reads that, so every tool that reads through here (analyze, replay, bag
info) just works after a crash and leaves the user's files as they were; ``twip bag reindex``
is the command that repairs a bag in place. Messages come in log-time
order; ``decoded()`` turns the CDR bytes into rclpy messages (rclpy's own deserializer,
imported lazily: the rest of this module needs no ROS).
"""
from __future__ import annotations

import dataclasses
import importlib
import pathlib
import sys
import tempfile
from typing import Iterable, Iterator, Optional

from mcap.reader import make_reader

from twip_bringup.bag import reindex as rx


@dataclasses.dataclass(frozen=True)
class BagMessage:
    topic: str
    msg_type: str
    log_time: int  # ns, receive time
    publish_time: int  # ns, send time
    data: bytes  # CDR


def msg_class(msg_type: str):
    """The rclpy class of "pkg/msg/Type" (ValueError names an unknown type)."""
    try:
        pkg, ns, typ = msg_type.split("/")
        return getattr(importlib.import_module(f"{pkg}.{ns}"), typ)
    except (ValueError, ImportError, AttributeError):
        raise ValueError(f"unknown message type {msg_type!r}") from None


class BagReader:
    def __init__(self, bag, recover: bool = True, quiet: bool = False):
        self.bag = pathlib.Path(bag)
        self.path = rx.mcap_path(self.bag)
        self.source = self.path  # the bag's own .mcap (path: what is read, a recovered copy)
        self.report: Optional[rx.ReindexReport] = None
        self.snapshot = None  # TemporaryDirectory holding the copy of a bag in recording
        if not rx.is_complete(self.path):
            if not recover:
                raise ValueError(f"{self.path} has no footer (recorder killed?); run "
                                 f"`twip bag reindex {self.bag}`")
            # never modify the user's bag here: recover a copy into a temporary folder (kept
            # as long as this reader) and read that; `twip bag reindex` repairs in place
            live = rx.in_use(self.path)
            self.snapshot = tempfile.TemporaryDirectory(prefix="twip_bag_recovered_")
            copy = pathlib.Path(self.snapshot.name) / self.path.parent.name
            self.report = rx.recover_into(self.bag, copy)
            self.path = self.report.path
            if live:
                note = f"{self.bag} is being recorded: reading a snapshot ({self.report.messages}" \
                       f" messages synced so far)"
            else:
                why = "no summary section" if rx.has_footer(self.source) else \
                    "no footer (recorder killed?)"
                note = (f"{self.bag}: {why}: reading a recovered copy "
                        f"({self.report.messages} messages on {len(self.report.topics)} topics; "
                        f"{self.report.bytes_dropped} trailing bytes left out); the bag is not "
                        f"modified: `twip bag reindex {self.bag}` repairs it in place")
            if not quiet:
                print(f"twip: {note}", file=sys.stderr)
        with open(self.path, "rb") as f:
            r = make_reader(f)
            self.header = r.get_header()
            summary = r.get_summary()
            self.schemas = dict(summary.schemas)
            self.channels = dict(summary.channels)
            stats = summary.statistics
            self.counts = {self.channels[c].topic: n
                           for c, n in (stats.channel_message_counts.items() if stats else [])}
            self.message_count = stats.message_count if stats else 0
            self.start_ns = stats.message_start_time if stats else 0
            self.end_ns = stats.message_end_time if stats else 0
            self.attachments = {a.name: a for a in r.iter_attachments()}
            self.metadata = {m.name: dict(m.metadata) for m in r.iter_metadata()}

    @property
    def custom_data(self) -> dict:
        """The bag's rosbag2 custom_data: from the MCAP's ``rosbag2`` metadata record, else from
        the folder's metadata.yaml ({} when neither has any)."""
        import yaml

        from twip_bringup.bag import metadata as md
        text = self.metadata.get("rosbag2", {}).get("serialized_metadata")
        if text:
            try:
                custom = (yaml.safe_load(text) or {}).get("custom_data")
            except (yaml.YAMLError, AttributeError):
                custom = None
            if custom:
                return dict(custom)
        if self.bag.is_dir():
            try:
                return md.custom_data(self.bag)
            except ValueError:
                return {}
        return {}

    def recorder_loss(self):
        """The recorder's loss counts (bag.metadata.recorder_loss), None without them."""
        from twip_bringup.bag import metadata as md
        return md.recorder_loss(self.custom_data)

    @property
    def topics(self) -> dict[str, str]:
        """topic name -> message type, for every channel of the bag."""
        return {c.topic: self.schemas[c.schema_id].name if c.schema_id in self.schemas else ""
                for c in self.channels.values()}

    def messages(self, topics: Optional[Iterable[str]] = None) -> Iterator[BagMessage]:
        """Every message (of ``topics``, default all) in log-time order."""
        wanted = None if topics is None else set(topics)
        if wanted is not None:
            unknown = wanted - set(self.topics)
            if unknown:
                raise KeyError(f"topics {sorted(unknown)} not in bag {self.bag}; it has "
                               f"{sorted(self.topics)}")
        with open(self.path, "rb") as f:
            for schema, channel, m in make_reader(f).iter_messages(
                    topics=None if wanted is None else sorted(wanted), log_time_order=True):
                yield BagMessage(channel.topic, schema.name if schema else "", m.log_time,
                                 m.publish_time, m.data)

    def decoded(self, topics: Optional[Iterable[str]] = None):
        """(BagMessage, rclpy message) pairs, deserialized with rclpy."""
        from rclpy.serialization import deserialize_message
        classes = {}
        for bm in self.messages(topics):
            cls = classes.get(bm.msg_type) or classes.setdefault(bm.msg_type,
                                                                   msg_class(bm.msg_type))
            yield bm, deserialize_message(bm.data, cls)
