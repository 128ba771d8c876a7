"""Offline pipeline and the `scenes` / `simulate` verbs.

The pipeline is checked against a synthetic simulator with the
``shear_cell.plate.simulator.Simulator`` interface (so the bag contents have
an independent expectation), and end to end with the real Simulator (same
seed -> bit-identical bag, different seed -> different).
"""
from __future__ import annotations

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
from shear_cell.recording import topics as T  # noqa: N812 (T: the topic contract)
from shear_cell.scenes import list_scenes, load_scene

ROOT = Path(__file__).resolve().parents[1]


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
        k = np.arange(self._k, math.floor(t_end * rate + 1e-9) + 1)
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


def test_run_limits_fail_before_work(tmp_path: Path) -> None:
    """One seed range, bounded duration and chunk, enough ground-truth samples: errors name the option."""
    scene = load_scene("paper")
    before = FakeSimulator.instances
    cases = [({"seed": 2**64}, "--seed"), ({"seed": 2**63}, "--seed"), ({"duration": 1e12}, "--duration"),
             ({"chunk_duration": 1e-9}, "--chunk"), ({"chunk_duration": 1e6}, "--chunk")]
    for kwargs, key in cases:
        args = {"seed": 1, "duration": 10.0, "chunk_duration": 10.0, **kwargs}
        with pytest.raises(ParameterError) as info:
            offline.simulate_to_bag(scene, args["seed"], args["duration"], tmp_path / "x",
                                    chunk_duration=args["chunk_duration"], simulator_factory=FakeSimulator)
        assert info.value.key == key, kwargs
    slow = load_scene("paper", ["output.rate=0.05"])  # one ground-truth sample in 10 s: no encoder record
    with pytest.raises(ParameterError, match=r"output\.rate=0\.05 .* >= 1/--duration = 0\.1 Hz"):
        offline.simulate_to_bag(slow, 1, 10.0, tmp_path / "x", simulator_factory=FakeSimulator)
    with pytest.raises(ParameterError, match="ground_truth_rate"):
        offline.simulate_to_bag(scene, 1, 1.0, tmp_path / "x", simulator_factory=FakeSimulator,
                                record=offline.Recording(ground_truth_rate=300.0))  # 1000 / 300 not an integer
    assert FakeSimulator.instances == before and not (tmp_path / "x").exists()


@pytest.mark.parametrize(("argv", "key"), [
    (["--set", "encoder.rate=1e9"], "encoder.rate"), (["--set", "output.rate=1e9"], "output.rate"),
    (["--seed", "-1"], "--seed"), (["--record", "encoder,gt"], "--record"),
    (["--ground-truth-rate", "7"], "--ground-truth-rate"), (["--duration", "1e12"], "--duration"),
    (["--chunk", "1e-9"], "--chunk")])
def test_cli_bad_input_is_a_clear_error(tmp_path: Path, argv: list[str], key: str,
                                        capsys: pytest.CaptureFixture[str]) -> None:
    # in-process: main() turns ShearCellError into exit 2; any other exception would fail this test
    assert main(["simulate", "paper", "--duration", "1", "--out", str(tmp_path / "bag"), *argv]) == 2
    assert f"error: {key}=" in capsys.readouterr().err
    assert not (tmp_path / "bag").exists()


def test_cli_unwritable_out_is_a_clear_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "file").write_text("not a directory")
    assert main(["simulate", "paper", "--duration", "1", "--out", str(tmp_path / "file" / "bag")]) == 2
    assert "cannot create the bag directory: Not a directory" in capsys.readouterr().err


def test_recording_selection_and_ground_truth_rate(tmp_path: Path) -> None:
    """--record groups choose the topics; the ground truth at output.rate / k is every k-th true sample."""
    scene = load_scene("paper", ["encoder.rate=400"])
    lean = offline.Recording(groups=("encoder", "ground_truth"), ground_truth_rate=100.0)
    offline.simulate_to_bag(scene, 5, 3.0, tmp_path / "lean", chunk_duration=0.7, simulator_factory=FakeSimulator,
                            record=lean)
    offline.simulate_to_bag(scene, 5, 3.0, tmp_path / "enc", simulator_factory=FakeSimulator,
                            record=offline.Recording(groups=("encoder",)))
    truth = FakeSimulator(scene, 5).run(3.0)
    every10 = np.flatnonzero(np.rint(truth.t * 1000).astype(int) % 10 == 0)
    with BagReader(tmp_path / "lean") as bag:
        assert set(bag.topics) == {T.SCENE, T.MOTOR_COMMAND, T.ENCODER, T.GT_JOINTS, T.GT_FRICTION}
        gt = bag.read_all(T.GT_JOINTS)
        assert np.array_equal(gt["t_ns"], np.rint(truth.t[every10] * 1e9).astype(np.int64))
        assert np.array_equal(gt["position"][:, 2], truth.phi[every10])
        assert np.array_equal(bag.read_all(T.GT_FRICTION)["effort"][:, 1], truth.tau_s[every10])
        expect = EncoderModel(scene.encoder, 5).push(truth.t, truth.theta_d, truth.phi, truth.omega_d, truth.v)
        assert np.array_equal(bag.read_all(T.ENCODER)["position"][:, 1], expect.phi)  # encoder: all samples
        assert bag.metadata["custom_data"]["shear_cell.ground_truth_rate"] == "100.0"
    with BagReader(tmp_path / "enc") as bag:
        assert set(bag.topics) == {T.SCENE, T.MOTOR_COMMAND, T.ENCODER}
        assert bag.scene == scene and bag.seed == 5


