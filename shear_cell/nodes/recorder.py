"""``recorder`` node: every documented topic into a rosbag2 bag (rosbags writer).

Raw (serialized) subscriptions of every topic of ``msg_docs/topics.yaml``
(reliable, deep queues as documented); the CDR bytes go to
:class:`shear_cell.recording.writer.BagWriter` unchanged (``write_raw``), so
the bag holds exactly what was published. Log time = the message's header
stamp (simulated time) where the type has a header, else the node's clock.
The bag is finalized on SIGINT/SIGTERM (``on_shutdown``). Gaps in the
ground-truth stamps (period 1/output.rate of the latched scene) are
counted as drops on /diagnostics.
"""
from __future__ import annotations

import os
import time
from typing import Any

from shear_cell.nodes.common import READY_NS, Param, ShearCellNode, raw_stamp_ns, run, topics_of

HEADER_FIRST = {"sensor_msgs/msg/JointState", "geometry_msgs/msg/WrenchStamped",
                "geometry_msgs/msg/TwistStamped", "std_msgs/msg/Header",
                "diagnostic_msgs/msg/DiagnosticArray", "rosgraph_msgs/msg/Clock"}
"""Types whose serialized form starts with a stamp (header, or Clock's clock field)."""

PACED_TOPICS = ("/ground_truth/joint_states", "/ground_truth/friction", "/encoder/joint_states",
                "/torque/estimate", "/torque/plate_velocity")
"""High-rate inputs whose stamps define the recorder's progress (min over them): a
backlog on any of them holds plate_sim back before a writer's history (depth 1000) can
overwrite unacknowledged samples."""


class Recorder(ShearCellNode):
    """Records every documented topic into a rosbag2 bag."""

    NAME = "recorder"
    PARAMS = (
        Param("path", "", "output bag directory (must not exist); '' = ./shear_cell_<UTC time>",
              read_only=True),
        Param("storage", "mcap", "rosbag2 storage plugin", choices=("mcap", "sqlite3"), read_only=True),
        Param("topics", [""], "topics to record; [''] = every topic of msg_docs/topics.yaml",
              read_only=True),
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
        self._last: dict[str, int] = {}
        self._gt_period_ns: int | None = None
        self._paced = [t for t in PACED_TOPICS if t in topics and any(
            n in self.graph for n in self.contract["topics"][t]["producers"])]
        for topic in topics:
            spec = self.contract["topics"][topic]
            self.writer.add_topic(topic, spec["type"], spec["qos"])
            qos = spec["qos"] if spec["qos"] in spec.get("subscriber_qos", [spec["qos"]]) else None
            self.subscription(topic, self._callback(topic, spec["type"]), raw=True, qos=qos)
        self.get_logger().info(f"recording {len(topics)} topics to {self.path} ({self.p['storage']})")

    def _callback(self, topic: str, msgtype: str) -> Any:
        has_stamp = msgtype in HEADER_FIRST
        counts = self.counters.received
        write = self.writer.write_raw
        paced = topic in self._paced
        gt = topic == "/ground_truth/joint_states"

        def cb(cdr: bytes) -> None:
            t_ns = raw_stamp_ns(cdr) if has_stamp else self.get_clock().now().nanoseconds
            try:
                write(topic, max(t_ns, 0), cdr)  # log times >= 0 (progress 'ready' is -1 s)
            except Exception as err:  # noqa: BLE001 - count it, keep recording the rest
                self.error(f"{topic}: cannot write message at {t_ns} ns: {err}")
                return
            counts[topic] += 1
            if gt:
                self._check_gap(t_ns)
            if paced:
                self._last[topic] = t_ns
                if len(self._last) == len(self._paced):
                    self.report_progress(min(self._last.values()))
            if topic == "/shear_cell/scene" and self._gt_period_ns is None:
                self._read_scene(cdr)

        return cb

    def _read_scene(self, cdr: bytes) -> None:
        from rclpy.serialization import deserialize_message
        from std_msgs.msg import String

        from shear_cell.scenes import scene_from_yaml
        try:
            scene, _ = scene_from_yaml(deserialize_message(cdr, String).data)
            self._gt_period_ns = int(round(1e9 / scene.output.rate))
        except Exception as err:  # noqa: BLE001 - a bad scene must not stop the recording
            self.error(f"cannot parse /shear_cell/scene: {err}")

    def _check_gap(self, t_ns: int) -> None:
        prev = getattr(self, "_gt_prev", None)
        self._gt_prev = t_ns
        if prev is None or self._gt_period_ns is None:
            return
        missing = round((t_ns - prev) / self._gt_period_ns) - 1
        if missing > 0:
            self.counters.drops += missing
            self.error(f"/ground_truth/joint_states: {missing} message(s) missing before t={t_ns} ns")

    def ready_extra(self) -> bool:
        # all producers of recorded topics are matched (checked by unmatched()); progress is
        # reported from the paced topics only once each has delivered a message.
        return True

    def diagnostic_values(self) -> dict[str, Any]:
        return {"bag": self.path, "progress (ns)": self._progress_ns if self._progress_ns is not None
                else READY_NS}

    def on_shutdown(self) -> None:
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
