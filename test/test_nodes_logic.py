"""The pure parts of the node layer (no ROS graph): parameter tables, drive schedules,
command following, the graph plan, the contract as the nodes read it, the input
decoders (foreign layouts), stamp pairing and plate_sim's peer table."""
from __future__ import annotations

import importlib
import math

import numpy as np
import pytest
import yaml

from shear_cell.errors import ParameterError
from shear_cell.graph import GRAPH, NODE_NAMES, START_ORDER, STOP_ORDER, Experiment, plan
from shear_cell.motor.schedule import schedule
from shear_cell.nodes.decode import JointStateDecoder, ReasonLog, StampedVectorDecoder, StampJoin, median_rate
from shear_cell.nodes.flow import PeerTable
from shear_cell.nodes.params import COMMON_PARAMS, Param
from shear_cell.plate.commands import CommandFollower, replay
from shear_cell.recording import messages as msgs
from shear_cell.recording import topics
from shear_cell.share import share_path
from shear_cell.stamps import ns_to_s, raw_stamp_ns, raw_stamps_ns, s_to_ns


def test_param_check_names_key_value_and_range():
    p = Param("speed", 0.005, "rad/s", low=0.0, high=60.0)
    p.check(1.0)
    with pytest.raises(ParameterError) as err:
        p.check(-0.5)
    assert err.value.key == "speed" and err.value.value == -0.5 and "60.0" in str(err.value)
    with pytest.raises(ParameterError):
        p.check(float("nan"))
    c = Param("storage", "mcap", "", choices=("mcap", "sqlite3"))
    c.check("sqlite3")
    with pytest.raises(ParameterError, match="mcap"):
        c.check("zip")


def test_schedules_follow_the_drive_spec_semantics():
    assert schedule("constant", 0.01) == [(0.0, 0.01)]
    assert schedule("steps", 0.005, [2.0, 5.0], [0.01, 0.0]) == [(0.0, 0.005), (2.0, 0.01), (5.0, 0.0)]
    pts = schedule("ramps", 0.0, [1.0, 3.0], [0.0, 1.0], ramp_step=0.5)
    t = np.array([p[0] for p in pts[1:]])
    w = np.array([p[1] for p in pts[1:]])
    np.testing.assert_allclose(w, np.interp(t, [1.0, 3.0], [0.0, 1.0]))
    assert t[0] == 1.0 and t[-1] == 3.0 and np.allclose(np.diff(t), 0.5)
    with pytest.raises(ParameterError, match="speeds"):
        schedule("steps", 0.0, [1.0], [-1.0])
    with pytest.raises(ParameterError, match="times"):
        schedule("steps", 0.0, [2.0, 1.0], [1.0, 1.0])


BAD_DRIVES = [  # (profile, speed, times, speeds), the field at fault, the words of the rule
    ("steps", 0.01, [], [], "times", "breakpoint"),
    ("ramps", 0.01, [1.0, 2.0], [0.1], "speeds", "as many"),
    ("steps", 0.01, [2.0, 1.0], [0.1, 0.2], "times[1]", "increasing"),
    ("steps", 0.01, [-1.0], [0.1], "times[0]", ">= 0"),
    ("steps", -0.01, [1.0], [0.1], "speed", "finite"),
    ("steps", 0.01, [1.0], [math.nan], "speeds[0]", "finite"),
    ("wobble", 0.01, [1.0], [0.1], "profile", "one of"),
]


@pytest.mark.parametrize(("profile", "speed", "times", "speeds", "field", "words"), BAD_DRIVES)
def test_scene_and_motor_node_refuse_the_same_drives(profile, speed, times, speeds, field, words):
    """One rule set for a drive: a scene's drive section and the motor node's parameters refuse the same
    drives, each naming the field in its own vocabulary (drive.times / times, drive.omegas / speeds)."""
    from shear_cell.nodes.tables import CHECKS, MOTOR
    from shear_cell.scenes import load_scene
    scene_key = {"profile": "drive.profile", "speed": "drive.omega", "times": "drive.times",
                 "speeds": "drive.omegas"}[field.split("[")[0]] + (field[field.index("["):] if "[" in field else "")
    fmt = lambda xs: "[" + ", ".join(repr(float(x)) if not math.isnan(x) else ".nan" for x in xs) + "]"  # noqa: E731
    overrides = [f"drive.profile={profile}", f"drive.omega={speed}", f"drive.times={fmt(times)}",
                 f"drive.omegas={fmt(speeds)}"]
    with pytest.raises(ParameterError) as scene_err:
        load_scene("paper", overrides)
    values = {**{p.name: p.default for p in MOTOR}, "profile": profile, "speed": speed, "times": times,
              "speeds": speeds}
    with pytest.raises(ParameterError) as node_err:
        CHECKS["motor"](values)
    assert (scene_err.value.key, node_err.value.key) == (scene_key, field)
    assert words in str(scene_err.value) and words in str(node_err.value)