def test_cli_default_seed_is_recorded(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(offline, "_default_factory", FakeSimulator)
    assert main(["simulate", "paper", "--duration", "1", "--out", str(tmp_path / "bag"), "--no-progress"]) == 0
    with BagReader(tmp_path / "bag") as bag:
        assert bag.seed == offline.DEFAULT_SEED == 0
        assert set(bag.topics) == {T.SCENE, T.MOTOR_COMMAND, T.ENCODER, T.GT_JOINTS, T.GT_FRICTION}  # the default


def test_progress_lines_when_not_a_terminal(monkeypatch: pytest.MonkeyPatch) -> None:
    import io

    from shear_cell import progress

    now = [100.0]
    monkeypatch.setattr(progress.time, "monotonic", lambda: now[0])
    stream = io.StringIO()  # a log file: no bar, a line every log_interval seconds of wall time
    with progress.Progress(200.0, "simulate", unit="s", stream=stream, log_interval=5.0) as bar:
        bar.update(10.0)
        assert stream.getvalue() == ""
        now[0] += 5.0
        bar.update(50.0)
        now[0] += 1.0
        bar.update(60.0)
        now[0] += 5.0
        bar.update(150.0)
    lines = stream.getvalue().splitlines()
    assert lines == ["simulate: 25.0% (50/200 s) after 5 s, eta 15 s",
                     "simulate: 75.0% (150/200 s) after 11 s, eta 4 s",
                     "simulate: done (150/200 s) after 11 s"]
    assert "\r" not in stream.getvalue()


def test_heartbeat_lines_for_a_phase_without_a_count() -> None:
    """A line per interval from a thread, whatever the stream; a failing detail is named, never fatal."""
    import io
    import re
    import threading

    from shear_cell.progress import Heartbeat

    stream = io.StringIO()  # not a terminal
    calls: list[int] = []
    second = threading.Event()

    def detail() -> str:
        calls.append(1)
        if len(calls) == 2:
            second.set()
            raise RuntimeError("size not known yet")
        return f"bag {len(calls)} MB"

    with Heartbeat("node graph", 0.01, detail, prefix="demo", stream=stream) as hb:
        assert hb.started
        assert second.wait(60)
    assert not [t for t in threading.enumerate() if t.name == "heartbeat-node graph"]  # stopped with the block
    lines = stream.getvalue().splitlines()
    assert lines[0] == "demo: node graph ..."
    assert re.fullmatch(r"demo: node graph: \d+ s, bag 1 MB", lines[1]), lines
    assert re.fullmatch(r"demo: node graph: \d+ s, \(RuntimeError\)", lines[2]), lines
    assert all(re.fullmatch(r"demo: node graph: \d+ s, bag \d+ MB", ln) for ln in lines[3:]), lines
    quiet = io.StringIO()
    hb = Heartbeat("fits", 0.0, prefix="analyze", stream=quiet)
    hb.stop()  # before start: nothing to stop
    assert not hb.started
    hb.start()
    hb.start()  # a second start does nothing
    hb.stop()
    hb.stop()
    assert hb.started and hb.elapsed >= 0 and quiet.getvalue() == ""


def test_bag_is_readable_by_the_mcap_library(tmp_path: Path) -> None:
    """zstd chunks, summary and the rosbag2 metadata record as the mcap library (Foxglove) reads them."""
    reader_mod = pytest.importorskip("mcap.reader")
    pytest.importorskip("zstandard")
    scene = load_scene("paper")
    offline.simulate_to_bag(scene, 2, 8.0, tmp_path / "bag", simulator_factory=FakeSimulator,
                            record=offline.RECORD_ALL)
    with BagReader(tmp_path / "bag") as bag:
        ours = {t: bag.read_all(t)["log_t_ns"].tolist() for t in bag.topics}
    with open(tmp_path / "bag" / "bag.mcap", "rb") as fh:
        reader = reader_mod.make_reader(fh, validate_crcs=True)
        summary = reader.get_summary()
        assert {c.compression for c in summary.chunk_indexes} == {"zstd"}
        theirs: dict[str, list[int]] = {}
        for _, channel, message in reader.iter_messages(log_time_order=True):
            theirs.setdefault(channel.topic, []).append(message.log_time)
        assert [m.name for m in reader.iter_metadata()] == ["rosbag2"]
    assert theirs == ours and summary.statistics.message_count == sum(map(len, ours.values()))


def test_slow_chunks_are_shortened_without_changing_the_record() -> None:
    """The real simulator in chunks shortened by wall time (as for a slow scene) gives the same samples."""
    from shear_cell.plate.simulator import Simulator

    scene = load_scene("paper", ["encoder.jitter=1e-5"])

    def run(wall_target: float | None) -> tuple[list[float], np.ndarray, np.ndarray]:
        chunks = list(offline._run_chunks(Simulator(scene, 4), EncoderModel(scene.encoder, 4), 3.0, 1.0,
                                          wall_target=wall_target))
        ends = [t for t, _, _ in chunks]
        gt = np.concatenate([np.column_stack((g.t, g.phi, g.v, g.tau_s)) for _, g, _ in chunks])
        enc = np.concatenate([np.column_stack((e.t, e.phi)) for _, _, e in chunks])
        return ends, gt, enc

    ends_a, gt_a, enc_a = run(None)
    ends_b, gt_b, enc_b = run(1e-9)  # every chunk "too slow": down to 1 ms of simulated time
    assert ends_a == [1.0, 2.0, 3.0] and len(ends_b) > 100 and ends_b[-1] == 3.0
    assert np.array_equal(gt_a, gt_b) and np.array_equal(enc_a, enc_b)
