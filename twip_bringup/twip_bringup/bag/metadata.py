"""rosbag2 ``metadata.yaml`` (version 9, Jazzy) and QoS serialization, without rclpy.

Why our own: rosbag2 is not on PyPI, yet ``ros2 bag info/play`` and the rosbags library need the
folder's ``metadata.yaml`` in exactly this shape. The file is rewritten atomically (temp file,
fsync, rename) so a reader never sees half of it, even if the recorder is killed meanwhile.
"""
from __future__ import annotations

import dataclasses
import os
import pathlib
from typing import Any, Optional

import yaml

VERSION = 9
STORAGE = "mcap"
ROS_DISTRO = "jazzy"
# rmw's "infinite" duration as rosbag2 prints it (RMW_DURATION_INFINITE = INT64_MAX ns)
_INFINITE = {"sec": 9223372036, "nsec": 854775807}


def _duration(d) -> dict:
    """{sec, nsec} of an rclpy Duration (0 = unspecified, kept as 0 like rmw reports it)."""
    ns = int(getattr(d, "nanoseconds", d or 0))
    if ns >= 9223372036854775807:
        return dict(_INFINITE)
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def qos_dict(profile) -> dict:
    """One ``offered_qos_profiles`` entry (v9: policy names in lower case) of an rclpy QoSProfile.

    Duck-typed on the QoSProfile attributes so this module imports no rclpy.
    """
    return {
        "history": profile.history.name.lower(),
        "depth": int(profile.depth),
        "reliability": profile.reliability.name.lower(),
        "durability": profile.durability.name.lower(),
        "deadline": _duration(profile.deadline),
        "lifespan": _duration(profile.lifespan),
        "liveliness": profile.liveliness.name.lower(),
        "liveliness_lease_duration": _duration(profile.liveliness_lease_duration),
        "avoid_ros_namespace_conventions": bool(profile.avoid_ros_namespace_conventions),
    }


def qos_yaml(profiles: list[dict]) -> str:
    """The MCAP channel metadata value ``offered_qos_profiles``: the same list as a YAML string."""
    return yaml.safe_dump(profiles, sort_keys=False, default_flow_style=False).strip() \
        if profiles else ""


@dataclasses.dataclass
class TopicInfo:
    name: str
    msg_type: str
    qos_profiles: list
    type_hash: str = ""
    message_count: int = 0


def bag_metadata(topics: list[TopicInfo], file_name: str, start_ns: Optional[int],
                 end_ns: Optional[int], custom_data: Optional[dict] = None) -> dict:
    """The ``rosbag2_bagfile_information`` mapping of a one-file MCAP bag."""
    count = sum(t.message_count for t in topics)
    start = int(start_ns) if count and start_ns is not None else 0
    duration = int(end_ns - start_ns) if count and end_ns is not None else 0
    info: dict[str, Any] = {
        "version": VERSION,
        "storage_identifier": STORAGE,
        "duration": {"nanoseconds": duration},
        "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": count,
        "topics_with_message_count": [
            {"topic_metadata": {"name": t.name, "type": t.msg_type,
                                "serialization_format": "cdr",
                                "offered_qos_profiles": t.qos_profiles,
                                "type_description_hash": t.type_hash},
             "message_count": t.message_count}
            for t in topics],
        "compression_format": "",
        "compression_mode": "",
        "relative_file_paths": [file_name],
        "files": [{"path": file_name, "starting_time": {"nanoseconds_since_epoch": start},
                   "duration": {"nanoseconds": duration}, "message_count": count}],
        # an empty mapping, not null: rosbag2 decodes this key as a map (yaml-cpp rejects null)
        "custom_data": {str(k): str(v) for k, v in (custom_data or {}).items()},
        "ros_distro": ROS_DISTRO,
    }
    return {"rosbag2_bagfile_information": info}


def dump(meta: dict) -> str:
    return yaml.safe_dump(meta, sort_keys=False, default_flow_style=False)


def serialized(meta: dict) -> str:
    """The ``rosbag2`` MCAP metadata record's ``serialized_metadata``: the inner mapping, as
    rosbag2_storage_mcap writes (and reads back from a bare .mcap)."""
    return dump(meta["rosbag2_bagfile_information"])


