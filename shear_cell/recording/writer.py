"""rosbag2 writer: a thin layer over the rosbags Writer (bag format version 9).

Topics are registered with a QoS profile name of ``msg_docs/topics.yaml``;
messages are written as CDR bytes (see :mod:`shear_cell.recording.messages`
for fast batch serialization). Memory stays flat: rosbags flushes MCAP
chunks of ~1 MiB and sqlite3 pages as it goes.
"""
from __future__ import annotations

import shutil
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from types import TracebackType
from typing import Any, Literal

from shear_cell.errors import BagError
from shear_cell.recording import messages, topics

__all__ = ["STORAGES", "BagWriter", "SCENE_KEY", "SEED_KEY"]

STORAGES: tuple[str, ...] = ("mcap", "sqlite3")
#: custom_data keys of the bag metadata written by shear_cell.
SCENE_KEY = "shear_cell.scene"
SEED_KEY = "shear_cell.seed"

Storage = Literal["mcap", "sqlite3"]


class BagWriter:
    """Write a rosbag2 bag (MCAP or sqlite3), refusing to overwrite.

    Parameters
    ----------
    path : str or Path
        Bag directory to create; must not exist.
    storage : {'mcap', 'sqlite3'}
        Storage plugin (MCAP is the Jazzy default).
    metadata : dict of str to str
        Stored as ``custom_data`` in ``metadata.yaml`` (and in the storage's
        own metadata record); non-string values are converted with ``str``.

    Notes
    -----
    On an exception inside the ``with`` block the partial bag directory is
    removed; on KeyboardInterrupt the bag is closed properly (a valid,
    shorter bag) before the interrupt propagates.

    Examples
    --------
    >>> from shear_cell.recording import messages
    >>> with BagWriter("/tmp/doc_bag", metadata={"note": "x"}) as bag:  # doctest: +SKIP
    ...     bag.add_topic("/clock", messages.CLOCK, "clock")
    ...     bag.write_many("/clock", [0, 1000], messages.clock_cdr([0, 1000]))
    """

    def __init__(self, path: str | Path, storage: Storage = "mcap", *,
                 metadata: Mapping[str, Any] | None = None) -> None:
        from rosbags.rosbag2 import StoragePlugin, Writer

        self.path = Path(path)
        if storage not in STORAGES:
            from shear_cell.errors import ParameterError

            raise ParameterError("storage", storage, "one of " + ", ".join(STORAGES))
        if self.path.exists():
            raise BagError(f"{self.path} exists already; refusing to overwrite it "
                           "(choose another output directory or remove it)")
        plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
        self.storage = storage
        self._writer = Writer(self.path, version=9, storage_plugin=plugin)
        for key, value in (metadata or {}).items():
            self._writer.set_custom_data(str(key), value if isinstance(value, str) else str(value))
        self._connections: dict[str, Any] = {}
        self._types: dict[str, str] = {}
        self._open = False
        self.counts: dict[str, int] = {}

    def __enter__(self) -> BagWriter:
        self.open()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if exc_type is None or issubclass(exc_type, KeyboardInterrupt):
            self.close()
        else:
            self.abort()

    def open(self) -> None:
        """Create the bag directory and the storage file."""
        from rosbags.rosbag2 import WriterError

        try:
            self._writer.open()
        except WriterError as err:
            raise BagError(f"{self.path}: cannot create bag: {err}") from err
        self._open = True

    def close(self) -> None:
        """Finish the storage file and write metadata.yaml."""
        if self._open:
            self._open = False
            self._writer.close()

    def abort(self) -> None:
        """Drop the partial bag (directory removed)."""
        if self._open:
            self._open = False
            self._writer.abort()
            shutil.rmtree(self.path, ignore_errors=True)

    def set_metadata(self, key: str, value: str) -> None:
        """Set one custom_data entry (allowed until close)."""
        self._writer.set_custom_data(key, value)

    def add_topic(self, topic: str, msgtype: str, qos: str) -> None:
        """Register a topic with its type and a QoS profile name of topics.yaml."""
        if topic in self._connections:
            raise BagError(f"{self.path}: topic {topic} added twice")
        self._connections[topic] = self._writer.add_connection(
            topic, msgtype, typestore=messages.typestore(),
            offered_qos_profiles=[topics.rosbags_qos(qos)],
        )
        self._types[topic] = msgtype
        self.counts[topic] = 0

    def add_contract_topic(self, topic: str) -> None:
        """Register a topic with the type and QoS given by msg_docs/topics.yaml."""
        spec = topics.topic(topic)
        self.add_topic(topic, spec.type, spec.qos)

    def _connection(self, topic: str) -> Any:
        try:
            return self._connections[topic]
        except KeyError:
            raise BagError(f"{self.path}: topic {topic} was not added "
                           f"(added: {', '.join(self._connections) or 'none'})") from None

    def write_raw(self, topic: str, t_ns: int, cdr: bytes) -> None:
        """Write one serialized message with log time ``t_ns`` (ns)."""
        self._writer.write(self._connection(topic), int(t_ns), cdr)
        self.counts[topic] += 1

    def write(self, topic: str, t_ns: int, msg: Any) -> None:
        """Serialize a typestore message and write it."""
        self.write_raw(topic, t_ns, messages.serialize(msg, self._types[self._check(topic)]))

    def _check(self, topic: str) -> str:
        self._connection(topic)
        return topic

    def write_many(self, topic: str, t_ns: Iterable[int], cdrs: Sequence[bytes]) -> None:
        """Write many serialized messages of one topic (log times in ns)."""
        conn = self._connection(topic)
        write = self._writer.write
        n = 0
        for stamp, data in zip(t_ns, cdrs, strict=True):
            write(conn, int(stamp), data)
            n += 1
        self.counts[topic] += n

    def write_interleaved(self, items: Iterable[tuple[str, int, bytes]]) -> None:
        """Write (topic, t_ns, cdr) triples in the order given."""
        conns = self._connections
        write = self._writer.write
        for topic, stamp, data in items:
            write(conns[topic] if topic in conns else self._connection(topic), int(stamp), data)
            self.counts[topic] += 1
