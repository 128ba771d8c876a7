"""The running graph publishes and subscribes exactly what msg_docs/topics.yaml lists,
with the listed types and QoS (introspected through the ROS graph API on a live bringup),
every name resolved under the cell's namespace (the bringup runs under one: /clock
remapped into it, /diagnostics global).

Remote endpoints are discovered with their reliability and durability; history depth
is not part of DDS discovery (reported as 0/unknown), so depth is checked where it is
reported and, for every profile, on the QoS objects the nodes build from the contract.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from node_procs import private_domain

from shear_cell.graph import NODE_NAMES
from shear_cell.recording import topics

ROOT = Path(__file__).resolve().parents[1]


def test_qos_profiles_are_built_from_the_contract():
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, ReliabilityPolicy

    from shear_cell.nodes.io import qos_profile
    for name, spec in topics.qos_profiles().items():
        q = qos_profile(name)
        assert q.depth == spec.depth
        assert q.reliability == {"reliable": ReliabilityPolicy.RELIABLE,
                                 "best_effort": ReliabilityPolicy.BEST_EFFORT}[spec.reliability]
        assert q.durability == {"volatile": DurabilityPolicy.VOLATILE,
                                "transient_local": DurabilityPolicy.TRANSIENT_LOCAL}[spec.durability]
        assert q.history == HistoryPolicy.KEEP_LAST


NS = "/contract_cell"


def resolved(spec: topics.TopicSpec) -> str:
    """The name a node of the cell uses: resolved under NS, /clock remapped into it (graph.plan)."""
    return f"{NS}/clock" if spec.name == "/clock" else spec.resolved(NS)


@pytest.fixture(scope="module")
def graph(tmp_path_factory):
    """A live bringup under NS (long duration, interrupted when the test is done) and a probe node."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock
    tmp = tmp_path_factory.mktemp("contract")
    domain = 90 + os.getpid() % 10
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_LOG_DIR=str(tmp / "ros_log"),
               PYTHONPATH=os.pathsep.join([str(ROOT)] + [p for p in [os.environ.get("PYTHONPATH")] if p]))
    proc = subprocess.Popen([sys.executable, "-m", "shear_cell", "bringup", "--scene", "sliding",
                             "--duration", "600", "--domain-id", str(domain), "--bag", str(tmp / "bag"),
                             "--namespace", NS],
                            env=env, cwd=tmp, text=True, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node("contract_probe", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    t = [-1.0]
    node.create_subscription(Clock, f"{NS}/clock", lambda m: t.__setitem__(0, m.clock.sec + 1e-9 * m.clock.nanosec),
                             QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))
    end = time.monotonic() + 180
    while t[0] < 1.0 and time.monotonic() < end and proc.poll() is None:
        ex.spin_once(timeout_sec=0.05)
    try:
        assert t[0] >= 1.0, "the graph did not start"
        yield node
    finally:
        node.destroy_node()
        ctx.try_shutdown()
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=120)
        assert "bag:" in out, out


def _ours(names_types, infrastructure):
    return {(n, t) for n, types in names_types for t in types if n not in infrastructure}


def _endpoints(graph, name: str, infra: set[str]) -> tuple[set, set] | None:
    """The node's publishers and subscribers as the probe sees them; None while it is not discovered."""
    from rclpy._rclpy_pybind11 import NodeNameNonExistentError
    try:
        return (_ours(graph.get_publisher_names_and_types_by_node(name, NS), infra),
                _ours(graph.get_subscriber_names_and_types_by_node(name, NS), infra))
    except NodeNameNonExistentError:
        return None


def test_nodes_publish_and_subscribe_exactly_the_contract(graph):
    infra = set(topics.infrastructure_topics())
    for name in NODE_NAMES:
        want_pub = {(resolved(s), s.type) for s in topics.topics().values() if name in s.producers}
        want_sub = {(resolved(s), s.type) for s in topics.topics().values() if name in s.consumers}
        # the probe is a participant of its own: it may still be discovering a node's endpoints
        # (a node or endpoint seen late) although the graph runs; wait for them, then compare
        end = time.monotonic() + 30
        got = _endpoints(graph, name, infra)
        while got != (want_pub, want_sub) and time.monotonic() < end:
            time.sleep(0.2)
            got = _endpoints(graph, name, infra)
        assert got is not None, f"{name} never discovered under {NS}"
        got_pub, got_sub = got
        assert got_pub == want_pub, (name, got_pub ^ want_pub)
        assert got_sub == want_sub, (name, got_sub ^ want_sub)