def write_atomic(path: pathlib.Path, text: str) -> None:
    """Replace ``path`` by ``text`` so that readers see the old or the new file, never a mix."""
    path = pathlib.Path(path)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    dir_fd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(dir_fd)
    finally:
        os.close(dir_fd)


def read(bag_dir: pathlib.Path) -> dict:
    """The ``rosbag2_bagfile_information`` of a bag folder (ValueError names a broken file and
    the key): the keys the tools read are checked for their shape here, once."""
    f = pathlib.Path(bag_dir) / "metadata.yaml"
    try:
        data = yaml.safe_load(f.read_text())
        info = data["rosbag2_bagfile_information"]
    except (yaml.YAMLError, KeyError, TypeError, UnicodeDecodeError) as e:
        raise ValueError(f"{f}: not a rosbag2 metadata file ({e})") from None
    if not isinstance(info, dict):
        raise ValueError(f"{f}: rosbag2_bagfile_information: expected a mapping, got "
                         f"{info!r:.60}")
    names = info.get("relative_file_paths")
    if "relative_file_paths" in info and not (
            isinstance(names, list) and all(isinstance(n, str) for n in names)):
        raise ValueError(f"{f}: relative_file_paths: expected a list of file names, got "
                         f"{names!r:.60}")
    custom = info.get("custom_data")
    if custom is not None and not isinstance(custom, dict):
        raise ValueError(f"{f}: custom_data: expected a mapping, got {custom!r:.60}")
    topics = info.get("topics_with_message_count")
    if topics is not None and not isinstance(topics, list):
        raise ValueError(f"{f}: topics_with_message_count: expected a list, got {topics!r:.60}")
    for i, t in enumerate(topics or []):
        tm = t.get("topic_metadata") if isinstance(t, dict) else None
        if not (isinstance(tm, dict) and isinstance(tm.get("name"), str)
                and isinstance(tm.get("type"), str)):
            raise ValueError(f"{f}: topics_with_message_count[{i}]: expected topic_metadata "
                             f"with a name and a type, got {t!r:.60}")
    return info


# the recorder's loss counts in custom_data (twip_bringup.nodes.recorder._update_custom_data)
LOSS_KEYS = ("twip.recorder.received", "twip.recorder.lost", "twip.recorder.lost_by_topic")


def recorder_loss(custom: Optional[dict]) -> Optional[dict]:
    """{received, lost, sent, lost_by_topic} from a bag's custom_data, None when the recorder
    did not write them (another recorder, or an older bag); ``sent`` = received + lost."""
    import json
    custom = custom or {}
    if LOSS_KEYS[0] not in custom or LOSS_KEYS[1] not in custom:
        return None
    try:
        received, lost = int(custom[LOSS_KEYS[0]]), int(custom[LOSS_KEYS[1]])
        by_topic = json.loads(custom.get(LOSS_KEYS[2]) or "{}")
        by_topic = {str(k): int(v) for k, v in dict(by_topic).items()}
    except (TypeError, ValueError) as e:
        raise ValueError(f"custom_data {LOSS_KEYS[1]!r}: unreadable loss counts ({e})") from None
    return {"received": received, "lost": lost, "sent": received + lost,
            "lost_by_topic": dict(sorted(by_topic.items(), key=lambda it: (-it[1], it[0])))}


def loss_line(loss: dict) -> str:
    """``recorder: lost N of M messages (per topic: /a n, /b m)``: M is what the publishers sent
    while the recorder listened (received + lost)."""
    line = f"recorder: lost {loss['lost']} of {loss['sent']} messages"
    if loss["lost_by_topic"]:
        line += " (per topic: " + ", ".join(f"{t} {n}" for t, n in loss["lost_by_topic"].items()) \
            + ")"
    return line


def custom_data(bag_dir: pathlib.Path) -> dict:
    """custom_data of a bag folder's metadata.yaml ({} without one)."""
    try:
        return dict(read(bag_dir).get("custom_data") or {})
    except FileNotFoundError:
        return {}
