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
simulate`` writes them). Gaps in the ground-truth stamps (period
1/output.rate of the scene) are counted as drops on /diagnostics.

Nothing recorded is lost, whatever ends the recorder:

- SIGINT/SIGTERM (or the end of the bringup / launch process that started
  it): the recorder drains its input until the nodes upstream have exited
  (they deliver what they still hold first, whatever order they were
  stopped in), then finalizes the bag; a second signal skips the rest of
  the drain and finalizes what was taken;
- SIGKILL, a crash: the writer closes an MCAP chunk (or commits) at least
  every ``flush_period`` of wall time, also when no message comes, and
  ``metadata.yaml`` is there from the start: ``shear-cell bag recover DIR``
  (bringup does it itself) keeps everything written up to ~``flush_period``
  before the death;
- a failed write (disk full, file size limit): the writer keeps what was
  complete and finishes the file; the recorder stops recording, says what
  was kept on its log, on stdout (``recorder: recording stopped: ...``) and on
  /diagnostics (ERROR), and exits with code :data:`RECORDING_FAILED_EXIT`,
  so bringup, the launch file or plate_sim's supervision end the run.
"""
from __future__ import annotations

import os
import time
from typing import Any

import numpy as np
from numpy.typing import NDArray
from rclpy.serialization import deserialize_message
from std_msgs.msg import String

from shear_cell.errors import BagError, ParameterError, ShearCellError
from shear_cell.nodes import tables
from shear_cell.nodes.base import ShearCellNode
from shear_cell.nodes.entry import run
from shear_cell.nodes.flow import READY_NS
from shear_cell.nodes.io import BatchedInput
from shear_cell.nodes.stopping import RECORDING_FAILED_EXIT
from shear_cell.recording import topics
from shear_cell.recording.writer import NAMESPACE_KEY, SCENE_KEY, SEED_KEY, BagWriter
from shear_cell.scenes import scene_from_yaml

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
NOT_DRAINED = ("/diagnostics", "shear_cell/progress", "/clock", SCENE)
"""Inputs whose producers the stop does not wait for (every node has them, or they hold no data)."""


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
        compression = None if self.p["compression"] == "auto" else str(self.p["compression"])
        self.writer = BagWriter(self.path, storage=self.p["storage"], compression=compression,
                                flush_period=float(self.p["flush_period"]),
                                metadata={"producer": "shear_cell recorder", "graph_nodes": ",".join(self.graph),
                                          NAMESPACE_KEY: self.get_namespace()})
        self.writer.__enter__()
        self._closed = False
        self.failure = ""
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
        self._drained = [inp for name, inp in zip(names, self._inputs_by_index, strict=True)
                         if name not in NOT_DRAINED]
        self._names = names
        self._stamped = np.array([topics.topic(n).type in HEADER_FIRST for n in names])
        self._last = np.full(len(names), np.iinfo(np.int64).min, dtype=np.int64)
        paced = [n for n in PACED_TOPICS if n in names and any(
            p in self.graph for p in topics.topic(n).producers)]
        self._paced_idx = np.array([names.index(n) for n in paced], dtype=np.int64)
        self._gt_idx = names.index(GT) if GT in names else -1
        self._scene_idx = names.index(SCENE) if SCENE in names else -1
        self._scene_seen = False
        self._pending: list[tuple[int, list[bytes], NDArray[np.int64] | None]] = []
        self.create_timer(self.p["process_period"], self._flush, clock=self._wall)
        self.log_info(f"recording {len(names)} topics to {self.path} ({self.p['storage']})")

    def _on_full(self) -> None:
        self._flush()

    def _take(self) -> None:
        """Take what the inputs hold (with the header stamps) and report progress at once: what is
        out of the readers' histories cannot be overwritten any more, so flow control need not
        wait for the bulk write (at most ``batch`` messages or ``write_period`` later)."""
        took = False
        for k, inp in enumerate(self._inputs_by_index):
            got = inp.take()
            if got:
                stamps = BatchedInput.stamps(got) if self._stamped[k] else None
                if stamps is not None:
                    self._last[k] = stamps[-1]   # messages of one topic arrive in stamp order
                self._pending.append((k, got, stamps))
                took = True
        if took and self._paced_idx.size:
            lo = int(self._last[self._paced_idx].min())
            if lo > np.iinfo(np.int64).min:
                self.report_progress(lo)

    def drain_inputs(self) -> list[BatchedInput]:
        return self._drained

    def _flush(self, poll: bool = True) -> None:
        """Take what the inputs hold, write the buffer (one bulk write), account."""
        if self._closed:
            return
        if poll:
            self._take()
        if not self._pending:
            try:
                self.writer.flush_if_due()   # idle input: the open chunk still reaches the file in time
            except (BagError, OSError, ValueError) as err:
                self._fail(err)
            return
        n = sum(len(c) for _, c, _ in self._pending)
        now = time.monotonic()
        if poll and n < self._batch and now - self._written < self._write_period:
            return  # small batches: wait (a bulk write has a fixed cost of a few ms)
        self._written = now
        idx = np.concatenate([np.full(len(c), k, dtype=np.int64) for k, c, _ in self._pending])
        cdrs = [cdr for _, c, _ in self._pending for cdr in c]
        now_ns = max(self.now_ns(), 0)   # log time of messages without a header
        t_ns = np.concatenate([s if s is not None else np.full(len(c), now_ns, dtype=np.int64)
                               for _, c, s in self._pending])
        self._pending = []
        log_ns = np.maximum(t_ns, 0)  # log times >= 0 (progress 'ready' is -1 s)
        try:
            self.writer.write_batch(self._resolved, idx, log_ns, cdrs)
        except Exception as err:  # a writer that cannot write any more: stop, keep what is in the bag
            self._fail(err, f"{idx.size} message(s) from t = {int(log_ns.min()) / 1e9:.3f} s not written")
            return
        counts = np.bincount(idx, minlength=len(self._names))
        if self._scene_idx >= 0 and not self._scene_seen and counts[self._scene_idx]:
            self._read_scene(cdrs[int(np.flatnonzero(idx == self._scene_idx)[0])])
        if self._gt_idx >= 0 and counts[self._gt_idx]:
            self._check_gaps(t_ns[idx == self._gt_idx])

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

    def _fail(self, err: Exception, lost: str = "") -> None:
        """The bag cannot be written any more: stop recording, say so everywhere, exit."""
        self._closed = True
        self._pending = []
        try:
            self.writer.close()   # nothing to do after the writer's own failure; else finish the file
        except BagError as close_err:
            err = close_err
        self.failure = f"recording stopped: {err}" + (f" ({lost})" if lost else "")
        self.counters.errors += 1
        self.counters.last_error = self.failure
        self.log_error(self.failure)
        print(f"recorder: {self.failure}", flush=True)
        self._publish_diagnostics()          # ERROR, with what was kept, before the node goes
        self.wait_acked([self._diag_pub], timeout=1.0)
        self.exit_code = RECORDING_FAILED_EXIT
        self.context.try_shutdown()

    def diagnostic_values(self) -> dict[str, Any]:
        return {"bag": self.path, "progress (ns)": self._progress_ns if self._progress_ns is not None
                else READY_NS, "recording": "stopped" if self.failure else "yes"}

    def finish(self) -> None:
        if not self._closed:
            self._take()
            self._flush(poll=False)

    def on_shutdown(self) -> None:
        self._flush(poll=False)  # the context may be shut down: write what was taken
        if not self._closed:
            self._closed = True
            try:
                self.writer.close()
            except BagError as err:
                self.failure = f"recording stopped: {err}"
                self.exit_code = RECORDING_FAILED_EXIT
                print(f"recorder: {self.failure}", flush=True)
                return
            total = sum(self.writer.counts.values())
            print(f"recorder: bag {self.path} finalized ({total} messages)", flush=True)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``recorder`` executable."""
    return run(Recorder, argv)


if __name__ == "__main__":
    raise SystemExit(main())

__all__ = ["Recorder", "main"]