def test_follower_live_chunking_equals_replay_bitwise():
    """The node applies commands as they arrive, tick by tick; a replay of the same
    history in one call gives the same ground truth bit for bit."""
    from shear_cell.plate.simulator import GroundTruth, Simulator
    from shear_cell.scenes import load_scene
    scene = load_scene("paper", ["drive.omega=0.05", "friction.tau0=0.02"])
    cmds = [(0, 0.05), (700_000_000, 0.2), (700_000_000, 0.2), (1_234_000_000, 0.0)]
    live_sim, follower, parts = Simulator(scene, 3), CommandFollower(), []
    ticks = np.arange(1, 21) * 0.1037
    received = {0: cmds[:1], 3: cmds[1:3], 9: cmds[3:]}  # tick index at which commands arrive
    for i, t in enumerate(ticks):
        for stamp, omega in received.get(i, []):
            follower.add(stamp, omega)
        parts += follower.advance(live_sim, float(t))
    live = GroundTruth.concat(parts)
    ref = GroundTruth.concat(replay(Simulator(scene, 3), cmds, float(ticks[-1])))
    assert follower.late == 0 and len(follower.applied) == 3  # the repeat is ignored
    for name in ("t", "theta_d", "phi", "stretch", "v", "omega_d", "tau_d", "tau_s"):
        assert np.array_equal(getattr(live, name), getattr(ref, name)), name
    k = np.searchsorted(live.t, 0.7, side="right")
    assert np.all(live.omega_d[k:np.searchsorted(live.t, 1.234, side="right")] == 0.2)
    assert live.omega_d[-1] == 0.0


def test_late_command_is_applied_now_and_counted():
    class FakeSim:
        def __init__(self):
            self.t = 0.0
            self.calls = []

        def run(self, t_end):
            self.t = t_end
            return t_end

        def set_drive_speed(self, omega, t_from=None):
            self.calls.append((omega, t_from))

    sim, f = FakeSim(), CommandFollower()
    f.advance(sim, 1.0)
    f.add(500_000_000, 0.3)
    f.advance(sim, 2.0)
    assert f.late == 1 and sim.calls == [(0.3, 1.0)]


def test_time_conversions_and_raw_stamps():
    t_ns = np.array([0, 1, 1_500_000_000, 12_345_678_901])
    raws = msgs.joint_state_cdr(t_ns, ("a",), np.zeros((4, 1)))
    for raw, ns in zip(raws, t_ns, strict=True):
        assert raw_stamp_ns(raw) == ns
    assert np.array_equal(raw_stamps_ns(raws), t_ns)
    assert s_to_ns(ns_to_s(12_345_678_901)) == 12_345_678_901


def test_graph_table_and_contract_agree():
    assert {s.name for s in GRAPH} == set(NODE_NAMES) == set(START_ORDER) == set(STOP_ORDER)
    assert STOP_ORDER[-1] == "recorder" and START_ORDER[-1] == "plate_sim"
    assert [s.name for s in GRAPH if not s.use_sim_time] == ["plate_sim"]
    for name in NODE_NAMES:
        assert "/diagnostics" in [t.name for t in topics.topics_of(name, "producers")]
    for spec in topics.topics().values():
        assert "recorder" in spec.consumers, spec.name
        assert spec.qos in topics.qos_profiles(), spec.name
        assert set(spec.subscriber_qos) <= set(topics.qos_profiles())
        # only /clock and /diagnostics are global: a namespace moves everything else
        assert spec.is_global == (spec.name in ("/clock", "/diagnostics")), spec.name
    assert topics.expected_peers("plate_sim", "ground_truth/joint_states", "consumers", NODE_NAMES) == ["encoder",
                                                                                                   "recorder"]
    assert topics.expected_peers("plate_sim", "ground_truth/joint_states", "consumers", ["plate_sim", "recorder"]) == [
        "recorder"]