def test_endpoints_use_the_contract_qos(graph):
    from rclpy.qos import DurabilityPolicy, ReliabilityPolicy
    profiles = topics.qos_profiles()
    rel = {"reliable": ReliabilityPolicy.RELIABLE, "best_effort": ReliabilityPolicy.BEST_EFFORT}
    dur = {"volatile": DurabilityPolicy.VOLATILE, "transient_local": DurabilityPolicy.TRANSIENT_LOCAL}
    checked = 0
    for spec in topics.topics().values():
        topic = resolved(spec)
        for role, infos, allowed in (
                ("producers", graph.get_publishers_info_by_topic(topic), [spec.qos]),
                ("consumers", graph.get_subscriptions_info_by_topic(topic), list(spec.subscriber_qos))):
            for info in infos:
                if info.node_name not in NODE_NAMES or info.node_namespace != NS:
                    continue
                assert info.topic_type == spec.type, (topic, info.node_name)
                assert info.node_name in getattr(spec, role), (topic, role, info.node_name)
                q = info.qos_profile
                ok = [p for p in allowed
                      if q.reliability == rel[profiles[p].reliability]
                      and q.durability == dur[profiles[p].durability]
                      and q.depth in (0, profiles[p].depth)]
                assert ok, (topic, role, info.node_name, q)
                checked += 1
    assert checked >= 40


@pytest.mark.parametrize("reader_qos", ["contract", "latched"])
def test_progress_reports_of_peers_arriving_together_are_all_taken(reader_qos):
    """plate_sim's reader of ``shear_cell/progress`` (the contract's subscriber QoS, taken by the
    executor the nodes use) keeps every report of five peers publishing at the same moment, as
    the nodes of a graph do after each step. The writers' own profile (latched, depth 1) as the
    reader's profile keeps only the newest of them: reports overwritten before they are taken
    (what held plate_sim's flow control back until the peers' next report)."""
    import rclpy
    from rclpy.experimental.events_executor import EventsExecutor  # as the nodes (entry.make_executor)
    from rclpy.task import Future
    from std_msgs.msg import Header

    from shear_cell.nodes.io import qos_profile

    spec = topics.topic("shear_cell/progress")
    profile = spec.subscriber_qos[0] if reader_qos == "contract" else spec.qos
    peers, bursts = 5, 10
    with private_domain() as domain:
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        ctx = rclpy.Context()
        rclpy.init(context=ctx, domain_id=domain)
        try:
            writer = rclpy.create_node("peers", context=ctx)
            reader = rclpy.create_node("plate_sim", context=ctx)
            got: list[tuple[str, int]] = []
            reader.create_subscription(Header, spec.name, lambda m: got.append((m.frame_id, m.stamp.sec)),
                                       qos_profile(profile))
            pubs = [writer.create_publisher(Header, spec.name, qos_profile(spec.qos)) for _ in range(peers)]
            executor = EventsExecutor(context=ctx)
            executor.add_node(reader)
            end = time.monotonic() + 30
            while time.monotonic() < end and not all(p.get_subscription_count() == 1 for p in pubs):
                executor.spin_until_future_complete(Future(), timeout_sec=0.05)
            for burst in range(bursts):
                for k, pub in enumerate(pubs):
                    msg = Header(frame_id=f"/peer{k}")
                    msg.stamp.sec = burst + 1
                    pub.publish(msg)
                executor.spin_until_future_complete(Future(), timeout_sec=0.05)
            executor.spin_until_future_complete(Future(), timeout_sec=0.5)
            executor.shutdown()
        finally:
            ctx.try_shutdown()
    want = {(f"/peer{k}", b + 1) for k in range(peers) for b in range(bursts)}
    if reader_qos == "contract":
        assert set(got) == want, f"{len(want - set(got))} of {len(want)} reports lost"
    else:
        assert len(set(got)) < len(want)   # depth 1: reports arriving together overwrite one another
    print(f"{reader_qos}: {len(set(got))} of {len(want)} reports taken")
