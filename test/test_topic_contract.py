"""The running graph publishes and subscribes exactly what msg_docs/topics.yaml lists,
with the listed types and QoS (introspected through the ROS graph API on a live bringup).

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

from shear_cell.nodes.contract import NODE_NAMES, load_contract

ROOT = Path(__file__).resolve().parents[1]


def test_qos_profiles_are_built_from_the_contract():
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, ReliabilityPolicy

    from shear_cell.nodes.common import qos_profile
    c = load_contract()
    for name, spec in c["qos_profiles"].items():
        q = qos_profile(name)
        assert q.depth == spec["depth"]
        assert q.reliability == {"reliable": ReliabilityPolicy.RELIABLE,
                                 "best_effort": ReliabilityPolicy.BEST_EFFORT}[spec["reliability"]]
        assert q.durability == {"volatile": DurabilityPolicy.VOLATILE,
                                "transient_local": DurabilityPolicy.TRANSIENT_LOCAL}[spec["durability"]]
        assert q.history == HistoryPolicy.KEEP_LAST


@pytest.fixture(scope="module")
def graph(tmp_path_factory):
    """A live bringup (long duration, interrupted when the test is done) and a probe node."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock
    tmp = tmp_path_factory.mktemp("contract")
    domain = 90 + os.getpid() % 10
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_LOG_DIR=str(tmp / "ros_log"),
               PYTHONPATH=os.pathsep.join([str(ROOT)] + [p for p in [os.environ.get("PYTHONPATH")] if p]))
    proc = subprocess.Popen([sys.executable, "-m", "shear_cell", "bringup", "--scene", "sliding",
                             "--duration", "600", "--domain-id", str(domain), "--bag", str(tmp / "bag")],
                            env=env, cwd=tmp, text=True, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node("contract_probe", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    t = [-1.0]
    node.create_subscription(Clock, "/clock", lambda m: t.__setitem__(0, m.clock.sec + 1e-9 * m.clock.nanosec),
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


def test_nodes_publish_and_subscribe_exactly_the_contract(graph):
    c = load_contract()
    infra = set(c["infrastructure_topics"])
    for name in NODE_NAMES:
        want_pub = {(t, s["type"]) for t, s in c["topics"].items() if name in s["producers"]}
        want_sub = {(t, s["type"]) for t, s in c["topics"].items() if name in s["consumers"]}
        got_pub = _ours(graph.get_publisher_names_and_types_by_node(name, "/"), infra)
        got_sub = _ours(graph.get_subscriber_names_and_types_by_node(name, "/"), infra)
        assert got_pub == want_pub, (name, got_pub ^ want_pub)
        assert got_sub == want_sub, (name, got_sub ^ want_sub)


def test_endpoints_use_the_contract_qos(graph):
    from rclpy.qos import DurabilityPolicy, ReliabilityPolicy
    c = load_contract()
    rel = {"reliable": ReliabilityPolicy.RELIABLE, "best_effort": ReliabilityPolicy.BEST_EFFORT}
    dur = {"volatile": DurabilityPolicy.VOLATILE, "transient_local": DurabilityPolicy.TRANSIENT_LOCAL}
    checked = 0
    for topic, spec in c["topics"].items():
        for role, infos, allowed in (
                ("producers", graph.get_publishers_info_by_topic(topic), [spec["qos"]]),
                ("consumers", graph.get_subscriptions_info_by_topic(topic),
                 spec.get("subscriber_qos", [spec["qos"]]))):
            for info in infos:
                if info.node_name not in NODE_NAMES:
                    continue
                assert info.topic_type == spec["type"], (topic, info.node_name)
                assert info.node_name in spec[role], (topic, role, info.node_name)
                q = info.qos_profile
                ok = [p for p in allowed
                      if q.reliability == rel[c["qos_profiles"][p]["reliability"]]
                      and q.durability == dur[c["qos_profiles"][p]["durability"]]
                      and q.depth in (0, c["qos_profiles"][p]["depth"])]
                assert ok, (topic, role, info.node_name, q)
                checked += 1
    assert checked >= 40
