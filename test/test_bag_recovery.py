"""Bags that survive their writer: real writer processes killed with real signals, truncated files,
full disks; `shear-cell bag recover` keeps every message written before the last flush, bit for bit.

The expectation is independent of the writer: each test regenerates the messages the writer was
given (deterministic payloads) and compares what a reader finds after recovery, message by message.
"""
from __future__ import annotations

import errno
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag2 import Reader, StoragePlugin, Writer

from shear_cell.errors import BagError
from shear_cell.recording import BagReader, BagWriter
from shear_cell.recording import messages as M  # noqa: N812 (as in test_bag.py)
from shear_cell.recording import topics as T  # noqa: N812
from shear_cell.recording.recover import bag_state, recover_bag

ROOT = Path(__file__).resolve().parents[1]
STORAGES = ("mcap", "sqlite3")
TOPICS = (T.CLOCK, T.ENCODER)
BATCH = 500  # messages per topic and write call


def batch(k: int) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """Write call k of the synthetic writer: one block per topic (payloads a pure function of k)."""
    t = (k * BATCH + np.arange(BATCH)) * 1_000_000
    rng = np.random.default_rng(k)
    return [(T.CLOCK, t, M.clock_array(t)),
            (T.ENCODER, t, M.joint_state_array(t, ("motor", "plate"), rng.standard_normal((BATCH, 2))))]


def expected(n_batches: int) -> dict[str, list[tuple[int, bytes]]]:
    out: dict[str, list[tuple[int, bytes]]] = {t: [] for t in TOPICS}
    for k in range(n_batches):
        for topic, t, rows in batch(k):
            out[topic] += [(int(s), bytes(r)) for s, r in zip(t, rows, strict=True)]
    return out


def read_messages(path: Path) -> dict[str, list[tuple[int, bytes]]]:
    """Every message as rosbags reads it (log time, CDR bytes), per topic."""
    out: dict[str, list[tuple[int, bytes]]] = {}
    with Reader(path) as r:
        for conn, stamp, raw in r.messages():
            out.setdefault(conn.topic, []).append((stamp, bytes(raw)))
    return out


WRITER = textwrap.dedent("""
    import sys, time
    sys.path.insert(0, {root!r}); sys.path.insert(0, {test!r})
    from shear_cell.recording import BagWriter
    from test_bag_recovery import TOPICS, batch
    with BagWriter({path!r}, {storage!r}, chunk_size=65536, flush_period=60.0,
                   metadata={{"shear_cell.seed": "7"}}) as bag:
        for topic in TOPICS:
            bag.add_contract_topic(topic)
        k = 0
        while True:
            bag.write_blocks(batch(k))
            k += 1
            if k % 3 == 0:
                bag.flush()
                print("flushed", k, flush=True)
            time.sleep(0.002)
""")


def start_writer(path: Path, storage: str) -> subprocess.Popen[str]:
    code = WRITER.format(root=str(ROOT), test=str(ROOT / "test"), path=str(path), storage=storage)
    return subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def wait_for_flushes(proc: subprocess.Popen[str], n: int) -> int:
    """Batches flushed when the writer has reported ``n`` flushes."""
    assert proc.stdout is not None
    flushed = 0
    for _ in range(n):
        line = proc.stdout.readline()
        assert line.startswith("flushed"), (line, proc.stderr.read() if proc.poll() is not None else "")
        flushed = int(line.split()[1])
    return flushed


@pytest.mark.parametrize("storage", STORAGES)
def test_sigkill_keeps_everything_flushed_bit_for_bit(tmp_path: Path, storage: str) -> None:
    path = tmp_path / "bag"
    proc = start_writer(path, storage)
    try:
        flushed = wait_for_flushes(proc, 4)
        os.kill(proc.pid, signal.SIGKILL)  # mid-run: the writer is writing the next batches
    finally:
        proc.kill()
        proc.wait()
    assert proc.returncode == -signal.SIGKILL
    state = bag_state(path)
    assert not state.finished and state.recoverable
    with pytest.raises(BagError, match="shear-cell bag recover"):
        BagReader(path).open()
    report = recover_bag(path)
    assert not report.was_finished
    assert bag_state(path).finished
    got = read_messages(path)
    want = expected(flushed + 50)  # more than can have been written after the last flush
    for topic in TOPICS:
        n = len(got[topic])
        assert n >= flushed * BATCH, (topic, n, flushed)
        assert got[topic] == want[topic][:n], topic  # a prefix of what was written, byte for byte
        assert report.counts[topic] == n
    with BagReader(path) as bag:  # the recovered bag has its metadata: custom data and QoS kept
        assert bag.seed == 7
        assert bag.message_count(T.ENCODER) == len(got[T.ENCODER])
        assert bag.read_all(T.ENCODER)["t_ns"].size == len(got[T.ENCODER])
        assert {c.topic: c.ext.offered_qos_profiles for c in bag._reader.connections} == \
            {t: [T.rosbags_qos(T.topic(t).qos)] for t in TOPICS}
    assert recover_bag(path).was_finished  # idempotent


