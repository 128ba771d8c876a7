"""``shear-cell analyze`` as a user runs it: the real CLI in a subprocess, on real bags.

Bad input ends with exit 2 and one line naming the option, its value and
what is allowed (never a traceback), before any work; a failed analysis
leaves no empty ``--out`` behind; a good run writes results.json and the
report into a new or an existing directory.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from shear_cell.analysis.options import AnalysisOptions
from shear_cell.errors import BagError
from shear_cell.offline import simulate_encoder, simulate_to_bag
from shear_cell.recording import messages, topics
from shear_cell.recording.writer import BagWriter
from shear_cell.scenes import load_scene

ROOT = Path(__file__).resolve().parents[1]
# 200 Hz keeps the bags small; 300 s of `paper` hold a few dozen slips (the first after ~60 s).
FAST = ("output.rate=200", "encoder.rate=200")
# the analysis options these runs need (200 Hz: an 11-sample window; no bootstrap simulation)
QUICK = ("--set", "window=11", "--set", "friction_bias_correction=none")


def _quick_options() -> AnalysisOptions:
    """QUICK as library options."""
    return AnalysisOptions(window=11, friction_bias_correction="none")


def _analyze(*args: str | Path) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, PYTHONPATH=f"{ROOT}{os.pathsep}{os.environ.get('PYTHONPATH', '')}")
    return subprocess.run([sys.executable, "-m", "shear_cell", "analyze", *map(str, args)], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=300, check=False)


def _assert_clear_error(proc: subprocess.CompletedProcess[str], *words: str) -> None:
    assert proc.returncode == 2, (proc.returncode, proc.stdout, proc.stderr)
    assert "Traceback" not in proc.stderr, proc.stderr
    assert proc.stderr.startswith("shear-cell analyze: error: "), proc.stderr
    for w in words:
        assert w in proc.stderr, (w, proc.stderr)


@pytest.fixture(scope="module")
def bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("analyze_cli") / "bag"
    simulate_to_bag(load_scene("paper", FAST), 1, 300.0, path, progress=False)
    return path


@pytest.fixture(scope="module")
def bag_without_scene(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The encoder topic alone (as from a lab recording): no scene, no seed, no metadata."""
    path = tmp_path_factory.mktemp("analyze_cli_noscene") / "bag"
    with BagWriter(path, "mcap") as writer:
        writer.add_contract_topic(topics.ENCODER)
        for _, enc in simulate_encoder(load_scene("paper", FAST), 1, 100.0):
            t_ns = np.rint(enc.t * 1e9).astype(np.int64)
            angles = np.column_stack((enc.theta_d, enc.phi))
            writer.write_many(topics.ENCODER, t_ns.tolist(), messages.joint_state_cdr(t_ns, ("motor", "plate"), angles))
    return path


def test_out_that_is_a_file_is_refused(bag: Path, tmp_path: Path) -> None:
    target = tmp_path / "results"
    target.write_text("keep me")
    _assert_clear_error(_analyze(bag, "--out", target, *QUICK), "--out", "not an existing file")
    assert target.read_text() == "keep me"