def test_contract_names_resolve_under_a_namespace():
    assert topics.resolve("encoder/joint_states") == topics.ENCODER == "/encoder/joint_states"
    assert topics.resolve("encoder/joint_states", "cell2") == "/cell2/encoder/joint_states"
    assert topics.resolve("/clock", "/cell2/") == "/clock"
    assert topics.topic("/cell2/encoder/joint_states", "/cell2").name == "encoder/joint_states"
    assert topics.topic(topics.ENCODER) is topics.topic("encoder/joint_states")
    assert set(topics.topics("/a")) == {s.resolved("/a") for s in topics.topics().values()}
    assert topics.bag_namespace(["/diagnostics", "/cell2/encoder/joint_states", "/cell2/clock"]) == "/cell2"
    assert topics.bag_namespace([topics.ENCODER, topics.SCENE]) == "/"
    with pytest.raises(ParameterError, match="one cell per bag"):
        topics.bag_namespace(["/a/encoder/joint_states", "/b/encoder/joint_states"])
    with pytest.raises(ParameterError, match="namespace"):
        topics.normalize_namespace("/2cell")


def _param_tables() -> dict[str, tuple[Param, ...]]:
    classes = {"motor": "Motor", "plate_sim": "PlateSim", "encoder": "Encoder",
               "torque_estimator": "TorqueEstimator", "statistics": "Statistics", "recorder": "Recorder"}
    return {n: getattr(importlib.import_module(f"shear_cell.nodes.{n}"), classes[n]).PARAMS for n in NODE_NAMES}


def test_config_files_are_ros_params_yaml_of_declared_parameters():
    tables = _param_tables()
    for spec in GRAPH:
        data = yaml.safe_load((share_path("config") / spec.config).read_text())
        params = data["/**"]["ros__parameters"]
        names = {p.name for p in tables[spec.name]} | {p.name for p in COMMON_PARAMS}
        assert set(params) <= names, (spec.name, set(params) - names)
        for p in tables[spec.name]:
            if p.name in params:
                p.check(params[p.name])
                assert type(params[p.name]) is type(p.default), (spec.name, p.name)
                assert params[p.name] == p.default, (spec.name, p.name)  # -h shows what runs


def test_plan_moves_a_whole_cell_and_keeps_the_recorded_scene_true():
    exp = Experiment(scene="sliding", seed=4, duration=2.0, namespace="cell2", motor_speed=0.3, bag="/b",
                     params=(("torque_estimator", "window", "31"), ("encoder", "rate", "500.0")))
    nodes = {n.name: n for n in plan(exp)}
    assert [n.name for n in plan(exp)] == list(START_ORDER)
    for n in nodes.values():
        assert n.namespace == "/cell2" and n.remaps == (("/clock", "clock"),)
        assert n.parameter_dict()["use_sim_time"] == (n.name != "plate_sim")
    sim = nodes["plate_sim"].parameter_dict()
    # the motor speed becomes a scene override: plate_sim records the drive that ran
    assert sim["scene_overrides"] == ["drive.omega=0.3"] and sim["seed"] == 4 and sim["duration"] == 2.0
    assert "speed" not in nodes["motor"].parameter_dict()
    stats = nodes["statistics"].parameter_dict()
    assert stats["estimator_window"] == 31 and stats["encoder_rate"] == 500.0
    assert nodes["torque_estimator"].parameter_dict()["rate"] == 500.0
    args = nodes["recorder"].ros_arguments(share_path("config"))
    assert args[:2] == ["--ros-args", "--params-file"] and "__ns:=/cell2" in args and "path:=/b" in args
    root = {n.name: n for n in plan(Experiment())}
    assert all(n.namespace == "/" and n.remaps == () for n in root.values())
    assert root["plate_sim"].parameter_dict()["scene_overrides"] == [""]
    with pytest.raises(ParameterError, match="node"):
        plan(Experiment(params=(("no_node", "x", "1"),)))


def _foreign(k: int, t0_ns: int, names=("plate_joint", "aux", "motor_joint"), frame="encoder_link") -> bytes:
    """A JointState as another driver lays it out: other names and order, velocity, a frame."""
    return msgs.serialize(msgs.joint_state(t0_ns + k * 1_000_000, list(names), [0.5 + k, 9.0, float(k)],
                                     [1.0, 2.0, 3.0], frame_id=frame), msgs.JOINT_STATE)


