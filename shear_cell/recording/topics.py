"""The topic contract (``msg_docs/topics.yaml``) as Python values.

The YAML is found in the source tree (``<repo>/msg_docs/topics.yaml``) or,
for an installed package, in ``<prefix>/share/shear_cell/msg_docs/`` for each
prefix of ``AMENT_PREFIX_PATH``. No rclpy import: QoS profiles are given as
plain strings, as rosbags :class:`~rosbags.interfaces.Qos` values and as
the YAML text rosbag2 stores in ``offered_qos_profiles``.
"""
from __future__ import annotations

import functools
import os
from collections.abc import Mapping
from dataclasses import dataclass
from io import StringIO
from pathlib import Path
from typing import Any

import yaml

from shear_cell.errors import ParameterError, ShearCellError

__all__ = [
    "CLOCK",
    "ENCODER",
    "GT_FRICTION",
    "GT_JOINTS",
    "MOTOR_COMMAND",
    "SCENE",
    "QosSpec",
    "TopicSpec",
    "contract_path",
    "offered_qos_yaml",
    "qos",
    "qos_profiles",
    "rosbags_qos",
    "topic",
    "topics",
]

CLOCK = "/clock"
SCENE = "/shear_cell/scene"
MOTOR_COMMAND = "/motor/command"
GT_JOINTS = "/ground_truth/joint_states"
GT_FRICTION = "/ground_truth/friction"
ENCODER = "/encoder/joint_states"

#: rosbag2's encoding of an infinite (default) QoS duration.
INFINITE = {"sec": 9223372036, "nsec": 854775807}


@dataclass(frozen=True)
class QosSpec:
    """One QoS profile of the contract (strings as rclpy's enum names, lower case)."""

    name: str
    reliability: str
    durability: str
    history: str
    depth: int


@dataclass(frozen=True)
class TopicSpec:
    """One topic of the contract."""

    name: str
    type: str
    qos: str
    rate: str
    producers: tuple[str, ...]
    consumers: tuple[str, ...]
    frame: str | None
    fields: Mapping[str, str]


def contract_path() -> Path:
    """Path of topics.yaml: ``$SHEAR_CELL_TOPICS``, the source tree, then the ament share dirs."""
    env = os.environ.get("SHEAR_CELL_TOPICS")
    candidates = [Path(env)] if env else []
    candidates.append(Path(__file__).resolve().parents[2] / "msg_docs" / "topics.yaml")
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if prefix:
            candidates.append(Path(prefix) / "share" / "shear_cell" / "msg_docs" / "topics.yaml")
    for path in candidates:
        if path.is_file():
            return path
    raise ShearCellError("msg_docs/topics.yaml not found in: " + ", ".join(str(p) for p in candidates))


@functools.lru_cache(maxsize=1)
def _load() -> tuple[dict[str, QosSpec], dict[str, TopicSpec]]:
    data: dict[str, Any] = yaml.safe_load(contract_path().read_text(encoding="utf8"))
    profiles = {
        name: QosSpec(name, str(p["reliability"]), str(p["durability"]), str(p["history"]), int(p["depth"]))
        for name, p in data["qos_profiles"].items()
    }
    tops = {
        name: TopicSpec(
            name=name, type=str(t["type"]), qos=str(t["qos"]), rate=str(t.get("rate", "")),
            producers=tuple(t.get("producers") or ()), consumers=tuple(t.get("consumers") or ()),
            frame=t.get("frame"), fields=dict(t.get("fields") or {}),
        )
        for name, t in data["topics"].items()
    }
    return profiles, tops


def qos_profiles() -> dict[str, QosSpec]:
    """QoS profile name -> QosSpec."""
    return dict(_load()[0])


def topics() -> dict[str, TopicSpec]:
    """Topic name -> TopicSpec, in contract order."""
    return dict(_load()[1])


def topic(name: str) -> TopicSpec:
    """The contract entry of one topic (ParameterError if absent)."""
    tops = _load()[1]
    if name not in tops:
        raise ParameterError("topic", name, "a topic of msg_docs/topics.yaml: " + ", ".join(tops))
    return tops[name]


def qos(profile: str) -> QosSpec:
    """The QoS profile ``profile`` (ParameterError if absent)."""
    profiles = _load()[0]
    if profile not in profiles:
        raise ParameterError("qos", profile, "a profile of msg_docs/topics.yaml: " + ", ".join(profiles))
    return profiles[profile]


def rosbags_qos(profile: str) -> Any:
    """The profile as a :class:`rosbags.interfaces.Qos` (infinite deadline etc.)."""
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

    p = qos(profile)
    inf = QosTime(INFINITE["sec"], INFINITE["nsec"])
    return Qos(
        QosHistory.__members__[p.history.upper()], p.depth,
        QosReliability.__members__[p.reliability.upper()],
        QosDurability.__members__[p.durability.upper()],
        inf, inf, QosLiveliness.AUTOMATIC, inf, False,
    )


def offered_qos_yaml(profile: str) -> str:
    """The YAML text rosbag2 (bag format version 9) stores for one offered profile."""
    p = qos(profile)
    item = {
        "history": p.history, "depth": p.depth, "reliability": p.reliability,
        "durability": p.durability, "deadline": dict(INFINITE), "lifespan": dict(INFINITE),
        "liveliness": "automatic", "liveliness_lease_duration": dict(INFINITE),
        "avoid_ros_namespace_conventions": False,
    }
    out = StringIO()
    yaml.safe_dump([item], out, default_flow_style=False, sort_keys=False)
    return out.getvalue().strip()
