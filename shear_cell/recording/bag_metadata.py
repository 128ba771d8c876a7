"""rosbag2 ``metadata.yaml`` (bag format version 9): build, write atomically, read back.

The writer puts a first ``metadata.yaml`` in the bag directory as soon as
its topics are known (message counts 0) and the final one at close; the
recovery step writes it again from what the storage file really holds.
The custom data (scene YAML, seed, producer) are in the first one already,
so a bag whose writer died keeps them.
"""
from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml
from rosbags.interfaces import Qos
from rosbags.rosbag2.metadata import dump_qos_v9, parse_qos

__all__ = ["METADATA_FILE", "ROS_DISTRO", "UNFINISHED_KEY", "TopicEntry", "metadata_dict", "qos_text", "read_metadata",
           "topic_qos", "write_metadata"]

METADATA_FILE = "metadata.yaml"
#: The message types are those of ROS 2 Jazzy (rosbags typestore ROS2_JAZZY).
ROS_DISTRO = "jazzy"
#: custom_data key present only in the metadata.yaml of a bag still being written (or whose writer died).
UNFINISHED_KEY = "shear_cell.unfinished"


@dataclass(frozen=True)
class TopicEntry:
    """One topic of a bag: name, type, offered QoS, type hash (RIHS01), messages."""

    name: str
    msgtype: str
    qos: tuple[Qos, ...]
    digest: str
    count: int = 0


def qos_text(qos: Sequence[Qos]) -> str:
    """The ``offered_qos_profiles`` string rosbag2 stores with a topic (MCAP channel metadata, sqlite3 topics)."""
    return yaml.safe_dump(dump_qos_v9(list(qos)), default_flow_style=False).strip()


def topic_qos(text: str) -> tuple[Qos, ...]:
    """Inverse of :func:`qos_text` (empty for an empty string)."""
    return tuple(parse_qos(text)) if text else ()


def metadata_dict(storage: str, file_name: str, topics: Sequence[TopicEntry], start_ns: int, end_ns: int,
                  custom_data: Mapping[str, str]) -> dict[str, Any]:
    """The ``rosbag2_bagfile_information`` mapping of one storage file.

    ``start_ns``/``end_ns``: earliest and latest log time (ns); the duration
    written is their difference, as rosbag2 does (0 for an empty bag).
    """
    count = sum(t.count for t in topics)
    start = start_ns if count else 0
    duration = max(0, end_ns - start_ns) if count else 0
    return {
        "version": 9,
        "storage_identifier": storage,
        "relative_file_paths": [file_name],
        "duration": {"nanoseconds": duration},
        "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": count,
        "topics_with_message_count": [
            {"topic_metadata": {"name": t.name, "type": t.msgtype, "serialization_format": "cdr",
                                "offered_qos_profiles": dump_qos_v9(list(t.qos)),
                                "type_description_hash": t.digest},
             "message_count": t.count}
            for t in topics
        ],
        "compression_format": "",
        "compression_mode": "",
        "files": [{"path": file_name, "starting_time": {"nanoseconds_since_epoch": start},
                   "duration": {"nanoseconds": duration}, "message_count": count}],
        "custom_data": dict(custom_data) or None,
        "ros_distro": ROS_DISTRO,
    }


def write_metadata(directory: Path, info: Mapping[str, Any]) -> None:
    """Write ``directory/metadata.yaml`` atomically (a temporary file renamed over it)."""
    path = Path(directory) / METADATA_FILE
    tmp = path.with_suffix(".yaml.tmp")
    text = yaml.safe_dump({"rosbag2_bagfile_information": dict(info)}, default_flow_style=False)
    with open(tmp, "w", encoding="utf8") as fh:
        fh.write(text)
    os.replace(tmp, path)


def read_metadata(directory: Path) -> dict[str, Any] | None:
    """The ``rosbag2_bagfile_information`` mapping of ``directory/metadata.yaml``, or None if absent/unreadable."""
    path = Path(directory) / METADATA_FILE
    try:
        data = yaml.safe_load(path.read_text(encoding="utf8"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError):
        return None
    info = data.get("rosbag2_bagfile_information") if isinstance(data, dict) else None
    return info if isinstance(info, dict) else None
