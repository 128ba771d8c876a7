"""Two cells side by side on one ROS graph: ``shear-cell bringup --namespace /cell1`` and
``--namespace /cell2`` on the same ROS_DOMAIN_ID, each with its own plate_sim, simulated
time (``<ns>/clock``) and recorder, as fast as each keeps up (R = 0).

Expected: both finish cleanly; each bag holds only its own cell's topics (all under its
namespace) plus the global /diagnostics; each bag's ground truth is that of its own seed
(the offline Simulator, bit for bit); the recorded metadata names the namespace and the scene.
"""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from node_procs import node_env, private_domain

DURATION = 4.0
CELLS = {"/cell1": 11, "/cell2": 22}   # namespace -> seed
SCENE = ["--scene", "paper", "--set", "drive.omega=0.05", "--set", "friction.tau0=0.02",
         "--set", "friction.gamma=0.05", "--set", "landscape.D=1e-4"]


@pytest.fixture(scope="module")
def cells(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("two_cells")
    with private_domain() as domain:
        procs = {}
        for ns, seed in CELLS.items():
            bag = tmp / ns.strip("/")
            cmd = [sys.executable, "-m", "shear_cell", "bringup", *SCENE, "--seed", str(seed), "--duration",
                   str(DURATION), "--real-time-factor", "0", "--namespace", ns, "--domain-id", str(domain),
                   "--bag", str(bag)]
            procs[ns] = (subprocess.Popen(cmd, env=node_env(tmp, domain), cwd=tmp, text=True,
                                          stdout=subprocess.PIPE, stderr=subprocess.STDOUT), bag)
        out = {}
        for ns, (proc, bag) in procs.items():
            text, _ = proc.communicate(timeout=400)
            out[ns] = {"rc": proc.returncode, "out": text, "bag": bag}
    return out


def test_both_cells_finish_cleanly(cells):
    for ns, res in cells.items():
        assert res["rc"] == 0, (ns, res["out"])
        assert f"namespace {ns}" in res["out"] and "late commands 0" in res["out"]
        assert (res["bag"] / "metadata.yaml").is_file()


def test_each_bag_holds_only_its_own_cell(cells):
    from shear_cell.recording import topics
    from shear_cell.recording.reader import BagReader
    from shear_cell.recording.topics import bag_namespace
    for ns, res in cells.items():
        with BagReader(res["bag"]) as bag:
            names = set(bag.topics)
            want = {f"{ns}{'/clock' if s.name == '/clock' else '/' + s.name}" for s in topics.topics().values()
                    if s.name != "/diagnostics"} | {"/diagnostics"}
            assert names == want, names ^ want
            assert bag_namespace(names) == ns
            custom = bag.metadata["custom_data"]
            assert custom["shear_cell.namespace"] == ns
            assert bag.seed == CELLS[ns] and bag.scene is not None and bag.scene.drive.omega == 0.05
            n = round(DURATION * 1000) + 1
            for rel in ("ground_truth/joint_states", "encoder/joint_states", "torque/estimate"):
                assert bag.message_count(f"{ns}/{rel}") == n, rel


def test_each_cell_simulated_its_own_seed(cells):
    from shear_cell.plate.simulator import Simulator
    from shear_cell.recording.reader import BagReader
    phis = {}
    for ns, res in cells.items():
        with BagReader(res["bag"]) as bag:
            gt = bag.read_all(f"{ns}/ground_truth/joint_states")
            ref = Simulator(bag.scene, CELLS[ns]).run(DURATION)
        assert np.array_equal(gt["t_ns"], np.round(ref.t * 1e9).astype(np.int64))
        assert np.array_equal(gt["position"][:, 2], ref.phi), ns
        phis[ns] = gt["position"][:, 2]
    assert not np.array_equal(*phis.values())   # two different landscapes, not one recorded twice

