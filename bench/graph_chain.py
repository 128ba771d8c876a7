"""The ceiling of rclpy for the node graph's message pattern: a bare raw publisher/subscriber chain.

Five processes (``python bench/graph_chain.py ROLE --duration S``, started by
``bench_graph.py``) pass the same topics, at the same rates and with the same
message sizes, QoS and flow control as the node graph, but do no work at all:
every message is serialized once, before the run, and only forwarded.

- ``source`` (plate_sim's place): ``ground_truth/joint_states`` and
  ``ground_truth/friction`` per sample (1 kHz), ``/clock`` every 10 ms of
  simulated time; as fast as the chain keeps up (R = 0), in steps of at least
  ``min_step`` and at most ``max_step`` of simulated time, never more than
  ``max_lead`` ahead of the slowest peer's ``shear_cell/progress`` (the
  defaults of plate_sim);
- ``encoder``: takes the ground truth, publishes ``encoder/joint_states``
  (one per sample);
- ``torque_estimator``: takes the encoder stream, publishes
  ``torque/estimate`` and ``torque/plate_velocity`` per sample and
  ``torque/angle_grid`` every 20th;
- ``statistics``: takes estimate and velocity, publishes
  ``statistics/torque_pdf`` once per simulated second;
- ``recorder``: takes every topic above (writes nothing).

Each consumer takes its input in batches from polled subscriptions every
``process_period`` (5 ms, as the nodes), with the EventsExecutor, and
reports its progress (the latest stamp of all its inputs) on
``shear_cell/progress`` at most every 10 ms (the source reads them with the
contract's reader profile, as plate_sim does). The source prints
``chain: achieved rtf X`` (simulated time / wall time from its first step to
the step reaching the duration, as plate_sim reports it) and every process
exits once the last sample has passed (the source: once every consumer
reported it, or is gone, which a consumer only is once it has every sample).
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

RATE = 1000.0
PERIOD_NS = 1_000_000
ROLES = ("source", "encoder", "torque_estimator", "statistics", "recorder")
INPUTS = {"source": (), "encoder": ("ground_truth/joint_states",),
          "torque_estimator": ("encoder/joint_states",),
          "statistics": ("torque/estimate", "torque/plate_velocity"),
          "recorder": ("ground_truth/joint_states", "ground_truth/friction", "encoder/joint_states",
                       "torque/estimate", "torque/plate_velocity", "torque/angle_grid", "/clock",
                       "statistics/torque_pdf")}
PACED = {"encoder/joint_states", "ground_truth/joint_states", "ground_truth/friction", "torque/estimate",
         "torque/plate_velocity"}
OUTPUTS = {"source": ("ground_truth/joint_states", "ground_truth/friction", "/clock"),
           "encoder": ("encoder/joint_states",),
           "torque_estimator": ("torque/estimate", "torque/plate_velocity", "torque/angle_grid"),
           "statistics": ("statistics/torque_pdf",), "recorder": ()}
MAX_LEAD, MIN_STEP, MAX_STEP, TICK = 0.8, 0.05, 0.2, 0.01


def payloads(n: int) -> dict[str, list[bytes]]:
    """Every message of the run, serialized once: topic -> message k (sample k at t = k ms)."""
    from rclpy.serialization import serialize_message
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import Float64MultiArray

    from shear_cell.recording.messages import joint_state_cdr, twist_stamped_cdr, wrench_stamped_cdr
    t_ns = np.arange(n, dtype=np.int64) * PERIOD_NS
    rng = np.random.default_rng(0)
    three = rng.normal(size=(n, 3))
    out = {"ground_truth/joint_states": joint_state_cdr(t_ns, ("motor", "spring", "plate"), three, three, three),
           "ground_truth/friction": joint_state_cdr(t_ns, ("tau_d", "tau_s"), None, None, three[:, :2]),
           "encoder/joint_states": joint_state_cdr(t_ns, ("motor", "plate"), three[:, :2]),
           "torque/estimate": wrench_stamped_cdr(t_ns, "plate", torque_z=three[:, 0]),
           "torque/plate_velocity": twist_stamped_cdr(t_ns, "plate", angular_z=three[:, 0], angular_x=three[:, 1],
                                                      angular_y=three[:, 2]),
           "torque/angle_grid": wrench_stamped_cdr(t_ns, "plate", torque_z=three[:, 0], force_x=three[:, 1])}
    clock = []
    for k in range(n):
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(int(t_ns[k]), 1_000_000_000)
        clock.append(serialize_message(msg))
    out["/clock"] = clock
    pdf = Float64MultiArray(data=[0.0] * 127)
    out["statistics/torque_pdf"] = [serialize_message(pdf)] * n
    return out


def run(role: str, duration: float) -> int:
    import rclpy
    from rclpy.node import Node
    from std_msgs.msg import Header

    from shear_cell.nodes.entry import make_executor, use_dds_profile
    from shear_cell.nodes.flow import READY_NS, PeerTable
    from shear_cell.nodes.io import PolledSubscription, msg_class, publish_raw, qos_profile
    from shear_cell.recording import topics
    from shear_cell.stamps import raw_stamps_ns

    n = round(duration * RATE) + 1
    last_ns = (n - 1) * PERIOD_NS
    data = payloads(n)
    use_dds_profile()
    rclpy.init()
    node = Node(role if role != "source" else "plate_sim")
    pubs = {name: node.create_publisher(msg_class(topics.topic(name).type), name, qos_profile(topics.topic(name).qos))
            for name in OUTPUTS[role]}
    progress_qos = qos_profile(topics.topic("shear_cell/progress").qos)
    reports_qos = qos_profile(topics.topic("shear_cell/progress").subscriber_qos[0])
    subs = {name: PolledSubscription(node, name, msg_class(topics.topic(name).type),
                                     qos_profile(topics.topic(name).subscriber_qos[0])) for name in INPUTS[role]}
    state = {"done": False, "sent_at": 0.0, "progress": -1}
    last = dict.fromkeys(INPUTS[role], -1)
    consumers = {name: sum(name in INPUTS[r] for r in ROLES) for name in OUTPUTS[role]}

    def matched() -> bool:
        """Every endpoint matched with the chain's peers (as the nodes' start-up readiness)."""
        return (all(sub.get_publisher_count() >= 1 for sub in subs.values())
                and all(pubs[name].get_subscription_count() >= c for name, c in consumers.items()))

    if role == "source":
        peers = PeerTable([f"/{r}" for r in ROLES[1:]])
        sim = {"k": 0, "t0": None, "t_end": None}

        def on_progress(msg: Header) -> None:
            peers.report(msg.frame_id, msg.stamp.sec * 1_000_000_000 + msg.stamp.nanosec, time.monotonic())
            step(True)

        def step(from_progress: bool = False) -> None:
            if sim["t0"] is None and (peers.never_reported() or not matched()):
                return
            if sim["t0"] is None:
                sim["t0"] = time.monotonic()
            if sim["t_end"] is not None:
                # a consumer exits only once it has every sample: one gone counts as done
                if peers.slowest()[1] * 1e9 >= last_ns or reports.get_publisher_count() == 0:
                    state["done"] = True
                return
            t = sim["k"] / RATE
            target = min(peers.slowest()[1] + MAX_LEAD, duration, t + MAX_STEP)
            if target - t < MIN_STEP and target < duration:
                return
            k1 = min(round(target * RATE) + 1, n)
            gt, fr = data["ground_truth/joint_states"], data["ground_truth/friction"]
            with pubs["ground_truth/joint_states"].handle, pubs["ground_truth/friction"].handle:
                send_gt = pubs["ground_truth/joint_states"].handle.publish_raw
                send_fr = pubs["ground_truth/friction"].handle.publish_raw
                for k in range(sim["k"], k1):
                    send_gt(gt[k])
                    send_fr(fr[k])
            pubs["/clock"].handle.publish_raw(data["/clock"][k1 - 1])
            sim["k"] = k1
            if k1 >= n:
                sim["t_end"] = time.monotonic()

        reports = node.create_subscription(Header, "shear_cell/progress", on_progress, reports_qos)
        node.create_timer(TICK, step)
    else:
        progress_pub = node.create_publisher(Header, "shear_cell/progress", progress_qos)

        def report(force: bool = False) -> None:
            if not matched():
                return
            paced = [v for name, v in last.items() if name in PACED] or list(last.values())
            t = min(paced)
            now = time.monotonic()
            if t == state["progress"] and not force and now - state["sent_at"] < 0.5:
                return
            if not force and now - state["sent_at"] < 0.005:
                return
            msg = Header(frame_id=node.get_fully_qualified_name())
            msg.stamp.sec, msg.stamp.nanosec = divmod(t if t >= 0 else READY_NS, 1_000_000_000)
            progress_pub.publish(msg)
            state["sent_at"], state["progress"] = now, t

        def poll() -> None:
            for name, sub in subs.items():
                raws = sub.take()
                if not raws:
                    continue
                stamps = raw_stamps_ns(raws) if name != "/clock" else None
                if stamps is None:
                    last[name] = max(last[name], 0)
                    continue
                ks = (stamps // PERIOD_NS).tolist()
                last[name] = int(stamps[-1])
                if role == "encoder":
                    publish_raw(pubs["encoder/joint_states"], [data["encoder/joint_states"][k] for k in ks])
                elif role == "torque_estimator":
                    publish_raw(pubs["torque/estimate"], [data["torque/estimate"][k] for k in ks])
                    publish_raw(pubs["torque/plate_velocity"], [data["torque/plate_velocity"][k] for k in ks])
                    publish_raw(pubs["torque/angle_grid"], [data["torque/angle_grid"][k] for k in ks if k % 20 == 0])
                elif role == "statistics" and name == "torque/estimate":
                    publish_raw(pubs["statistics/torque_pdf"], [data["statistics/torque_pdf"][k] for k in ks
                                                                if k % 1000 == 0])
            report()
            paced = [v for name, v in last.items() if name in PACED]
            if paced and min(paced) >= last_ns:
                report(force=True)
                state["done"] = True

        node.create_timer(0.005, poll)
        node.create_timer(0.01, report)
    executor = make_executor()
    executor.add_node(node)
    from rclpy.task import Future
    never = Future()
    started = time.monotonic()
    while not state["done"] and time.monotonic() - started < 600:
        executor.spin_until_future_complete(never, timeout_sec=0.1)
    if role == "source" and sim["t0"] is not None and sim["t_end"] is not None:
        print(f"chain: achieved rtf {duration / (sim['t_end'] - sim['t0']):.3f}", flush=True)
    print(f"{role}: {time.process_time():.2f} s of CPU time", flush=True)
    # the subscribers must have every sample before the writers go (reliable history dies with them)
    for pub in pubs.values():
        pub.wait_for_all_acked(rclpy.duration.Duration(seconds=5))
    if role != "source":
        time.sleep(0.5)   # the last progress report reaches the source
    for sub in subs.values():
        sub.destroy()
    node.destroy_node()
    rclpy.shutdown()
    return 0 if state["done"] else 1


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("role", choices=ROLES)
    ap.add_argument("--duration", type=float, required=True, help="simulated seconds")
    args = ap.parse_args()
    return run(args.role, args.duration)


if __name__ == "__main__":
    raise SystemExit(main())