def test_out_that_cannot_be_created_is_refused(bag: Path, tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("")
    _assert_clear_error(_analyze(bag, "--out", blocker / "sub" / "dir", *QUICK), "--out", "can be created",
                        "Not a directory")


def test_failed_analysis_leaves_no_out_directory(tmp_path: Path) -> None:
    out = tmp_path / "new" / "report"
    _assert_clear_error(_analyze(tmp_path / "no_such_bag", "--out", out), "no_such_bag")
    assert not (tmp_path / "new").exists()


@pytest.mark.parametrize(("item", "words"), [
    ("window", ("--set", "OPTION=VALUE")),
    ("windo=31", ("analysis.windo", "window")),          # unknown key: the known ones are listed
    ("window=abc", ("analysis.window", "'abc'")),
    ("grid_step=abc", ("grid_step", "'abc'")),
    ("M=[1,x]", ("M=", "'x'")),
])
def test_bad_set_is_a_clear_error(bag: Path, tmp_path: Path, item: str, words: tuple[str, ...]) -> None:
    out = tmp_path / "out"
    _assert_clear_error(_analyze(bag, "--out", out, "--set", item), *words)
    assert not out.exists()


def test_bad_config_file_is_a_clear_error(bag: Path, tmp_path: Path) -> None:
    cfg = tmp_path / "analysis.yaml"
    cfg.write_bytes(b"window: [\xff\n")
    _assert_clear_error(_analyze(bag, "--out", tmp_path / "out", "--config", cfg), "--config")
    cfg.write_text("- a list\n- not a mapping\n")
    _assert_clear_error(_analyze(bag, "--out", tmp_path / "out", "--config", cfg), "--config", "mapping")


@pytest.mark.parametrize("joints", ["motor", "motor,", "plate,plate", "a,b,c"])
def test_malformed_joints_are_a_clear_error(bag: Path, tmp_path: Path, joints: str) -> None:
    _assert_clear_error(_analyze(bag, "--out", tmp_path / "out", "--joints", joints), "--joints", repr(joints))


def test_analysis_writes_results_into_a_new_or_existing_directory(bag: Path, tmp_path: Path) -> None:
    out = tmp_path / "existing"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    proc = _analyze(bag, "--out", out, *QUICK)
    assert proc.returncode == 0, proc.stderr
    assert (out / "notes.txt").read_text() == "mine"
    flat = json.loads((out / "results.json").read_text())
    # the bag's own scene fills kappa and I; the record is the 300 s simulated (one sample period short)
    assert flat["analysis.kappa"] == 0.36 and flat["analysis.inertia"] == 0.01
    assert flat["analysis.duration"] == pytest.approx(300.0, abs=0.01)
    assert flat["events.count"] > 0
    assert (out / "report.html").stat().st_size > 0
    assert f"results: {out / 'results.json'}" in proc.stdout


def test_joint_names_the_topic_does_not_have_are_an_error(bag: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    _assert_clear_error(_analyze(bag, "--out", out, "--joints", "motor,plat", *QUICK), "motor,plat",
                        "motor, plate")
    assert not out.exists()


def test_bag_without_scene_asks_for_every_missing_value_at_once(bag_without_scene: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    proc = _analyze(bag_without_scene, "--out", out, *QUICK)
    _assert_clear_error(proc, "--set kappa=", "--set inertia=", "--set resolution=")
    assert not out.exists()
    # given all of them, the same bag is analysed
    proc = _analyze(bag_without_scene, "--out", out, *QUICK, "--set", "kappa=0.36", "--set", "inertia=0.01",
                    "--set", "resolution=3e-5", "--no-report")
    assert proc.returncode == 0, proc.stderr
    flat = json.loads((out / "results.json").read_text())
    assert flat["analysis.kappa"] == 0.36 and not any(k.startswith("scene.") for k in flat)


def test_progress_lines_when_stderr_is_not_a_terminal(bag: Path, tmp_path: Path) -> None:
    """stderr is a pipe here: the analysis says where it is in plain lines (a bar on a terminal)."""
    proc = _analyze(bag, "--out", tmp_path / "out", *QUICK, "--set", "chunk_size=2000", "--no-report",
                    "--progress-interval", "1e-6")
    assert proc.returncode == 0, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.startswith("analyze: ")]
    assert len(lines) >= 3 and "\r" not in proc.stderr, proc.stderr
    done = [i for i, ln in enumerate(lines) if ln.startswith("analyze: done (60001/60001 samples)")]
    assert len(done) == 1 and done[0] >= 2, lines          # lines while reading, then "done"
    # then the fits, which have no sample count, say they are running
    assert all(ln.startswith("analyze: fits and uncertainties") for ln in lines[done[0] + 1:]), lines
    assert len(lines) > done[0] + 1, lines
    quiet = _analyze(bag, "--out", tmp_path / "out2", *QUICK, "--no-report", "--no-progress")
    assert quiet.returncode == 0 and not quiet.stderr.strip(), quiet.stderr


def test_bag_of_a_namespaced_cell_is_analysed_with_no_flags(tmp_path: Path) -> None:
    """A cell recorded under /cell2 (``bringup --namespace cell2``, or ``ros2 bag record`` of that cell): its
    topics are /cell2/encoder/joint_states and /cell2/shear_cell/scene. The default encoder topic is the
    contract's relative name, resolved under the bag's namespace: no flag needed, and the scene is found."""
    from shear_cell.analysis.pipeline import analyze_bag
    from shear_cell.scenes.loader import scene_to_yaml

    scene = load_scene("paper", FAST)
    path = tmp_path / "cell2_bag"
    n = 0
    with BagWriter(path, "mcap") as writer:
        enc_topic, scene_topic = "/cell2/encoder/joint_states", "/cell2/shear_cell/scene"
        writer.add_topic(enc_topic, messages.JOINT_STATE, topics.topic(topics.ENCODER).qos)
        writer.add_topic(scene_topic, messages.STRING, topics.topic(topics.SCENE).qos)
        writer.write_many(scene_topic, [0], [messages.serialize(messages.string_msg(scene_to_yaml(scene, 3)),
                                                                messages.STRING)])
        for _, enc in simulate_encoder(scene, 3, 100.0):
            t_ns = np.rint(enc.t * 1e9).astype(np.int64)
            angles = np.column_stack((enc.theta_d, enc.phi))
            writer.write_many(enc_topic, t_ns.tolist(), messages.joint_state_cdr(t_ns, ("motor", "plate"), angles))
            n += t_ns.size
    proc = _analyze(path, "--out", tmp_path / "out", *QUICK, "--no-report")
    assert proc.returncode == 0, proc.stderr
    flat = json.loads((tmp_path / "out" / "results.json").read_text())
    assert flat["analysis.samples"] == n                        # every sample of /cell2/encoder/joint_states
    assert flat["scene.seed"] == 3 and flat["analysis.kappa"] == scene.spring.kappa   # constants from its scene
    # the same through the library; an absolute name is taken as it is (and this bag has no /encoder/...)
    assert analyze_bag(path, options=_quick_options()).n_samples == n
    with pytest.raises(BagError, match="/encoder/joint_states"):
        analyze_bag(path, options=_quick_options(), encoder_topic="/encoder/joint_states")


def test_the_bag_is_analysed_as_it_is_read(bag: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Memory flat in bag length: the encoder topic is decoded a chunk at a time as the analysis consumes it
    (when the first chunk has been analysed, at most the next one has been decoded), never read whole first."""
    from shear_cell.analysis import pipeline
    from shear_cell.recording.reader import BagReader

    decoded: list[int] = []

    class CountingReader(BagReader):
        def iter_chunks(self, *args, **kwargs):
            for ch in super().iter_chunks(*args, **kwargs):
                decoded.append(len(ch["t"]))
                yield ch

    monkeypatch.setattr(pipeline, "BagReader", CountingReader)
    seen: list[tuple[int, int]] = []
    opts = AnalysisOptions(window=11, friction_bias_correction="none", chunk_size=2000)
    res = pipeline.analyze_bag(bag, options=opts, progress=lambda n, total: seen.append((n, len(decoded))))
    assert len(decoded) > 20 and sum(decoded) == res.n_samples     # many chunks, every sample analysed
    assert seen[0][1] <= 2, seen[:3]
    assert all(k <= n // 2000 + 1 for n, k in seen), seen[:5]       # never more than one chunk ahead