def test_joint_decoder_finds_joints_by_name_in_any_layout_and_learns_it():
    dec = JointStateDecoder(["motor_joint", "plate_joint"])
    raws = [_foreign(k, 7_000_000_000) for k in range(6)]
    b = dec.decode(raws)
    assert np.array_equal(b.t_ns, 7_000_000_000 + np.arange(6) * 1_000_000)
    np.testing.assert_array_equal(b.values, np.column_stack([np.arange(6.0), 0.5 + np.arange(6)]))
    assert not b.unusable and dec.general == 1 and dec.fast == 5   # the template is learned from the first
    more = dec.decode([_foreign(k, 7_000_000_000) for k in range(6, 9)])
    assert len(more) == 3 and dec.fast == 8 and dec.general == 1
    # the package's own layout, from the start
    own = JointStateDecoder(["motor", "plate"])
    got = own.decode(msgs.joint_state_cdr(np.arange(4) * 10, ("motor", "plate"), np.arange(8.0).reshape(4, 2)))
    assert own.fast == 4 and own.general == 0 and got.values[3].tolist() == [6.0, 7.0]


def test_joint_decoder_counts_every_unusable_message_by_reason():
    dec = JointStateDecoder(["motor_joint", "plate_joint"])
    ok = [_foreign(k, 0) for k in range(3)]
    names = ["motor_joint", "plate_joint"]
    nan = msgs.serialize(msgs.joint_state(10_000_000, names, [math.nan, 1.0]), msgs.JOINT_STATE)
    short = msgs.serialize(msgs.joint_state(11_000_000, names, [1.0]), msgs.JOINT_STATE)
    other = _foreign(20, 0, names=("a", "b", "c"))
    b = dec.decode([*ok, ok[1], b"\x00\x01\x00\x00junk", nan, short, other])
    assert len(b) == 3
    assert b.unusable == {"header stamp not after the previous message's": 1,
                          "not a sensor_msgs/msg/JointState (cannot be deserialized)": 1,
                          "a value is NaN or infinite": 1,
                          "position has 1 value(s) for name ['motor_joint', 'plate_joint']": 1,
                          "joint(s) ['motor_joint', 'plate_joint'] not in name ['a', 'b', 'c']": 1}
    with pytest.raises(ParameterError, match="joint_names"):
        JointStateDecoder(["plate", "plate"])


def test_vector_decoder_any_frame_and_stamp_join():
    dec = StampedVectorDecoder(msgs.WRENCH_STAMPED, ["torque_z"])
    own = msgs.wrench_stamped_cdr(np.arange(5) * 10, "plate", torque_z=np.arange(5.0))
    a = dec.decode([*own, msgs.serialize(msgs.wrench_stamped(60, "other_frame", torque_z=7.0), msgs.WRENCH_STAMPED)])
    assert a.values.ravel().tolist() == [0, 1, 2, 3, 4, 7] and dec.general == 1
    vdec = StampedVectorDecoder(msgs.TWIST_STAMPED, ["angular_x", "angular_z"])
    b = vdec.decode(msgs.twist_stamped_cdr(np.array([0, 10, 30, 40, 50]), "plate", angular_x=np.ones(5),
                                        angular_z=np.arange(5.0)))
    join = StampJoin(1, 2)
    t, va, vb = join.push(a, b)
    # torque 20 and velocity 50 have no partner (the other stream passed them); torque 60 may still get one
    assert t.tolist() == [0, 10, 30, 40] and join.unmatched == 2 and join.pending() == 1
    assert va.ravel().tolist() == [0, 1, 3, 4] and vb[:, 1].tolist() == [0, 1, 2, 3]
    assert median_rate(np.arange(11) * 1_000_000) == 1000.0


def test_reason_log_logs_each_reason_once_then_throttled():
    log = ReasonLog(period=10.0)
    assert log.add("bad", 85, now=0.0) is not None
    assert all(log.add("bad", 85, now=0.1 * k) is None for k in range(1, 99))
    line = log.add("bad", 1, now=10.0)
    assert line is not None and "in all" in line and log.counts["bad"] == 85 * 99 + 1
    assert log.add("other", 1, now=10.0) is not None


def test_peer_table_names_the_slowest_and_the_silent():
    t = PeerTable(["/c/encoder", "/c/recorder"], timeout=5.0)
    assert t.never_reported() == ["/c/encoder", "/c/recorder"] and t.slowest() == ("/c/encoder", 0.0)
    assert t.report("/c/encoder", 2_000_000_000, now=0.0) and not t.report("/other", 5, now=0.0)
    t.report("/c/recorder", 1_500_000_000, now=0.0)
    assert t.slowest() == ("/c/recorder", 1.5) and not t.never_reported()
    assert not t.report("/c/recorder", 1_500_000_000, now=4.0)  # heartbeat: alive, unchanged
    assert set(t.silent(now=6.0)) == {"/c/encoder"} and t.last_change() == 0.0
