"""``recorder`` node: every documented topic into a rosbag2 bag (rosbags writer).

Raw (serialized) subscriptions of every topic of ``msg_docs/topics.yaml``
(reliable, deep queues as documented); the callbacks only buffer the CDR
bytes, which go to :class:`shear_cell.recording.writer.BagWriter` unchanged
and in arrival order, ``batch`` messages (or what is buffered, at least every
``write_period`` of wall time) per bulk ``write_batch``, so the bag holds
exactly what was published.
Log time = the message's header stamp (simulated time) where the type has a
header, else the node's clock at the bulk write. The 1 kHz topics
(:data:`POLLED_TOPICS`) are not dispatched by the executor at all: every
``process_period`` the node takes what their readers hold
(:class:`~shear_cell.nodes.common.PolledSubscription`, ~2 us per message
against ~5-10 us per executor callback). On SIGINT/SIGTERM the
recorder first drains its input (messages still arriving from nodes stopped
before it), then finalizes the bag (``on_shutdown``). Gaps in the
ground-truth stamps (period 1/output.rate of the latched scene) are
counted as drops on /diagnostics.
"""
from __future__ import annotations

import os
import time
from typing import Any

import numpy as np

from shear_cell.nodes.common import READY_NS, Param, ShearCellNode, run, topics_of

HEADER_FIRST = {"sensor_msgs/msg/JointState", "geometry_msgs/msg/WrenchStamped",
                "geometry_msgs/msg/TwistStamped", "std_msgs/msg/Header",
                "diagnostic_msgs/msg/DiagnosticArray", "rosgraph_msgs/msg/Clock"}
"""Types whose serialized form starts with a stamp (header, or Clock's clock field)."""

PACED_TOPICS = ("/ground_truth/joint_states", "/ground_truth/friction", "/encoder/joint_states",
                "/torque/estimate", "/torque/plate_velocity")
"""High-rate inputs whose stamps define the recorder's progress (min over them): a
backlog on any of them holds plate_sim back before a writer's history (depth 1000) can
overwrite unacknowledged samples."""

POLLED_TOPICS = PACED_TOPICS + ("/torque/angle_grid",)
"""Topics taken in batches every ``process_period`` (with ``poll``), not by callbacks."""


