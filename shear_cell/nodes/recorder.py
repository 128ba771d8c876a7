"""``recorder`` node: every documented topic of its cell into a rosbag2 bag (rosbags writer).

Raw (serialized) subscriptions of every topic of ``msg_docs/topics.yaml``,
resolved under the recorder's namespace (``/cell2/encoder/joint_states``;
``/diagnostics`` is global, so every cell's bag holds the whole graph's
diagnostics, each status named by its fully qualified node name), reliable
with deep queues as documented. What arrives goes to
:class:`shear_cell.recording.writer.BagWriter` unchanged, ``batch``
messages (or what is buffered, at least every ``write_period`` of wall time)
per bulk ``write_batch``, so the bag holds exactly what was published.
Log time = the message's header stamp (simulated time) where the type has a
header, else the node's clock at the bulk write. The 1 kHz topics
(:data:`POLLED_TOPICS`) are not dispatched by the executor at all: every
``process_period`` the node takes what their readers hold
(:class:`~shear_cell.nodes.io.BatchedInput`). The bag's metadata
(``custom_data``) records the namespace and, once it arrives, the latched
scene and seed (``shear_cell.scene``, ``shear_cell.seed``, as ``shear-cell
simulate`` writes them). On SIGINT/SIGTERM the recorder first drains its
input (messages still arriving from nodes stopped before it), then
finalizes the bag. Gaps in the ground-truth stamps (period 1/output.rate of
the scene) are counted as drops on /diagnostics.
"""
from __future__ import annotations

import os
import time
from typing import Any

import numpy as np
from numpy.typing import NDArray
from rclpy.serialization import deserialize_message
from std_msgs.msg import String

from shear_cell.errors import ParameterError, ShearCellError
from shear_cell.nodes import tables
from shear_cell.nodes.base import ShearCellNode
from shear_cell.nodes.entry import run
from shear_cell.nodes.flow import READY_NS
from shear_cell.nodes.io import BatchedInput
from shear_cell.recording import topics
from shear_cell.recording.writer import SCENE_KEY, SEED_KEY, BagWriter
from shear_cell.scenes import scene_from_yaml

NAMESPACE_KEY = "shear_cell.namespace"
"""custom_data key of the bag metadata: the namespace of the recorded cell ('/' = none)."""

HEADER_FIRST = {"sensor_msgs/msg/JointState", "geometry_msgs/msg/WrenchStamped",
                "geometry_msgs/msg/TwistStamped", "std_msgs/msg/Header",
                "diagnostic_msgs/msg/DiagnosticArray", "rosgraph_msgs/msg/Clock"}
"""Types whose serialized form starts with a stamp (header, or Clock's clock field)."""

PACED_TOPICS = ("ground_truth/joint_states", "ground_truth/friction", "encoder/joint_states",
                "torque/estimate", "torque/plate_velocity")
"""High-rate inputs whose stamps define the recorder's progress (min over them): a
backlog on any of them holds plate_sim back before a writer's history (depth 1000) can
overwrite unacknowledged samples."""

POLLED_TOPICS = (*PACED_TOPICS, "torque/angle_grid")
"""Topics taken in batches every ``process_period`` (with ``poll``), not by callbacks."""

GT = "ground_truth/joint_states"
SCENE = "shear_cell/scene"


