"""Recovery of a truncated bag: rewrite the intact prefix of an MCAP into a complete file.

Why: a recorder killed by SIGKILL (or a power cut) leaves an MCAP without summary and footer,
which ``ros2 bag``, Foxglove and rosbags refuse. The writer appends whole, CRC-checked chunks and
fsyncs them (writer.py), so every record before the cut is intact: we walk the records, keep each
complete one (a chunk only if its CRC matches), stop at the first incomplete one, and write a new
MCAP with the same schemas, channels, messages, attachments and metadata records plus a fresh
``rosbag2`` metadata record, summary and footer. Topics listed in metadata.yaml that never got a
chunk are re-registered from it (with zero messages). The new file replaces the old one only
once it is complete and fsynced (rename), so recovery itself cannot make things worse.

A damaged record inside the file (a chunk whose CRC fails, whose length is still whole) is
skipped and the scan goes on, so the chunks after it are kept. When anything but a torn tail or
zero fill is left out (a skipped record, or bytes after the point the scan had to stop), the
original file is kept beside the new one as ``<name>.orig``: nothing is lost. A metadata.yaml
that cannot be read is kept as ``metadata.yaml.orig`` before a new one is written.
"""
from __future__ import annotations

import contextlib
import dataclasses
import fcntl
import io
import os
import pathlib
import struct
from typing import Optional

import yaml

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Attachment, Channel, Chunk, Header, Message, Metadata, Schema
from mcap.stream_reader import breakup_chunk
from mcap.writer import CompressionType, Writer

from twip_bringup.bag import metadata as md
from twip_bringup.bag import msgdef

MAGIC = b"\x89MCAP0\r\n"
_FOOTER_LEN = 1 + 8 + 20  # opcode, length, summary_start, summary_offset_start, crc


@dataclasses.dataclass
class ReindexReport:
    path: pathlib.Path
    was_complete: bool
    messages: int
    bytes_dropped: int
    topics: dict  # name -> message count
    skipped: list = dataclasses.field(default_factory=list)  # (offset, bytes) of damaged records
    kept: list = dataclasses.field(default_factory=list)  # originals kept beside (*.orig)
    data_end: bool = False  # the scan reached the data section's end (a complete file, forced)

    def summary(self) -> str:
        if self.was_complete:
            return f"{self.path}: complete, {self.messages} messages, nothing to do"
        text = (f"{self.path}: rewrote {self.messages} messages on {len(self.topics)} topics "
                "with fresh indexes; no trailing bytes dropped") if self.data_end and \
            not self.bytes_dropped else (
                f"{self.path}: recovered {self.messages} messages on {len(self.topics)} "
                f"topics; dropped {self.bytes_dropped} trailing bytes")
        if self.skipped:
            text += (f"; skipped {len(self.skipped)} damaged records "
                     f"({sum(n for _, n in self.skipped)} bytes, the first at byte "
                     f"{self.skipped[0][0]})")
        for k in self.kept:
            text += f"; the original is kept as {k}"
        return text


class BagInUse(ValueError):
    """The bag's recorder is still running (it holds the file lock)."""