@pytest.mark.parametrize("storage", STORAGES)
def test_recovery_refuses_a_live_writer(tmp_path: Path, storage: str) -> None:
    path = tmp_path / "bag"
    proc = start_writer(path, storage)
    try:
        wait_for_flushes(proc, 1)
        assert not bag_state(path).finished
        with pytest.raises(BagError, match="being written by a running process"):
            recover_bag(path)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()


def _finished_bag(path: Path, n_batches: int, writer: str) -> dict[str, list[tuple[int, bytes]]]:
    """A finished MCAP bag of ``n_batches`` batches, by our writer or the rosbags Writer (schemas in chunks)."""
    if writer == "shear_cell":
        with BagWriter(path, "mcap", chunk_size=65536) as bag:
            for topic in TOPICS:
                bag.add_contract_topic(topic)
            for k in range(n_batches):
                bag.write_blocks(batch(k))
    else:
        ts = M.typestore()
        with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
            conns = {t: w.add_connection(t, T.topic(t).type, typestore=ts) for t in TOPICS}
            for k in range(n_batches):
                for topic, t, rows in batch(k):
                    for s, r in zip(t.tolist(), rows, strict=True):
                        w.write(conns[topic], s, bytes(r))
    return read_messages(path)


@pytest.mark.parametrize("writer", ["shear_cell", "rosbags"])
@pytest.mark.parametrize("form", ["directory", "bare file"])
def test_truncated_at_half_keeps_every_complete_chunk(tmp_path: Path, writer: str, form: str) -> None:
    original = _finished_bag(tmp_path / "full", 40 if writer == "shear_cell" else 120, writer)
    with Reader(tmp_path / "full") as r:
        chunks = list(r.storage.storages[0].chunks)
        assert len(chunks) > 4
    cut_dir = tmp_path / "cut"
    shutil.copytree(tmp_path / "full", cut_dir)
    mcap = next(cut_dir.glob("*.mcap"))
    size = mcap.stat().st_size
    with open(mcap, "r+b") as fh:
        fh.truncate(size // 2)
    (cut_dir / "metadata.yaml").unlink()  # as a copy cut short in transfer would be
    with pytest.raises(BagError, match="unfinished"):
        BagReader(cut_dir).open()
    report = recover_bag(cut_dir if form == "directory" else mcap)
    # independent expectation: the chunks the original's own index places before the cut
    complete = [c for c in chunks if c.chunk_start_offset + c.chunk_length <= size // 2]
    n_expected = sum(sum(c.channel_count.values()) for c in complete)
    assert report.chunks == len(complete) and report.message_count == n_expected
    if form == "directory":
        got = read_messages(cut_dir)
    else:
        got = {}
        with BagReader(mcap) as bag:  # a bare .mcap is read directly
            for topic in TOPICS:
                chunk = bag.read_all(topic)
                got[topic] = list(zip(chunk["log_t_ns"].tolist(), [None] * chunk["t"].size, strict=True))
    for topic in TOPICS:
        n = len(got[topic])
        assert n > 0
        if form == "directory":
            assert got[topic] == original[topic][:n]
        else:
            assert [s for s, _ in got[topic]] == [s for s, _ in original[topic][:n]]
    assert sum(len(v) for v in got.values()) == n_expected


def test_a_corrupt_chunk_ends_the_recovered_part(tmp_path: Path) -> None:
    original = _finished_bag(tmp_path / "full", 20, "shear_cell")
    with Reader(tmp_path / "full") as r:
        chunks = list(r.storage.storages[0].chunks)
    mcap = tmp_path / "full" / "full.mcap"
    third = chunks[2]
    data = bytearray(mcap.read_bytes())
    at = third.chunk_start_offset + third.chunk_length - 10  # inside the compressed records
    data[at] ^= 0xFF
    cut = data[:chunks[5].chunk_start_offset + 100]  # and the writer died later on
    mcap.write_bytes(bytes(cut))
    report = recover_bag(tmp_path / "full")
    assert report.chunks == 2
    got = read_messages(tmp_path / "full")
    for topic in TOPICS:
        assert got[topic] == original[topic][:len(got[topic])]
    assert sum(len(v) for v in got.values()) == sum(sum(c.channel_count.values()) for c in chunks[:2])


def test_time_flush_puts_a_quiet_writer_on_disk(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A chunk is closed flush_period after its first message even when it is far from full."""
    from shear_cell.recording import mcap_writer

    now = [1000.0]
    monkeypatch.setattr(mcap_writer.time, "monotonic", lambda: now[0])
    path = tmp_path / "bag"
    with BagWriter(path, "mcap", flush_period=0.5, threaded=False) as bag:
        bag.add_contract_topic(T.CLOCK)
        bag.write_many(T.CLOCK, [0], M.clock_cdr([0]))
        bag.flush_if_due()
        on_disk = recover_copy(path, tmp_path / "c1")
        assert on_disk == 0  # still in the open chunk
        now[0] += 0.6
        bag.write_many(T.CLOCK, [1], M.clock_cdr([1]))  # the next write closes the chunk
        assert recover_copy(path, tmp_path / "c2") == 2
        bag.write_many(T.CLOCK, [2], M.clock_cdr([2]))
        now[0] += 0.6
        bag.flush_if_due()  # an idle timer closes it too
        assert recover_copy(path, tmp_path / "c3") == 3


def recover_copy(path: Path, copy: Path) -> int:
    """Messages a recovery of a snapshot of the live bag would keep."""
    shutil.copytree(path, copy)
    return recover_bag(copy).message_count


# --- shear-cell simulate under signals and full disks --------------------------------------------

SIM_ARGS = ["paper", "--duration", "1e5", "--record", "encoder", "--seed", "3", "--no-progress", "--chunk", "2"]


def start_simulate(out: Path, *extra: str, preexec: object = None) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, "-m", "shear_cell", "simulate", *SIM_ARGS, "--out", str(out), *extra],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=preexec)  # type: ignore[arg-type]  # noqa: PLW1509 (setrlimit only)


def wait_for_chunks(out: Path, proc: subprocess.Popen[str], nbytes: int = 200_000) -> None:
    """Until the bag's storage file holds ``nbytes`` (the run is under way)."""
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        files = list(out.glob("*.mcap")) + list(out.glob("*.db3*")) if out.exists() else []
        if sum(f.stat().st_size for f in files) >= nbytes:
            return
        time.sleep(0.05)
    raise AssertionError(f"simulate did not get going: rc={proc.poll()} {proc.communicate()[1] if proc.poll() else ''}")


def reference_encoder(duration: float) -> np.ndarray:
    """The encoder positions the simulate run records, computed in memory (offline.simulate_encoder)."""
    from shear_cell.offline import simulate_encoder
    from shear_cell.scenes import load_scene

    parts = [np.column_stack((s.theta_d, s.phi)) for _, s in simulate_encoder(load_scene("paper"), 3, duration,
                                                                              chunk_duration=2.0)]
    return np.concatenate(parts)


def check_prefix(out: Path) -> int:
    with BagReader(out) as bag:
        enc = bag.read_all(T.ENCODER)
        assert bag.seed == 3 and bag.scene is not None
    n = enc["t"].size
    assert n > 0
    ref = reference_encoder(float(enc["t"][-1]) + 1e-3)
    assert np.array_equal(enc["position"], ref[:n])  # bit for bit
    return n


@pytest.mark.parametrize(("signals", "code"), [([signal.SIGTERM], 143), ([signal.SIGINT, signal.SIGINT], 130)])
def test_simulate_finishes_its_bag_on_signals(tmp_path: Path, signals: list[int], code: int) -> None:
    out = tmp_path / "bag"
    proc = start_simulate(out)
    wait_for_chunks(out, proc)
    for sig in signals:
        proc.send_signal(sig)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == code, stderr
    assert "Traceback" not in stderr
    assert f"stopped by {signal.Signals(signals[0]).name}" in stdout
    assert bag_state(out).finished
    check_prefix(out)


def test_simulate_killed_is_recovered(tmp_path: Path) -> None:
    out = tmp_path / "bag"
    proc = start_simulate(out)
    wait_for_chunks(out, proc, 400_000)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    from shear_cell.cli.main import main

    assert main(["bag", "recover", str(out)]) == 0
    assert check_prefix(out) > 1000


def _file_size_limit(limit: int) -> object:
    def apply() -> None:
        import resource

        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # then a write past the limit fails with EFBIG
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    return apply


@pytest.mark.parametrize("storage", STORAGES)
def test_simulate_on_a_full_disk_keeps_what_fitted(tmp_path: Path, storage: str) -> None:
    out = tmp_path / "bag"
    proc = start_simulate(out, "--storage", storage, preexec=_file_size_limit(1_500_000))
    _, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 2, stderr
    assert "Traceback" not in stderr
    cause = "File too large" if storage == "mcap" else "disk I/O error"  # sqlite3 does not pass EFBIG on
    assert cause in stderr and "the bag was closed with the" in stderr, stderr
    assert bag_state(out).finished
    assert check_prefix(out) > 1000


def test_enospc_in_the_writer_thread_keeps_the_complete_chunks(tmp_path: Path,
                                                              monkeypatch: pytest.MonkeyPatch) -> None:
    """ENOSPC from the kernel (injected at the write call) while chunks are written by the thread."""
    from shear_cell.recording import mcap_writer

    capacity = 400_000  # a disk that holds this many bytes of the file
    real = os.write

    def write(fd: int, data: memoryview) -> int:
        room = capacity - os.lseek(fd, 0, os.SEEK_CUR)  # bytes the disk still takes at this offset
        if room <= 0:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real(fd, data[:room])

    monkeypatch.setattr(mcap_writer, "_os_write", write)
    path = tmp_path / "bag"

    def record() -> None:
        with BagWriter(path, "mcap", chunk_size=65536) as bag:
            for topic in TOPICS:
                bag.add_contract_topic(topic)
            for k in range(200):
                bag.write_blocks(batch(k))

    with pytest.raises(BagError, match=r"No space left on device.*the bag was closed with the") as info:
        record()
    assert "bag recover" not in str(info.value)  # the summary fitted in the space given back
    monkeypatch.setattr(mcap_writer, "_os_write", real)
    assert bag_state(path).finished
    got = read_messages(path)
    want = expected(200)
    for topic in TOPICS:
        assert 0 < len(got[topic]) < len(want[topic])
        assert got[topic] == want[topic][:len(got[topic])]


def test_the_writer_keeps_its_chunk_list_packed() -> None:
    """A recorder's hour holds ~40 000 chunks: their index costs < 200 B each and says what the objects said."""
    import tracemalloc

    from shear_cell.recording import mcap_format as fmt
    from shear_cell.recording.mcap_writer import _ChunkLog

    rng = np.random.default_rng(5)
    infos = []
    for k in range(20_000):
        cid = int(rng.integers(1, 7))
        counts = {cid: int(rng.integers(0, 1000))} if k % 7 else {cid: 0, 9: int(rng.integers(1, 5))}
        start = 1_000_000 * k + int(rng.integers(0, 1000))
        infos.append(fmt.ChunkInfo(start, start + int(rng.integers(0, 10**6)), 4096 * k, 3000,
                                   dict.fromkeys(counts, 4096 * k + 3000), 40, "zstd", 2900, 9000, counts))
    tracemalloc.start()
    log = _ChunkLog()
    for info in infos:
        log.append(info)
    size, _ = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert size / len(infos) < 200                                   # bytes per chunk (the objects: ~1 kB)
    assert log.statistics() == fmt.Statistics.of(infos)
    assert (log.index_records(), len(log)) == fmt.chunk_index(infos)
    for _ in range(3):                                               # a full disk gives up the newest chunks
        assert log.pop() == infos.pop().offset
    assert log.statistics() == fmt.Statistics.of(infos)
    assert (log.index_records(), len(log)) == fmt.chunk_index(infos)
