"""The topic contract (``msg_docs/topics.yaml``) as Python values: the one loader.

Every reader of the contract (the nodes, the recorder, the bag writer and
reader, the offline simulator, the tests) goes through this module; the YAML
is found by :func:`contract_path` (``$SHEAR_CELL_TOPICS``, else
:func:`shear_cell.share.share_path`: the source tree, then the ament share
directories). No rclpy import: QoS profiles are given as plain strings, as
rosbags :class:`~rosbags.interfaces.Qos` values and as the YAML text rosbag2
stores in ``offered_qos_profiles``.

Names: the contract names a cell's topics *relative* (``encoder/joint_states``),
so a ROS namespace moves a whole cell (``/cell2/encoder/joint_states``);
``/clock`` and ``/diagnostics`` are global. :func:`topics` and :func:`topic`
use the names resolved in a namespace, the root namespace by default, where
they are the absolute names bags have always carried (``/encoder/joint_states``,
the constants below).
"""
from __future__ import annotations

import functools
import os
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from io import StringIO
from pathlib import Path
from typing import Any

import yaml
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

from shear_cell.errors import ParameterError, ShearCellError
from shear_cell.share import share_candidates

__all__ = [
    "CLOCK",
    "DIAGNOSTICS",
    "ENCODER",
    "GT_FRICTION",
    "GT_JOINTS",
    "MOTOR_COMMAND",
    "PROGRESS",
    "SCENE",
    "QosSpec",
    "TopicSpec",
    "bag_namespace",
    "contract_path",
    "expected_peers",
    "infrastructure_topics",
    "normalize_namespace",
    "offered_qos_yaml",
    "qos",
    "qos_profiles",
    "resolve",
    "rosbags_qos",
    "topic",
    "topics",
    "topics_of",
]

# Resolved in the root namespace (the names of a bag recorded without a namespace).
CLOCK = "/clock"
DIAGNOSTICS = "/diagnostics"
SCENE = "/shear_cell/scene"
PROGRESS = "/shear_cell/progress"
MOTOR_COMMAND = "/motor/command"
GT_JOINTS = "/ground_truth/joint_states"
GT_FRICTION = "/ground_truth/friction"
ENCODER = "/encoder/joint_states"

#: rosbag2's encoding of an infinite (default) QoS duration.
INFINITE = {"sec": 9223372036, "nsec": 854775807}

_SEGMENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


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
    """One topic of the contract.

    Attributes
    ----------
    name : str
        The contract name: relative (``encoder/joint_states``, resolved under
        the node's namespace) or global (``/clock``, ``/diagnostics``).
    type : str
        Message type, ``pkg/msg/Type``.
    qos : str
        QoS profile of the publishers (a key of :func:`qos_profiles`).
    subscriber_qos : tuple of str
        Profiles a subscriber may use (``(qos,)`` unless the contract lists more).
    rate, frame, fields
        Documentation: nominal rate, header frame_id (None: empty), fields used
        with their units.
    producers, consumers : tuple of str
        Node names (and ``simulate``, the offline simulator) publishing / subscribing.
    """

    name: str
    type: str
    qos: str
    rate: str
    producers: tuple[str, ...]
    consumers: tuple[str, ...]
    frame: str | None
    fields: Mapping[str, str]
    subscriber_qos: tuple[str, ...] = ()

    @property
    def is_global(self) -> bool:
        """True for a global name (``/clock``, ``/diagnostics``): no namespace applies."""
        return self.name.startswith("/")

    def resolved(self, namespace: str = "/") -> str:
        """The fully qualified name under ``namespace``."""
        return resolve(self.name, namespace)


def contract_path() -> Path:
    """Path of topics.yaml: ``$SHEAR_CELL_TOPICS``, the source tree, then the ament share dirs."""
    return _contract_path(os.environ.get("SHEAR_CELL_TOPICS"), os.environ.get("AMENT_PREFIX_PATH", ""))


@functools.lru_cache(maxsize=8)
def _contract_path(env: str | None, ament_prefix_path: str) -> Path:
    """:func:`contract_path` for one environment (looked up once: the nodes ask at every tick)."""
    candidates = [Path(env)] if env else []
    candidates += share_candidates("msg_docs", "topics.yaml")
    for path in candidates:
        if path.is_file():
            return path
    raise ShearCellError("msg_docs/topics.yaml not found in: " + ", ".join(str(p) for p in candidates))


def normalize_namespace(namespace: str) -> str:
    """``''``/``'/'`` -> ``'/'``; ``'cell2'``, ``'/cell2/'`` -> ``'/cell2'`` (ParameterError if invalid).

    A namespace is ``/``-separated segments of letters, digits and ``_``, none
    starting with a digit (the ROS 2 name rules).
    """
    parts = [p for p in str(namespace).strip().split("/") if p]
    for part in parts:
        if not _SEGMENT.fullmatch(part):
            raise ParameterError("namespace", namespace, "ROS name segments of letters, digits and '_' "
                                 "separated by '/', none starting with a digit (e.g. /cell2)")
    return "/" + "/".join(parts)