class Recorder(ShearCellNode):
    """Records every documented topic of its cell into a rosbag2 bag."""

    NAME = "recorder"
    PARAMS = tables.RECORDER

    def __init__(self) -> None:
        super().__init__()
        path = self.p["path"] or time.strftime("shear_cell_%Y%m%d_%H%M%S", time.gmtime())
        self.path = os.path.abspath(path)
        documented = [t.name for t in topics.topics_of(self.NAME, "consumers")]
        wanted = [str(t) for t in self.p["topics"] if t]
        chosen = []
        for name in wanted:
            try:
                spec = topics.topic(name, self.get_namespace())
            except ParameterError:
                spec = None
            if spec is None or spec.name not in documented:
                raise ParameterError("topics", wanted, f"topics of msg_docs/topics.yaml {documented}")
            chosen.append(spec.name)
        names = chosen or documented
        self.writer = BagWriter(self.path, storage=self.p["storage"],
                                metadata={"producer": "shear_cell recorder", "graph_nodes": ",".join(self.graph),
                                          NAMESPACE_KEY: self.get_namespace()})
        self.writer.__enter__()
        self._closed = False
        self._gt_period_ns: int | None = None
        self._gt_prev: int | None = None
        self._batch = int(self.p["batch"])
        self._write_period = float(self.p["write_period"])
        self._written = 0.0
        self._inputs_by_index: list[BatchedInput] = []
        self._resolved: list[str] = []
        for name in names:
            spec = topics.topic(name)
            qos = spec.qos if spec.qos in spec.subscriber_qos else None
            inp = self.batched_input(name, self._on_full, qos=qos,
                                     poll=bool(self.p["poll"]) and name in POLLED_TOPICS, batch=self._batch)
            self._inputs_by_index.append(inp)
            self._resolved.append(inp.topic_name)
            self.writer.add_topic(inp.topic_name, spec.type, spec.qos)
        self._names = names
        self._stamped = np.array([topics.topic(n).type in HEADER_FIRST for n in names])
        self._last = np.full(len(names), np.iinfo(np.int64).min, dtype=np.int64)
        paced = [n for n in PACED_TOPICS if n in names and any(
            p in self.graph for p in topics.topic(n).producers)]
        self._paced_idx = np.array([names.index(n) for n in paced], dtype=np.int64)
        self._gt_idx = names.index(GT) if GT in names else -1
        self._scene_idx = names.index(SCENE) if SCENE in names else -1
        self._scene_seen = False
        self._pending: list[tuple[int, list[bytes]]] = []
        self.create_timer(self.p["process_period"], self._flush, clock=self._wall)
        self.log_info(f"recording {len(names)} topics to {self.path} ({self.p['storage']})")

    def _on_full(self) -> None:
        self._flush()

    def _take(self) -> None:
        for k, inp in enumerate(self._inputs_by_index):
            got = inp.take()
            if got:
                self._pending.append((k, got))

    def _flush(self, poll: bool = True) -> None:
        """Take what the inputs hold, write the buffer (one bulk write), account."""
        if self._closed:
            return
        if poll:
            self._take()
        if not self._pending:
            return
        n = sum(len(c) for _, c in self._pending)
        now = time.monotonic()
        if poll and n < self._batch and now - self._written < self._write_period:
            return  # small batches: wait (a bulk write has a fixed cost of a few ms)
        self._written = now
        idx = np.concatenate([np.full(len(c), k, dtype=np.int64) for k, c in self._pending])
        cdrs = [cdr for _, c in self._pending for cdr in c]
        self._pending = []
        t_ns = np.full(idx.size, max(self.now_ns(), 0), dtype=np.int64)
        stamped = self._stamped[idx]
        if stamped.any():
            sel = np.flatnonzero(stamped)
            t_ns[sel] = BatchedInput.stamps([cdrs[i] for i in sel.tolist()])
        log_ns = np.maximum(t_ns, 0)  # log times >= 0 (progress 'ready' is -1 s)
        try:
            self.writer.write_batch(self._resolved, idx, log_ns, cdrs)
        except Exception as err:
            self.error(f"cannot write {idx.size} message(s) at {int(log_ns[0])} ns: {err}", key="write")
            return
        counts = np.bincount(idx, minlength=len(self._names))
        if self._scene_idx >= 0 and not self._scene_seen and counts[self._scene_idx]:
            self._read_scene(cdrs[int(np.flatnonzero(idx == self._scene_idx)[0])])
        if self._gt_idx >= 0 and counts[self._gt_idx]:
            self._check_gaps(t_ns[idx == self._gt_idx])
        self._account(idx, t_ns, stamped)

    def _account(self, idx: NDArray[np.int64], t_ns: NDArray[np.int64], stamped: NDArray[np.bool_]) -> None:
        # last stamp per topic (messages of one topic arrive in stamp order)
        order = np.flatnonzero(stamped)
        if order.size:
            last_pos = np.zeros(len(self._names), dtype=np.int64) - 1
            last_pos[idx[order]] = order   # later positions overwrite earlier ones
            have = last_pos >= 0
            self._last[have] = t_ns[last_pos[have]]
        if self._paced_idx.size:
            lo = int(self._last[self._paced_idx].min())
            if lo > np.iinfo(np.int64).min:
                self.report_progress(lo)

    def _read_scene(self, cdr: bytes) -> None:
        self._scene_seen = True
        try:
            text = str(deserialize_message(cdr, String).data)
            scene, seed = scene_from_yaml(text)
        except (ShearCellError, ValueError, TypeError) as err:
            self.error(f"cannot parse {SCENE}: {err}", key="scene")
            return
        self._gt_period_ns = round(1e9 / scene.output.rate)
        self.writer.set_metadata(SCENE_KEY, text)
        if seed is not None:
            self.writer.set_metadata(SEED_KEY, str(seed))

    def _check_gaps(self, t_ns: NDArray[np.int64]) -> None:
        if self._gt_period_ns is None:
            return
        prev = self._gt_prev if self._gt_prev is not None else int(t_ns[0]) - self._gt_period_ns
        self._gt_prev = int(t_ns[-1])
        steps = np.round(np.diff(np.concatenate([[prev], t_ns])) / self._gt_period_ns)
        missing = int(np.sum(steps[steps > 1] - 1))
        if missing > 0:
            self.counters.drops += missing
            self.error(f"{GT}: {missing} message(s) missing before t={int(t_ns[-1])} ns", key="gt gaps")

    def diagnostic_values(self) -> dict[str, Any]:
        return {"bag": self.path, "progress (ns)": self._progress_ns if self._progress_ns is not None
                else READY_NS}

    def finish(self) -> None:
        self._take()
        self._flush(poll=False)

    def on_shutdown(self) -> None:
        self._flush(poll=False)  # the context may be shut down: write what was taken
        if not self._closed:
            self._closed = True
            self.writer.__exit__(None, None, None)
            total = sum(self.received().values())
            print(f"recorder: bag {self.path} finalized ({total} messages)", flush=True)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``recorder`` executable."""
    return run(Recorder, argv)


if __name__ == "__main__":
    raise SystemExit(main())

__all__ = ["NAMESPACE_KEY", "Recorder", "main"]
