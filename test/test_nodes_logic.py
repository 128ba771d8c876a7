"""The pure parts of the node layer (no ROS graph): parameter tables, profiles,
command following, the graph table and the contract as the nodes read it."""
from __future__ import annotations

import numpy as np
import pytest

from shear_cell.errors import ParameterError
from shear_cell.nodes.contract import (
    COMMON_PARAMS,
    NODE_NAMES,
    Param,
    expected_peers,
    load_contract,
    ns_to_s,
    raw_stamp_ns,
    s_to_ns,
    topics_of,
)
from shear_cell.nodes.follow import CommandFollower, replay
from shear_cell.nodes.graph import GRAPH, START_ORDER, STOP_ORDER
from shear_cell.nodes.profile import schedule


def test_param_check_names_key_value_and_range():
    p = Param("speed", 0.005, "rad/s", low=0.0, high=60.0)
    assert p.check(1.0) is None
    reason = p.check(-0.5)
    assert "speed" in reason and "-0.5" in reason and "60.0" in reason
    assert p.check(float("nan")) is not None
    c = Param("storage", "mcap", "", choices=("mcap", "sqlite3"))
    assert c.check("sqlite3") is None and "mcap" in c.check("zip")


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
        t = 0.0
        calls: list = []

        def run(self, t_end):
            self.t = t_end
            return t_end

        def set_drive_speed(self, omega, t_from):
            self.calls.append((omega, t_from))

    sim, f = FakeSim(), CommandFollower()
    f.advance(sim, 1.0)
    f.add(500_000_000, 0.3)
    f.advance(sim, 2.0)
    assert f.late == 1 and sim.calls == [(0.3, 1.0)]


def test_time_conversions_and_raw_stamp():
    from shear_cell.recording.messages import joint_state_cdr
    t_ns = np.array([0, 1, 1_500_000_000, 12_345_678_901])
    for raw, ns in zip(joint_state_cdr(t_ns, ("a",), np.zeros((4, 1))), t_ns):
        assert raw_stamp_ns(raw) == ns
    assert s_to_ns(ns_to_s(12_345_678_901)) == 12_345_678_901


def test_graph_table_and_contract_agree():
    c = load_contract()
    assert {s.name for s in GRAPH} == set(NODE_NAMES) == set(START_ORDER) == set(STOP_ORDER)
    assert STOP_ORDER[-1] == "recorder"
    assert [s.name for s in GRAPH if not s.use_sim_time] == ["plate_sim"]
    for name in NODE_NAMES:
        assert "/diagnostics" in topics_of(name, "producers", c)
    # every topic with a node producer is recorded, and has a consumer or the recorder
    for topic, spec in c["topics"].items():
        assert "recorder" in spec["consumers"], topic
        assert spec["qos"] in c["qos_profiles"], topic
        for q in spec.get("subscriber_qos", []):
            assert q in c["qos_profiles"]
    assert expected_peers("plate_sim", "/ground_truth/joint_states", "consumers", NODE_NAMES) == 2
    assert expected_peers("plate_sim", "/ground_truth/joint_states", "consumers", ["plate_sim", "recorder"]) == 1


def test_config_files_are_ros_params_yaml_of_declared_parameters():
    import yaml

    from shear_cell.nodes.contract import config_dir
    tables = _param_tables()
    for spec in GRAPH:
        data = yaml.safe_load((config_dir() / spec.config).read_text())
        params = data["/**"]["ros__parameters"]
        names = {p.name for p in tables[spec.name]} | {p.name for p in COMMON_PARAMS}
        assert set(params) <= names, (spec.name, set(params) - names)
        for p in tables[spec.name]:
            if p.name in params:
                assert p.check(params[p.name]) is None, (spec.name, p.name)
                assert type(params[p.name]) is type(p.default), (spec.name, p.name)


def _param_tables() -> dict[str, tuple[Param, ...]]:
    import importlib
    return {n: importlib.import_module(f"shear_cell.nodes.{n}").__dict__[
        {"motor": "Motor", "plate_sim": "PlateSim", "encoder": "Encoder", "torque_estimator": "TorqueEstimator",
         "statistics": "Statistics", "recorder": "Recorder"}[n]].PARAMS for n in NODE_NAMES}


def test_launch_file_declares_the_same_graph():
    """launch/shear_cell.launch.py cannot be run here (no launch_ros); it must at least
    compile and start the same nodes as bringup, with plate_sim owning the clock."""
    import ast

    from shear_cell.nodes.contract import config_dir
    src = (config_dir().parent / "launch" / "shear_cell.launch.py").read_text()
    tree = ast.parse(src)
    nodes = next(ast.literal_eval(n.value) for n in ast.walk(tree)
                 if isinstance(n, ast.Assign) and getattr(n.targets[0], "id", "") == "NODES")
    assert tuple(nodes) == START_ORDER
    assert '"use_sim_time": name != "plate_sim"' in src
    assert "generate_launch_description" in src