def resolve(name: str, namespace: str = "/") -> str:
    """Fully qualified topic name of a contract name under ``namespace`` (global names unchanged)."""
    if name.startswith("/"):
        return name
    ns = normalize_namespace(namespace)
    return f"{ns.rstrip('/')}/{name}"


@functools.lru_cache(maxsize=4)
def _load(path: str) -> tuple[dict[str, QosSpec], dict[str, TopicSpec], tuple[str, ...]]:
    try:
        data: dict[str, Any] = yaml.safe_load(Path(path).read_text(encoding="utf8"))
        profiles = {
            name: QosSpec(name, str(p["reliability"]), str(p["durability"]), str(p["history"]), int(p["depth"]))
            for name, p in data["qos_profiles"].items()
        }
        tops = {
            str(name): TopicSpec(
                name=str(name), type=str(t["type"]), qos=str(t["qos"]), rate=str(t.get("rate", "")),
                producers=tuple(t.get("producers") or ()), consumers=tuple(t.get("consumers") or ()),
                frame=t.get("frame"), fields=dict(t.get("fields") or {}),
                subscriber_qos=tuple(t.get("subscriber_qos") or (t["qos"],)),
            )
            for name, t in data["topics"].items()
        }
        infra = tuple(data.get("infrastructure_topics") or ())
    except (OSError, yaml.YAMLError, KeyError, TypeError, AttributeError) as err:
        raise ShearCellError(f"{path}: not a valid topic contract: {err}") from err
    return profiles, tops, infra


def _contract() -> tuple[dict[str, QosSpec], dict[str, TopicSpec], tuple[str, ...]]:
    return _load(str(contract_path()))


def qos_profiles() -> dict[str, QosSpec]:
    """QoS profile name -> QosSpec."""
    return dict(_contract()[0])


def infrastructure_topics() -> tuple[str, ...]:
    """Topics every rclpy node creates by itself (``/rosout``, ``/parameter_events``): not contract topics."""
    return _contract()[2]


def topics(namespace: str = "/") -> dict[str, TopicSpec]:
    """Fully qualified name under ``namespace`` -> TopicSpec, in contract order.

    In the root namespace (the default) the names are those of a bag recorded
    without a namespace: ``/encoder/joint_states``, ``/clock``, ...
    """
    return {spec.resolved(namespace): spec for spec in _contract()[1].values()}


def topic(name: str, namespace: str = "/") -> TopicSpec:
    """The contract entry of one topic: its contract name or its name resolved under ``namespace``.

    Raises
    ------
    ParameterError
        No such topic in the contract.
    """
    tops = _contract()[1]
    if name in tops:
        return tops[name]
    resolved = topics(namespace)
    if name in resolved:
        return resolved[name]
    raise ParameterError("topic", name, "a topic of msg_docs/topics.yaml: " + ", ".join(resolved))


def topics_of(node: str, role: str) -> list[TopicSpec]:
    """Topics ``node`` publishes (``role='producers'``) or subscribes to (``'consumers'``), in contract order."""
    if role not in ("producers", "consumers"):
        raise ParameterError("role", role, "'producers' or 'consumers'")
    return [t for t in _contract()[1].values() if node in getattr(t, role)]


def expected_peers(node: str, name: str, role: str, graph: Sequence[str]) -> list[str]:
    """Nodes of ``graph`` other than ``node`` in ``role`` (producers/consumers) of topic ``name``."""
    spec = topic(name)
    return [n for n in getattr(spec, role) if n in graph and n != node]


def bag_namespace(topic_names: Iterable[str]) -> str:
    """The cell namespace of a bag, from its topic names (``'/'`` when recorded without one).

    The namespace under which ``shear_cell/scene`` or ``encoder/joint_states``
    appears (a recorder under ``/cell2`` writes ``/cell2/encoder/joint_states``).

    Raises
    ------
    ParameterError
        Several cells in one bag (say which with an explicit namespace).
    """
    found = set()
    for full in topic_names:
        for rel in ("shear_cell/scene", "encoder/joint_states"):
            if full == f"/{rel}":
                found.add("/")
            elif full.endswith(f"/{rel}"):
                found.add(full[: -len(rel) - 1])
    if len(found) > 1:
        raise ParameterError("namespace", sorted(found), "one cell per bag (give the namespace explicitly)")
    return found.pop() if found else "/"


def qos(profile: str) -> QosSpec:
    """The QoS profile ``profile`` (ParameterError if absent)."""
    profiles = _contract()[0]
    if profile not in profiles:
        raise ParameterError("qos", profile, "a profile of msg_docs/topics.yaml: " + ", ".join(profiles))
    return profiles[profile]


def rosbags_qos(profile: str) -> Qos:
    """The profile as a :class:`rosbags.interfaces.Qos` (infinite deadline etc.)."""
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