@contextlib.contextmanager
def exclusive(path):
    """Hold the bag file's lock (the one a live BagWriter holds) or raise BagInUse."""
    with open(path, "rb") as f:
        try:
            fcntl.flock(f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise BagInUse(f"{path} is being recorded right now (a running recorder holds its "
                           f"lock); stop the recorder first") from None
        try:
            yield
        finally:
            fcntl.flock(f.fileno(), fcntl.LOCK_UN)


def in_use(path) -> bool:
    try:
        with exclusive(path):
            return False
    except BagInUse:
        return True


def _listed_files(folder: pathlib.Path) -> Optional[list]:
    """The file names a folder's metadata.yaml lists (None: no readable list)."""
    try:
        return [pathlib.PurePath(n).name for n in md.read(folder)["relative_file_paths"]]
    except (FileNotFoundError, ValueError, KeyError):
        return None


def mcap_path(bag) -> pathlib.Path:
    """The .mcap file of a bag folder (from its metadata.yaml, else the only *.mcap) or file."""
    p = pathlib.Path(bag)
    if p.is_file():
        return p
    if not p.is_dir():
        raise FileNotFoundError(f"no bag at {p}")
    names = _listed_files(p)
    if names is not None:
        listed = [p / n for n in names]
        cands = [c for c in listed if c.is_file()]
        if len(cands) != 1:
            there = sorted(c.name for c in p.glob("*.mcap"))
            raise FileNotFoundError(
                f"bag folder {p}: its metadata.yaml lists {[c.name for c in listed]}, "
                f"{len(cands)} of them there (the folder holds {there}); one .mcap file "
                "expected")
        return cands[0]
    cands = sorted(c for c in p.glob("*.mcap") if c.is_file())
    if len(cands) != 1:
        raise FileNotFoundError(f"bag folder {p}: expected one .mcap file, found "
                                f"{[c.name for c in cands]}")
    return cands[0]


def bag_folder(bag, path: pathlib.Path) -> Optional[pathlib.Path]:
    """The folder whose metadata.yaml describes ``path``: ``bag`` itself when it is a folder, or
    the file's own folder when its metadata.yaml lists the file (``reindex bag/bag_0.mcap``)."""
    if pathlib.Path(bag).is_dir():
        return path.parent
    return path.parent if path.name in (_listed_files(path.parent) or ()) else None


def _footer(path) -> Optional[int]:
    """The footer's summary_start when the MCAP ends with a footer and the closing magic."""
    path = pathlib.Path(path)
    size = path.stat().st_size
    if size < 2 * len(MAGIC) + _FOOTER_LEN:
        return None
    with open(path, "rb") as f:
        f.seek(size - len(MAGIC) - _FOOTER_LEN)
        tail = f.read()
    if tail[-8:] == MAGIC and tail[0] == Opcode.FOOTER and \
            struct.unpack("<Q", tail[1:9])[0] == 20:
        return struct.unpack("<Q", tail[9:17])[0]
    return None


def has_footer(path) -> bool:
    """True when the MCAP ends with a footer record and the closing magic."""
    return _footer(path) is not None


def is_complete(path) -> bool:
    """True when the MCAP has a footer and a summary section. A footer with summary_start 0 (no
    summary, which the format allows) counts as not complete: the readers need the summary,
    and reindex rebuilds it."""
    return bool(_footer(path))


def _scan(data: bytes, path=""):
    """The intact records of the data section, in file order, the offset where the scan ended
    (None when it reached the data section's end: the summary and footer that follow are
    rebuilt, not dropped), the (offset, length) of the damaged records it skipped, and
    whether what follows the end is only a torn record or zero fill (so leaving it out loses
    nothing)."""
    if not data.startswith(MAGIC):
        raise ValueError(f"{path}: not an MCAP file (magic {data[:8]!r})")
    pos, out, skipped = len(MAGIC), [], []
    torn_or_end = True
    while pos + 9 <= len(data):
        op = data[pos]
        (length,) = struct.unpack_from("<Q", data, pos + 1)
        end = pos + 9 + length
        if (op == Opcode.DATA_END and length == 4 or op == Opcode.FOOTER and length == 20) \
                and end <= len(data):  # a complete data section (a record of the right size)
            return out, None, skipped, True
        if op == Opcode.DATA_END or op == Opcode.FOOTER:  # a corrupt one: the data ends here
            break
        if end > len(data):
            break
        body = ReadDataStream(io.BytesIO(data[pos + 9:end]))
        try:
            if op == Opcode.HEADER:
                out.append(Header.read(body))
            elif op == Opcode.SCHEMA:
                out.append(Schema.read(body))
            elif op == Opcode.CHANNEL:
                out.append(Channel.read(body))
            elif op == Opcode.MESSAGE:
                out.append(Message.read(body, length))
            elif op == Opcode.CHUNK:
                out.extend(breakup_chunk(Chunk.read(body), validate_crc=True))
            elif op == Opcode.ATTACHMENT:
                out.append(Attachment.read(body))
            elif op == Opcode.METADATA:
                out.append(Metadata.read(body))
            elif op in (Opcode.MESSAGE_INDEX, Opcode.CHUNK_INDEX, Opcode.ATTACHMENT_INDEX,
                        Opcode.METADATA_INDEX, Opcode.STATISTICS, Opcode.SUMMARY_OFFSET):
                pass  # indexes are rebuilt
            else:  # zero fill or garbage after a crash: the intact part ends here
                torn_or_end = not any(data[pos:])
                break
        except Exception:  # a whole record that is corrupt (CRC mismatch): skip it, go on
            skipped.append((pos, end - pos))
        pos = end
    return out, pos, skipped, torn_or_end


def _keep_original(path: pathlib.Path) -> pathlib.Path:
    """Move ``path`` aside as ``<name>.orig`` (``.orig.1``, ... if taken); returns the name."""
    keep = path.with_name(path.name + ".orig")
    i = 0
    while keep.exists():
        i += 1
        keep = path.with_name(f"{path.name}.orig.{i}")
    os.replace(path, keep)
    return keep


def reindex(bag, force: bool = False) -> ReindexReport:
    """Make the bag's MCAP complete (no-op when it already is, unless ``force``).

    Raises BagInUse while a recorder is still writing it, PermissionError (named) when the
    bag's folder cannot be written.
    """
    path = mcap_path(bag)
    if not os.access(path.parent, os.W_OK):
        raise PermissionError(f"{path.parent}: folder not writable; reindex writes the new "
                              "file beside the old one")
    with exclusive(path):
        return _reindex(bag, path, force)


def recover_into(bag, out_dir) -> ReindexReport:
    """Write the recovered (complete) MCAP of ``bag`` into folder ``out_dir`` (with a
    metadata.yaml if ``bag`` is a folder), leaving the bag itself as it is: what the readers
    (bag info, analyze, replay) do with a footer-less bag. Works on a bag in recording too (what
    was written so far); the report's path is the recovered file."""
    path = mcap_path(bag)
    out_dir = pathlib.Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    return _reindex(bag, path, True, dest=out_dir / path.name)


def _reindex(bag, path: pathlib.Path, force: bool,
             dest: Optional[pathlib.Path] = None) -> ReindexReport:
    """Rewrite ``path`` in place, or into ``dest`` (then ``path`` is only read)."""
    bag_dir = bag_folder(bag, path)
    out = dest or path
    if is_complete(path) and not force:
        from mcap.reader import make_reader
        with open(path, "rb") as f:
            stats = make_reader(f).get_summary().statistics
        return ReindexReport(path, True, stats.message_count if stats else 0, 0, {})

    data = path.read_bytes()
    records, end, skipped, torn_or_end = _scan(data, path)
    data_end = end is None  # the summary and footer after it are rebuilt, not dropped
    end = len(data) if data_end else end
    old_meta: Optional[dict] = None
    meta_unreadable = False
    if bag_dir is not None:
        try:
            old_meta = md.read(bag_dir)
        except FileNotFoundError:
            old_meta = None
        except ValueError:  # kept as metadata.yaml.orig below: its custom_data is not lost
            old_meta, meta_unreadable = None, True

    tmp = out.with_name(out.name + ".reindex")
    try:
        report, meta_text = _write(records, path, out, tmp, old_meta, len(data) - end, skipped)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    report.data_end = data_end
    if dest is None and (skipped or not torn_or_end):
        report.kept.append(_keep_original(path))  # left out more than a torn tail: keep it
    os.replace(tmp, out)
    if bag_dir is not None:
        dest_meta = out.parent / "metadata.yaml"
        if meta_unreadable and dest is None:
            report.kept.append(_keep_original(dest_meta))
        md.write_atomic(dest_meta, meta_text)
    return report


def _write(records, path, out, tmp, old_meta, bytes_dropped, skipped) -> tuple:
    """Write the recovered MCAP into ``tmp`` (fsynced); (its report, metadata.yaml's text)."""
    f = open(tmp, "wb")
    w = Writer(f, compression=CompressionType.NONE)
    header = next((r for r in records if isinstance(r, Header)), None)
    w.start(profile=header.profile if header else "ros2",
            library=(header.library if header else "") + " +reindexed")
    schema_ids, channel_ids, channel_topic, schema_names = {}, {}, {}, {}
    topics: dict[str, md.TopicInfo] = {}
    qos_from_meta = {}
    custom = None
    if old_meta:
        custom = old_meta.get("custom_data")
        for t in old_meta.get("topics_with_message_count") or []:
            tm = t["topic_metadata"]
            qos_from_meta[tm["name"]] = (tm["type"], tm.get("offered_qos_profiles") or [],
                                          tm.get("type_description_hash", ""))
    start = stop = None
    n = 0
    for r in records:
        if isinstance(r, Schema) and r.id not in schema_ids:
            schema_ids[r.id] = w.register_schema(r.name, r.encoding, r.data)
            schema_names[r.id] = r.name
        elif isinstance(r, Channel) and r.id not in channel_ids:
            channel_ids[r.id] = w.register_channel(r.topic, r.message_encoding,
                                                   schema_ids.get(r.schema_id, 0), r.metadata)
            try:
                qos = yaml.safe_load(r.metadata.get("offered_qos_profiles", "")) or []
            except yaml.YAMLError as e:
                raise ValueError(f"{path}: channel {r.topic}: its offered_qos_profiles is "
                                 f"not YAML ({str(e).splitlines()[0]})") from None
            topics[r.topic] = md.TopicInfo(r.topic, schema_names.get(r.schema_id, ""), qos,
                                           r.metadata.get("topic_type_hash", ""))
            channel_topic[r.id] = r.topic
        elif isinstance(r, Message) and r.channel_id in channel_ids:
            w.add_message(channel_ids[r.channel_id], r.log_time, r.data, r.publish_time,
                          r.sequence)
            topics[channel_topic[r.channel_id]].message_count += 1
            start = r.log_time if start is None else min(start, r.log_time)
            stop = r.log_time if stop is None else max(stop, r.log_time)
            n += 1
        elif isinstance(r, Attachment):
            w.add_attachment(r.create_time, r.log_time, r.name, r.media_type, r.data)
        elif isinstance(r, Metadata) and r.name != "rosbag2":
            w.add_metadata(r.name, r.metadata)
    # topics that were announced in metadata.yaml but whose first chunk never made it to disk
    for name, (typ, qos, thash) in qos_from_meta.items():
        if name in topics:
            continue
        try:
            text = msgdef.full_text(typ)
        except (FileNotFoundError, ValueError):
            continue
        sid = next((schema_ids[k] for k, v in schema_names.items() if v == typ), None)
        if sid is None:
            sid = w.register_schema(typ, "ros2msg", text.encode())
            schema_ids[-sid] = sid
            schema_names[-sid] = typ
        w.register_channel(name, "cdr", sid, {"offered_qos_profiles": md.qos_yaml(qos),
                                               "topic_type_hash": thash})
        topics[name] = md.TopicInfo(name, typ, qos, thash)
    meta = md.bag_metadata(list(topics.values()), path.name, start, stop, custom)
    w.add_metadata("rosbag2", {"serialized_metadata": md.serialized(meta),
                               "ROS_DISTRO": md.ROS_DISTRO})
    w.finish()
    f.flush()
    os.fsync(f.fileno())
    f.close()
    report = ReindexReport(out, False, n, bytes_dropped,
                           {k: v.message_count for k, v in topics.items()}, list(skipped))
    return report, md.dump(meta)