class Recorder(ShearCellNode):
    """Records every documented topic into a rosbag2 bag."""

    NAME = "recorder"
    PARAMS = (
        Param("path", "", "output bag directory (must not exist); '' = ./shear_cell_<UTC time>",
              read_only=True),
        Param("storage", "mcap", "rosbag2 storage plugin", choices=("mcap", "sqlite3"), read_only=True),
        Param("topics", [""], "topics to record; [''] = every topic of msg_docs/topics.yaml",
              read_only=True),
        Param("batch", 300, "messages buffered before one bulk write (larger = cheaper, later)",
              low=1, high=100_000, read_only=True),
        Param("process_period", 0.005, "wall-clock period of polling and bulk writes (s)",
              low=0.0005, high=1.0, read_only=True),
        Param("write_period", 0.02, "longest wall time between bulk writes when fewer than batch "
              "messages are buffered (s); bounds the recorder's progress latency", low=0.0,
              high=10.0, read_only=True),
        Param("poll", True, "take the 1 kHz topics in batches (no executor callback per "
              "message) rather than by callbacks", read_only=True),
    )

    def __init__(self) -> None:
        super().__init__()
        from shear_cell.recording.writer import BagWriter
        path = self.p["path"] or time.strftime("shear_cell_%Y%m%d_%H%M%S", time.gmtime())
        self.path = os.path.abspath(path)
        wanted = [t for t in self.p["topics"] if t]
        documented = topics_of(self.NAME, "consumers", self.contract)
        if wanted:
            unknown = sorted(set(wanted) - set(documented))
            if unknown:
                raise ValueError(f"topics={unknown} is not allowed: expected topics of "
                                 f"msg_docs/topics.yaml {documented}")
        topics = wanted or documented
        self.writer = BagWriter(self.path, storage=self.p["storage"],
                                metadata={"producer": "shear_cell recorder",
                                          "graph_nodes": ",".join(self.graph)})
        self.writer.__enter__()
        self._closed = False
        self._gt_period_ns: int | None = None
        self._gt_prev: int | None = None
        self._paced = [t for t in PACED_TOPICS if t in topics and any(
            n in self.graph for n in self.contract["topics"][t]["producers"])]
        self._topics = list(topics)
        self._stamped = np.array([self.contract["topics"][t]["type"] in HEADER_FIRST for t in topics])
        self._last = np.full(len(topics), np.iinfo(np.int64).min, dtype=np.int64)
        self._paced_idx = np.array([topics.index(t) for t in self._paced], dtype=np.int64)
        self._gt_idx = topics.index("/ground_truth/joint_states") if "/ground_truth/joint_states" in topics \
            else -1
        self._scene_idx = topics.index("/shear_cell/scene") if "/shear_cell/scene" in topics else -1
        self._buf_idx: list[int] = []
        self._buf_cdr: list[bytes] = []
        self._batch = int(self.p["batch"])
        self._write_period = float(self.p["write_period"])
        self._written = 0.0
        self._polled: list[tuple[int, Any]] = []
        for k, topic in enumerate(topics):
            spec = self.contract["topics"][topic]
            self.writer.add_topic(topic, spec["type"], spec["qos"])
            qos = spec["qos"] if spec["qos"] in spec.get("subscriber_qos", [spec["qos"]]) else None
            if topic in POLLED_TOPICS and self.p["poll"]:
                try:
                    self._polled.append((k, self.polled_subscription(topic, qos=qos)))
                    continue
                except Exception as err:
                    self.get_logger().warning(f"{topic}: polled subscription failed ({err}); "
                                              "using a callback")
            self.subscription(topic, self._callback(k), raw=True, qos=qos)
        self._timer = self.create_timer(self.p["process_period"], self._flush, clock=self._wall)
        self.get_logger().info(f"recording {len(topics)} topics to {self.path} ({self.p['storage']})")

    def _callback(self, k: int) -> Any:
        add_idx, add_cdr = self._buf_idx.append, self._buf_cdr.append
        batch, flush = self._batch, self._flush
        buf = self._buf_cdr

        def cb(cdr: bytes) -> None:
            add_idx(k)
            add_cdr(cdr)
            if len(buf) >= batch:
                flush()

        return cb

    def input_count(self) -> int:
        return sum(self.counters.received.values()) + len(self._buf_cdr)

    def _poll(self) -> None:
        for k, sub in self._polled:
            got = sub.take()
            if got:
                self._buf_idx.extend([k] * len(got))
                self._buf_cdr.extend(got)

    def _flush(self, poll: bool = True) -> None:
        """Take what the polled subscriptions hold, write the buffer (one bulk write), account."""
        if self._closed:
            return
        if poll:
            self._poll()
        if not self._buf_cdr:
            return
        now = time.monotonic()
        if poll and len(self._buf_cdr) < self._batch and now - self._written < self._write_period:
            return  # small batches: wait (a bulk write has a fixed cost of a few ms)
        self._written = now
        idx = np.array(self._buf_idx, dtype=np.int64)
        cdrs = self._buf_cdr[:]
        self._buf_idx.clear()
        self._buf_cdr.clear()
        t_ns = np.full(idx.size, max(self.get_clock().now().nanoseconds, 0), dtype=np.int64)
        stamped = self._stamped[idx]
        if stamped.any():
            sel = np.flatnonzero(stamped)
            heads = np.frombuffer(b"".join([cdrs[i][4:12] for i in sel.tolist()]),
                                  dtype=[("sec", "<i4"), ("nanosec", "<u4")])
            t_ns[sel] = heads["sec"].astype(np.int64) * 1_000_000_000 + heads["nanosec"]
        log_ns = np.maximum(t_ns, 0)  # log times >= 0 (progress 'ready' is -1 s)
        try:
            self.writer.write_batch(self._topics, idx, log_ns, cdrs)
        except Exception as err:
            self.error(f"cannot write {idx.size} message(s) at {int(log_ns[0])} ns: {err}")
            return
        counts = np.bincount(idx, minlength=len(self._topics))
        rec = self.counters.received
        for k in np.flatnonzero(counts).tolist():
            rec[self._topics[k]] += int(counts[k])
        if self._scene_idx >= 0 and self._gt_period_ns is None and counts[self._scene_idx]:
            self._read_scene(cdrs[int(np.flatnonzero(idx == self._scene_idx)[0])])
        if self._gt_idx >= 0 and counts[self._gt_idx]:
            self._check_gaps(t_ns[idx == self._gt_idx])
        # last stamp per topic (messages of one topic arrive in stamp order)
        order = np.flatnonzero(stamped)
        if order.size:
            last_pos = np.zeros(len(self._topics), dtype=np.int64) - 1
            last_pos[idx[order]] = order   # later positions overwrite earlier ones
            have = last_pos >= 0
            self._last[have] = t_ns[last_pos[have]]
        if self._paced_idx.size:
            lo = int(self._last[self._paced_idx].min())
            if lo > np.iinfo(np.int64).min:
                self.report_progress(lo)

    def _read_scene(self, cdr: bytes) -> None:
        from rclpy.serialization import deserialize_message
        from std_msgs.msg import String

        from shear_cell.scenes import scene_from_yaml
        try:
            scene, _ = scene_from_yaml(deserialize_message(cdr, String).data)
            self._gt_period_ns = int(round(1e9 / scene.output.rate))
        except Exception as err:
            self.error(f"cannot parse /shear_cell/scene: {err}")

    def _check_gaps(self, t_ns: np.ndarray) -> None:
        if self._gt_period_ns is None:
            return
        prev = self._gt_prev if self._gt_prev is not None else int(t_ns[0]) - self._gt_period_ns
        self._gt_prev = int(t_ns[-1])
        steps = np.round(np.diff(np.concatenate([[prev], t_ns])) / self._gt_period_ns)
        missing = int(np.sum(steps[steps > 1] - 1))
        if missing > 0:
            self.counters.drops += missing
            self.error(f"/ground_truth/joint_states: {missing} message(s) missing before "
                       f"t={int(t_ns[-1])} ns")

    def ready_extra(self) -> bool:
        # all producers of recorded topics are matched (checked by unmatched()); progress is
        # reported from the paced topics only once each has delivered a message.
        return True

    def diagnostic_values(self) -> dict[str, Any]:
        return {"bag": self.path, "progress (ns)": self._progress_ns if self._progress_ns is not None
                else READY_NS}

    def finish(self) -> None:
        self._poll()
        self._flush(poll=False)

    def on_shutdown(self) -> None:
        self._flush(poll=False)  # the context may be shut down: write what was taken
        if not self._closed:
            self._closed = True
            self.writer.__exit__(None, None, None)
            total = sum(self.counters.received.values())
            print(f"recorder: bag {self.path} finalized ({total} messages)", flush=True)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``recorder`` executable."""
    return run(Recorder, argv)


if __name__ == "__main__":
    raise SystemExit(main())

__all__ = ["Recorder", "main"]
