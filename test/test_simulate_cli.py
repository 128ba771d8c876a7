"""Offline pipeline and the `scenes` / `simulate` verbs.

The pipeline is checked against a synthetic simulator with the
``shear_cell.plate.simulator.Simulator`` interface (so the bag contents have
an independent expectation), and end to end with the real Simulator when it
can be imported (same seed -> bit-identical bag, different seed -> different).
"""
from __future__ import annotations

import importlib.util
import math
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from shear_cell import offline
from shear_cell.cli.main import build_parser, main
from shear_cell.encoder import EncoderModel
from shear_cell.errors import BagError, ParameterError
from shear_cell.recording import BagReader
from shear_cell.recording import topics as T
from shear_cell.scenes import list_scenes, load_scene

ROOT = Path(__file__).resolve().parents[1]


def _has_simulator() -> bool:
    try:
        return importlib.util.find_spec("shear_cell.plate.simulator") is not None
    except ModuleNotFoundError:
        return False


class FakeSimulator:
    """Analytic ground truth k/rate in (t_prev, t_end], chunk-invariant, seeded."""

    instances = 0

    def __init__(self, scene, seed: int) -> None:
        FakeSimulator.instances += 1
        self.scene, self.seed, self.t, self._k = scene, seed, 0.0, 0

    def omega_theta(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Zero-order-hold steps of omega_D and their exact integral theta_D."""
        d = self.scene.drive
        omega, theta, prev = np.full_like(t, d.omega), d.omega * t, d.omega
        for ti, wi in zip(d.times, d.omegas, strict=True):
            omega[t >= ti] = wi
            theta = theta + (wi - prev) * np.maximum(t - ti, 0.0)
            prev = wi
        return omega, theta

    def run(self, t_end: float) -> SimpleNamespace:
        rate = self.scene.output.rate
        k = np.arange(self._k, int(math.floor(t_end * rate + 1e-9)) + 1)
        self._k = int(k[-1]) + 1 if k.size else self._k
        self.t = t_end
        t = k * (1.0 / rate)
        om, theta = self.omega_theta(t)
        phi = theta - 0.01 * (1 + np.sin(3 * t))
        v = om - 0.03 * np.cos(3 * t)
        tau_s = 0.02 * np.sin(0.7 * k + self.seed)
        return SimpleNamespace(t=t, theta_d=theta, stretch=theta - phi, phi=phi, omega_d=om, v=v,
                               tau_d=0.1 + 0.01 * v, tau_s=tau_s, stuck=np.abs(v) < 1e-3)


def _all(bag: BagReader) -> dict[str, dict]:
    return {topic: bag.read_all(topic) for topic in bag.topics}


def _same(a: dict[str, dict], b: dict[str, dict]) -> bool:
    if a.keys() != b.keys():
        return False
    for topic in a:
        for key, val in a[topic].items():
            other = b[topic][key]
            if isinstance(val, np.ndarray):
                if val.shape != other.shape or not np.array_equal(val, other):
                    return False
            elif val != other:
                return False
    return True


def test_help_for_every_verb() -> None:
    parser = build_parser()
    for verb in ("scenes", "simulate"):
        with pytest.raises(SystemExit) as info:
            parser.parse_args([verb, "--help"])
        assert info.value.code == 0
    out = subprocess.run([sys.executable, "-m", "shear_cell", "simulate", "--help"], cwd=ROOT,
                         capture_output=True, text=True, check=True).stdout
    for option in ("--duration", "--seed", "--out", "--storage", "--set"):
        assert option in out


def test_scenes_verb_lists_every_scene(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["scenes"]) == 0
    out = capsys.readouterr().out
    for name, description in list_scenes().items():
        assert any(line.startswith(name) and description in line for line in out.splitlines())
    assert main(["scenes", "--show", "abbm", "--set", "drive.omega=0.002"]) == 0
    assert "omega: 0.002" in capsys.readouterr().out


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_pipeline_writes_the_contract(tmp_path: Path, storage: str) -> None:
    scene = load_scene("paper", ["encoder.rate=400", "encoder.jitter=1e-5", "drive.profile=steps",
                                 "drive.times=[1.5]", "drive.omegas=[0.01]"])
    res = offline.simulate_to_bag(scene, 5, 3.0, tmp_path / "bag", storage=storage, chunk_duration=0.7,
                                  simulator_factory=FakeSimulator)
    truth = FakeSimulator(scene, 5).run(3.0)
    with BagReader(tmp_path / "bag") as bag:
        assert set(bag.topics) == set(offline.TOPIC_ORDER)
        assert all(bag.topics[name] == T.topic(name).type for name in bag.topics)
        assert bag.scene == scene and bag.seed == 5
        gt = bag.read_all(T.GT_JOINTS)
        assert np.array_equal(gt["position"], np.column_stack((truth.theta_d, truth.stretch, truth.phi)))
        assert np.array_equal(gt["velocity"][:, 2], truth.v)
        assert np.array_equal(gt["velocity"][:, 1], truth.omega_d - truth.v)
        assert np.allclose(gt["effort"][:, 0], scene.spring.kappa * truth.stretch, rtol=1e-15, atol=0)
        assert np.array_equal(gt["effort"][:, 2], truth.tau_d + truth.tau_s)
        assert np.array_equal(gt["t_ns"], np.rint(truth.t * 1e9).astype(np.int64))
        fr = bag.read_all(T.GT_FRICTION)
        assert fr["names"] == ("tau_d", "tau_s")
        assert np.array_equal(fr["effort"], np.column_stack((truth.tau_d, truth.tau_s)))
        assert np.array_equal(bag.read_all(T.CLOCK)["t_ns"], gt["t_ns"])
        enc = bag.read_all(T.ENCODER)
        expect = EncoderModel(scene.encoder, 5).push(truth.t, truth.theta_d, truth.phi, truth.omega_d, truth.v)
        assert np.array_equal(enc["position"], np.column_stack((expect.theta_d, expect.phi)))
        assert np.array_equal(enc["t_ns"], np.rint(expect.t * 1e9).astype(np.int64))
        cmd = bag.read_all(T.MOTOR_COMMAND)
        # on change (t = 0, 1.5 s) and once per new simulated second
        assert cmd["t"].tolist() == [0.0, 1.0, 1.5, 2.0, 3.0]
        assert cmd["angular_z"].tolist() == [0.005, 0.005, 0.01, 0.01, 0.01]
        assert bag.read_all(T.SCENE)["data"][0].startswith("# shear_cell scene")
        # log times in order (the bag plays back in time order)
        raw = bag._reader
        logs = [stamp for _, stamp, _ in raw.messages()]
        assert logs == sorted(logs)
    assert res.counts[T.GT_JOINTS] == len(truth.t)
    assert res.mean_velocity == pytest.approx((truth.phi[-1] - truth.phi[0]) / 3.0)


def test_chunk_size_does_not_change_the_bag(tmp_path: Path) -> None:
    scene = load_scene("paper", ["encoder.jitter=2e-5"])
    for name, chunk in (("a", 10.0), ("b", 0.37)):
        offline.simulate_to_bag(scene, 1, 2.0, tmp_path / name, chunk_duration=chunk,
                                simulator_factory=FakeSimulator)
    with BagReader(tmp_path / "a") as a, BagReader(tmp_path / "b") as b:
        assert _same(_all(a), _all(b))


def test_bad_input_fails_before_work(tmp_path: Path) -> None:
    scene = load_scene("paper")
    before = FakeSimulator.instances
    for kwargs, key in (({"duration": 0.0}, "--duration"), ({"duration": math.nan}, "--duration"),
                        ({"seed": -1}, "--seed"), ({"storage": "rosbag1"}, "--storage")):
        args = {"scene": scene, "seed": 1, "duration": 1.0, "out": tmp_path / "x", **kwargs}
        storage = args.pop("storage", "mcap")
        with pytest.raises(ParameterError) as info:
            offline.simulate_to_bag(**args, storage=storage, simulator_factory=FakeSimulator)
        assert info.value.key == key
    (tmp_path / "exists").mkdir()
    with pytest.raises(BagError, match="refusing to overwrite"):
        offline.simulate_to_bag(scene, 1, 1.0, tmp_path / "exists", simulator_factory=FakeSimulator)
    assert FakeSimulator.instances == before
    assert not (tmp_path / "x").exists()


def test_cli_simulate_with_fake(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setattr(offline, "_default_factory", FakeSimulator)
    out = tmp_path / "bag"
    argv = ["simulate", "paper", "--duration", "1.5", "--seed", "3", "--out", str(out),
            "--storage", "sqlite3", "--set", "spring.kappa=0.5", "--no-progress"]
    assert main(argv) == 0
    assert "/encoder/joint_states" in capsys.readouterr().out
    with BagReader(out) as bag:
        assert bag.scene.spring.kappa == 0.5 and bag.seed == 3 and bag.metadata["storage"] == "sqlite3"
    assert main(argv) == 2  # refuses to overwrite
    assert "refusing to overwrite" in capsys.readouterr().err
    assert main(["simulate", "paper", "--duration", "1", "--seed", "3", "--out", str(tmp_path / "y"),
                 "--set", "plate.inertia=-1"]) == 2
    assert "plate.inertia=-1.0" in capsys.readouterr().err
    assert not (tmp_path / "y").exists()


@pytest.mark.skipif(not _has_simulator(), reason="shear_cell.plate.simulator not importable yet")
def test_real_simulator_is_reproducible(tmp_path: Path) -> None:
    scene = load_scene("paper", ["encoder.jitter=1e-5"])
    for name, seed in (("a", 7), ("b", 7), ("c", 8)):
        offline.simulate_to_bag(scene, seed, 2.0, tmp_path / name, chunk_duration=0.6)
    with BagReader(tmp_path / "a") as a, BagReader(tmp_path / "b") as b, BagReader(tmp_path / "c") as c:
        da, db, dc = _all(a), _all(b), _all(c)
    assert _same(da, db)
    assert not _same(da, dc)
    assert not np.array_equal(da[T.GT_FRICTION]["effort"][:, 1], dc[T.GT_FRICTION]["effort"][:, 1])
    gt = da[T.GT_JOINTS]
    assert np.all(gt["velocity"][:, 2] >= 0)
    assert np.allclose(gt["position"][:, 0] - gt["position"][:, 2], gt["position"][:, 1], atol=1e-9)


def test_progress_bar_draws_only_when_enabled() -> None:
    import io

    from shear_cell.progress import Progress

    stream = io.StringIO()
    with Progress(20.0, "simulate", unit="s", stream=stream, enabled=True, min_interval=0.0) as bar:
        bar.update(5.0)
        bar.update(20.0)
    text = stream.getvalue()
    assert " 25.0% 5/20 s" in text and "100.0% 20/20 s" in text and text.endswith("\n")
    quiet = io.StringIO()  # not a terminal: off by default
    with Progress(20.0, stream=quiet) as bar:
        bar.update(10.0)
    assert quiet.getvalue() == ""
