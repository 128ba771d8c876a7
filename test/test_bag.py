"""Bag I/O: CDR batch codecs against the typestore, write/read round trips
(MCAP and sqlite3), recorded scene and seed, QoS metadata, chunked streaming."""
from __future__ import annotations

import dataclasses
import itertools
from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.rosbag2.metadata import parse_qos

from shear_cell.errors import BagError
from shear_cell.recording import SCENE_KEY, SEED_KEY, BagReader, BagWriter, concat_chunks
from shear_cell.recording import messages as M  # noqa: N812 (M, T: the message module and the contract)
from shear_cell.recording import topics as T  # noqa: N812
from shear_cell.scenes import load_scene, scene_to_yaml

STORAGES = ("mcap", "sqlite3")


# --- codecs -----------------------------------------------------------------

@pytest.mark.parametrize(("names", "sizes", "frame"), [
    (("motor", "spring", "plate"), (3, 3, 3), ""),
    (("tau_d", "tau_s"), (0, 0, 2), ""),
    (("motor", "plate"), (2, 0, 0), ""),
    (("a",), (1, 1, 0), "odd_frame"),
    (("abcd", "e", "fghijk"), (3, 0, 3), "xy"),
    ((), (0, 0, 0), ""),
])
def test_joint_state_batch_matches_typestore(names: tuple[str, ...], sizes: tuple[int, int, int],
                                             frame: str) -> None:
    rng = np.random.default_rng(0)
    n = 7
    t_ns = np.sort(rng.integers(0, 10**12, n))
    vals = [rng.standard_normal((n, k)) if k else None for k in sizes]
    batch = M.joint_state_cdr(t_ns, names, *vals, frame_id=frame)
    for i in range(n):
        row = [None if v is None else v[i] for v in vals]
        assert batch[i] == M.serialize(M.joint_state(int(t_ns[i]), names, *row, frame_id=frame), M.JOINT_STATE)
    chunk = _decode(M.JOINT_STATE, batch, t_ns)
    assert chunk["names"] == names
    assert np.array_equal(chunk["t_ns"], t_ns)
    for key, v, k in zip(("position", "velocity", "effort"), vals, sizes, strict=True):
        assert chunk[key].shape == (n, k)
        if v is not None:
            assert np.array_equal(chunk[key], v)


def _decode(msgtype: str, raws: list[bytes], log_ns: np.ndarray) -> dict:
    from shear_cell.recording.reader import decode

    return decode(msgtype, raws, log_ns, "/test")


def test_stamped_vectors_and_clock_match_typestore() -> None:
    rng = np.random.default_rng(1)
    t_ns = np.array([0, 999_999_999, 1_000_000_000, 123_456_789_012])
    x, y, z = rng.standard_normal((3, 4))
    tw = M.twist_stamped_cdr(t_ns, "motor", angular_x=x, angular_y=y, angular_z=z)
    wr = M.wrench_stamped_cdr(t_ns, "plate", torque_z=z, force_x=x)
    ck = M.clock_cdr(t_ns)
    for i in range(4):
        stamp = int(t_ns[i])
        assert tw[i] == M.serialize(M.twist_stamped(stamp, "motor", angular_x=x[i], angular_y=y[i],
                                                    angular_z=z[i]), M.TWIST_STAMPED)
        assert wr[i] == M.serialize(M.wrench_stamped(stamp, "plate", torque_z=z[i], force_x=x[i]),
                                    M.WRENCH_STAMPED)
        assert ck[i] == M.serialize(M.clock_msg(stamp), M.CLOCK)
    c = _decode(M.TWIST_STAMPED, tw, t_ns)
    assert np.array_equal(c["angular_x"], x) and np.array_equal(c["angular_z"], z)
    c = _decode(M.WRENCH_STAMPED, wr, t_ns)
    assert np.array_equal(c["torque_z"], z) and np.array_equal(c["force_x"], x)
    assert np.array_equal(_decode(M.CLOCK, ck, t_ns)["t_ns"], t_ns)


def test_decoder_falls_back_for_other_layouts() -> None:
    """Mixed frame ids and big-endian CDR (as another recorder may write) decode correctly."""
    ts = M.typestore()
    msgs = [M.joint_state(10 * i, ("motor", "plate"), [i, -i], frame_id="" if i % 3 else "f")
            for i in range(9)]
    raws = [bytes(ts.serialize_cdr(m, M.JOINT_STATE, little_endian=bool(i % 2))) for i, m in enumerate(msgs)]
    chunk = _decode(M.JOINT_STATE, raws, np.arange(9))
    assert np.array_equal(chunk["position"], np.array([[i, -i] for i in range(9)], dtype=float))
    assert np.array_equal(chunk["t_ns"], 10 * np.arange(9))
    bad = [*raws, M.serialize(M.joint_state(5, ("other",), [1.0]), M.JOINT_STATE)]
    with pytest.raises(BagError, match="names"):
        _decode(M.JOINT_STATE, bad, np.arange(10))


# --- topics and QoS -----------------------------------------------------------

def test_qos_yaml_is_what_rosbag2_stores() -> None:
    for name, spec in T.qos_profiles().items():
        (parsed,) = parse_qos(T.offered_qos_yaml(name))
        assert parsed == T.rosbags_qos(name)
        assert parsed.depth == spec.depth
        assert parsed.durability.name.lower() == spec.durability
    assert T.topic(T.SCENE).qos == "latched"
    assert T.qos("latched").durability == "transient_local"


# --- write / read --------------------------------------------------------------

def _synthetic(n: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
    t = np.arange(n) * 1e-3
    return {"t": t, "pos": rng.standard_normal((n, 3)), "vel": rng.standard_normal((n, 3)),
            "eff": rng.standard_normal((n, 3)), "enc": rng.standard_normal((n, 2)),
            "fr": rng.standard_normal((n, 2))}


def _write_synthetic(path: Path, storage: str, data: dict[str, np.ndarray], scene_text: str,
                     metadata: bool = True) -> None:
    t_ns = np.rint(data["t"] * 1e9).astype(np.int64)
    meta = {SCENE_KEY: scene_text, SEED_KEY: "42"} if metadata else {}
    with BagWriter(path, storage, metadata=meta) as bag:
        for topic in (T.CLOCK, T.SCENE, T.GT_JOINTS, T.GT_FRICTION, T.ENCODER, T.MOTOR_COMMAND):
            bag.add_contract_topic(topic)
        bag.write(T.SCENE, 0, M.string_msg(scene_text))
        half = len(t_ns) // 2
        for sl in (slice(0, half), slice(half, None)):  # two writer chunks
            s = t_ns[sl]
            bag.write_many(T.CLOCK, s, M.clock_cdr(s))
            bag.write_many(T.GT_JOINTS, s, M.joint_state_cdr(s, ("motor", "spring", "plate"),
                                                             data["pos"][sl], data["vel"][sl], data["eff"][sl]))
            bag.write_many(T.GT_FRICTION, s, M.joint_state_cdr(s, ("tau_d", "tau_s"), None, None, data["fr"][sl]))
            bag.write_many(T.ENCODER, s, M.joint_state_cdr(s, ("motor", "plate"), data["enc"][sl]))
        bag.write(T.MOTOR_COMMAND, 0, M.twist_stamped(0, "motor", angular_z=0.005))
        bag.write(T.MOTOR_COMMAND, 5_000_000, M.twist_stamped(5_000_000, "motor", angular_z=0.01))


@pytest.mark.parametrize("storage", STORAGES)
def test_write_read_round_trip(tmp_path: Path, storage: str) -> None:
    rng = np.random.default_rng(3)
    data = _synthetic(2500, rng)
    scene = load_scene("paper")
    text = scene_to_yaml(scene, 42)
    path = tmp_path / "bag"
    _write_synthetic(path, storage, data, text)
    assert (path / "metadata.yaml").is_file()
    with BagReader(path) as bag:
        assert bag.topics[T.GT_JOINTS] == "sensor_msgs/msg/JointState"
        assert bag.topics == {name: T.topic(name).type for name in bag.topics}
        assert bag.scene == scene and bag.seed == 42
        assert bag.metadata["custom_data"][SCENE_KEY] == text
        assert bag.metadata["storage"] == storage
        assert bag.message_count(T.GT_JOINTS) == 2500
        gt = bag.read_all(T.GT_JOINTS)
        assert gt["names"] == ("motor", "spring", "plate")
        assert np.array_equal(gt["position"], data["pos"])
        assert np.array_equal(gt["velocity"], data["vel"])
        assert np.array_equal(gt["effort"], data["eff"])
        assert np.max(np.abs(gt["t"] - data["t"])) <= 0.5e-9  # ns stamps
        fr = bag.read_all(T.GT_FRICTION)
        assert np.array_equal(fr["effort"], data["fr"]) and fr["position"].shape == (2500, 0)
        enc = bag.read_all(T.ENCODER)
        assert np.array_equal(enc["position"], data["enc"])
        assert np.array_equal(bag.read_all(T.CLOCK)["t_ns"], gt["t_ns"])
        cmd = bag.read_all(T.MOTOR_COMMAND)
        assert cmd["angular_z"].tolist() == [0.005, 0.01] and cmd["t"].tolist() == [0.0, 0.005]
        assert bag.read_all(T.SCENE)["data"] == [text]
        # QoS of the contract stored with each connection
        reader = bag._reader
        for conn in reader.connections:
            assert conn.ext.offered_qos_profiles == [T.rosbags_qos(T.topic(conn.topic).qos)]


@pytest.mark.parametrize("storage", STORAGES)
def test_storages_give_identical_arrays(tmp_path: Path, storage: str) -> None:
    data = _synthetic(1000, np.random.default_rng(9))
    text = scene_to_yaml(load_scene("paper"), 42)
    _write_synthetic(tmp_path / "a", "mcap", data, text)
    _write_synthetic(tmp_path / "b", storage, data, text)
    with BagReader(tmp_path / "a") as a, BagReader(tmp_path / "b") as b:
        for topic in a.topics:
            ca, cb = a.read_all(topic), b.read_all(topic)
            assert ca.keys() == cb.keys()
            for key in ca:
                if isinstance(ca[key], np.ndarray):
                    assert np.array_equal(ca[key], cb[key]), (topic, key)
                else:
                    assert ca[key] == cb[key]


def test_scene_from_topic_when_no_metadata(tmp_path: Path) -> None:
    scene = dataclasses.replace(load_scene("sliding"), description="from the topic")
    _write_synthetic(tmp_path / "bag", "mcap", _synthetic(10, np.random.default_rng(0)),
                     scene_to_yaml(scene, 7), metadata=False)
    with BagReader(tmp_path / "bag") as bag:
        assert bag.metadata["custom_data"] == {}
        assert bag.scene == scene and bag.seed == 7


@pytest.mark.parametrize("storage", STORAGES)
def test_reads_bags_written_message_by_message(tmp_path: Path, storage: str) -> None:
    """A bag as `ros2 bag record` writes it: plain rosbags Writer, typestore CDR, no custom data."""
    ts = M.typestore()
    path = tmp_path / "rec"
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    with Writer(path, version=9, storage_plugin=plugin) as w:
        conn = w.add_connection(T.ENCODER, M.JOINT_STATE, typestore=ts)
        wconn = w.add_connection("/torque/estimate", M.WRENCH_STAMPED, typestore=ts)
        for i in range(50):
            stamp = 10**9 + 1000 * i
            w.write(conn, stamp + 7, ts.serialize_cdr(M.joint_state(stamp, ("motor", "plate"), [i, 2 * i]),
                                                      M.JOINT_STATE))
            w.write(wconn, stamp + 9, ts.serialize_cdr(M.wrench_stamped(stamp, "plate", torque_z=0.1 * i),
                                                       M.WRENCH_STAMPED))
    with BagReader(path) as bag:
        assert bag.scene is None and bag.seed is None
        enc = bag.read_all(T.ENCODER)
        assert np.array_equal(enc["position"][:, 1], 2.0 * np.arange(50))
        assert np.array_equal(enc["t_ns"], 10**9 + 1000 * np.arange(50))  # header stamps, not log time
        assert np.array_equal(enc["log_t_ns"], 10**9 + 1000 * np.arange(50) + 7)
        tq = bag.read_all("/torque/estimate")
        assert np.allclose(tq["torque_z"], 0.1 * np.arange(50), rtol=0, atol=0)


def test_namespaced_bag_of_ros2_bag_record(tmp_path: Path) -> None:
    """A cell under /cell2 recorded by a plain rosbag2 writer: namespace and scene found from the topics."""
    ts = M.typestore()
    path = tmp_path / "rec"
    scene = load_scene("paper")
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        sconn = w.add_connection("/cell2/shear_cell/scene", M.STRING, typestore=ts)
        w.write(sconn, 1, ts.serialize_cdr(M.string_msg(scene_to_yaml(scene, 11)), M.STRING))
        conn = w.add_connection("/cell2/encoder/joint_states", M.JOINT_STATE, typestore=ts)
        w.write(conn, 2, ts.serialize_cdr(M.joint_state(2, ("motor", "plate"), [1.0, 0.5]), M.JOINT_STATE))
    with BagReader(path) as bag:
        assert bag.namespace == "/cell2"
        assert bag.resolve("encoder/joint_states") == "/cell2/encoder/joint_states"
        assert bag.resolve("/clock") == "/clock"
        assert bag.scene == scene and bag.seed == 11


def test_bag_of_two_cells_needs_the_namespace(tmp_path: Path) -> None:
    ts = M.typestore()
    path = tmp_path / "two"
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        for ns in ("/cell1", "/cell2"):
            conn = w.add_connection(f"{ns}/encoder/joint_states", M.JOINT_STATE, typestore=ts)
            w.write(conn, 2, ts.serialize_cdr(M.joint_state(2, ("motor", "plate"), [1.0, 0.5]), M.JOINT_STATE))
    with BagReader(path) as bag, pytest.raises(BagError, match="one cell per bag"):
        _ = bag.namespace


@pytest.mark.parametrize("chunk_size", [1, 7, 1000, 10**6])
def test_iter_chunks_bounded_and_complete(tmp_path: Path, chunk_size: int) -> None:
    data = _synthetic(1001, np.random.default_rng(5))
    _write_synthetic(tmp_path / "bag", "mcap", data, scene_to_yaml(load_scene("paper"), 1))
    with BagReader(tmp_path / "bag") as bag:
        chunks = list(bag.iter_chunks(T.ENCODER, chunk_size=chunk_size))
    assert all(len(c["t"]) <= chunk_size for c in chunks)
    assert all(len(c["t"]) == chunk_size for c in chunks[:-1])
    assert np.array_equal(concat_chunks(chunks)["position"], data["enc"])


@pytest.mark.parametrize("storage", STORAGES)
def test_writer_streams_to_disk(tmp_path: Path, storage: str) -> None:
    """Memory flat in run length: written data reaches the file during the run,
    not only at close (what is held in memory stays bounded)."""
    path = tmp_path / "bag"
    n, reps = 5000, 6
    t0 = 0
    # synchronous and uncompressed, so that the bytes on disk are the bytes written, whatever the load
    with BagWriter(path, storage, compression="none", threaded=False) as bag:
        bag.add_contract_topic(T.GT_JOINTS)
        written = 0
        for _ in range(reps):
            s = t0 + np.arange(n) * 1_000_000
            t0 = int(s[-1]) + 1_000_000
            cdrs = M.joint_state_cdr(s, ("motor", "spring", "plate"), np.ones((n, 3)), np.ones((n, 3)),
                                     np.ones((n, 3)))
            bag.write_many(T.GT_JOINTS, s, cdrs)
            written += sum(len(c) for c in cdrs)
        on_disk = sum(p.stat().st_size for p in path.iterdir())
        pending = 2**20 if storage == "mcap" else 4 * 2**20  # MCAP: one open chunk; sqlite3: a transaction
        assert on_disk > written - pending - 1024
    with BagReader(path) as r:
        assert r.message_count(T.GT_JOINTS) == n * reps


def test_writer_refuses_to_overwrite(tmp_path: Path) -> None:
    path = tmp_path / "bag"
    path.mkdir()
    with pytest.raises(BagError, match="refusing to overwrite"):
        BagWriter(path)
    assert list(path.iterdir()) == []
    with pytest.raises(BagError, match="not added"), BagWriter(tmp_path / "x") as bag:
        bag.write_raw(T.CLOCK, 0, b"")


@pytest.mark.parametrize("storage", STORAGES)
@pytest.mark.parametrize("error", [RuntimeError, KeyboardInterrupt])
def test_an_error_in_the_block_keeps_a_finished_bag(tmp_path: Path, storage: str, error: type) -> None:
    """Nothing recorded is lost: whatever ends the with-block, the bag is finished, never deleted."""
    path = tmp_path / "bag"

    def record() -> None:
        with BagWriter(path, storage) as bag:
            bag.add_contract_topic(T.CLOCK)
            bag.write_many(T.CLOCK, [0, 1], M.clock_cdr([0, 1]))
            raise error

    with pytest.raises(error):
        record()
    with Reader(path) as r:
        assert r.message_count == 2
    with BagReader(path) as b:
        assert b.read_all(T.CLOCK)["t_ns"].tolist() == [0, 1]


def test_reader_errors(tmp_path: Path) -> None:
    with pytest.raises(BagError, match="does not exist"):
        BagReader(tmp_path / "nope")
    (tmp_path / "empty").mkdir()
    with pytest.raises(BagError, match=r"cannot read bag: it has no \.mcap or \.db3"):
        BagReader(tmp_path / "empty").open()
    _write_synthetic(tmp_path / "bag", "mcap", _synthetic(3, np.random.default_rng(0)), "x: 1")
    with BagReader(tmp_path / "bag") as bag:
        with pytest.raises(BagError, match="no topic"):
            next(bag.iter_chunks("/missing"))
        with pytest.raises(BagError, match="recorded scene is invalid"):
            _ = bag.scene


def _rosbags_messages(path: Path) -> list[tuple[str, int, bytes]]:
    with Reader(path) as r:
        return [(c.topic, t, bytes(raw)) for c, t, raw in r.messages()]


@pytest.mark.parametrize("storage", STORAGES)
def test_batch_and_block_writes_equal_the_rosbags_writer(tmp_path: Path, storage: str) -> None:
    """What write_batch and write_blocks store is what the rosbags Writer stores message by message,
    as every reader sees it: same messages, same log times, same order (ties in topic order); with
    the per-topic chunks write_batch makes by default, the same for each topic and, across topics,
    the same order but for messages of equal log time."""
    rng = np.random.default_rng(2)
    n = 12_000  # several MCAP chunks of 1 MiB
    names = [T.CLOCK, T.GT_JOINTS, T.ENCODER]
    s = np.arange(n) * 1_000_000
    arrays = [M.clock_array(s), M.joint_state_array(s, ("motor", "spring", "plate"), *rng.standard_normal((3, n, 3))),
              M.joint_state_array(s + 500_000, ("motor", "plate"), rng.standard_normal((n, 2)))]
    cdrs = [[bytes(row) for row in a] for a in arrays]
    stamps = np.concatenate([s, s, s + 500_000])
    index = np.repeat(np.arange(3), n)
    flat = [c for cs in cdrs for c in cs]
    perm = np.lexsort((index, stamps))
    ts = M.typestore()
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    with Writer(tmp_path / "ref", version=9, storage_plugin=plugin) as w:
        conns = [w.add_connection(t, T.topic(t).type, typestore=ts,
                                  offered_qos_profiles=[T.rosbags_qos(T.topic(t).qos)]) for t in names]
        for i in perm.tolist():
            w.write(conns[index[i]], int(stamps[i]), flat[i])
    for name, chunking in (("batch", "time"), ("batch_topics", "auto")):
        with BagWriter(tmp_path / name, storage, chunking=chunking) as bag:
            for topic in names:
                bag.add_contract_topic(topic)
            for part in np.array_split(perm, 3):
                bag.write_batch(names, index[part], stamps[part], [flat[i] for i in part])
            assert bag.counts == {T.CLOCK: n, T.GT_JOINTS: n, T.ENCODER: n}
    with BagWriter(tmp_path / "blocks", storage) as bag:
        for topic in names:
            bag.add_contract_topic(topic)
        times = [s, s, s + 500_000]
        for part in np.array_split(np.arange(n), 4):  # simulated chunks: one block per topic each
            bag.write_blocks([(name, times[k][part], arrays[k][part] if k else cdrs[k][part[0]:part[-1] + 1])
                              for k, name in enumerate(names)])
    ref = _rosbags_messages(tmp_path / "ref")
    assert len(ref) == 3 * n
    assert _rosbags_messages(tmp_path / "batch") == ref
    assert _rosbags_messages(tmp_path / "blocks") == ref
    per_topic = _rosbags_messages(tmp_path / "batch_topics")
    for topic in names:
        assert [m for m in per_topic if m[0] == topic] == [m for m in ref if m[0] == topic]
    assert [m[1] for m in per_topic] == [m[1] for m in ref] and sorted(per_topic) == sorted(ref)
    if storage == "mcap":
        with Reader(tmp_path / "batch_topics") as r:
            chunks = r.storage.storages[0].chunks  # the busy topics have chunks of their own
            assert len(chunks) > 3 and all(len(c.channel_count) == 1 for c in chunks)
    with Reader(tmp_path / "ref") as a, Reader(tmp_path / "blocks") as b:
        assert [(c.topic, c.msgtype, c.msgcount, c.ext, c.digest) for c in a.connections] == \
            [(c.topic, c.msgtype, c.msgcount, c.ext, c.digest) for c in b.connections]
        assert (a.start_time, a.end_time, a.message_count) == (b.start_time, b.end_time, b.message_count)
        if storage == "mcap":
            chunks = b.storage.storages[0].chunks
            assert len(chunks) > 3 and all(c.uncompressed_size <= 2**20 + 200 for c in chunks)
            assert {c.compression for c in chunks} == {"zstd"}
            # time-sliced: chunks do not overlap in time (the index fast path applies)
            assert all(x.message_end_time <= y.message_start_time for x, y in itertools.pairwise(chunks))
    with BagReader(tmp_path / "blocks") as bag:
        enc = bag.read_all(T.ENCODER)
        assert np.array_equal(enc["t_ns"], s + 500_000) and np.array_equal(enc["log_t_ns"], s + 500_000)


def test_msg_docs_readme_documents_every_topic() -> None:
    text = (Path(__file__).resolve().parents[1] / "msg_docs" / "README.md").read_text()
    for name, spec in T.topics().items():
        head = f"### `{name}`"
        assert head in text, f"add a section {head} to msg_docs/README.md"
        section = text.split(head, 1)[1].split("\n### ", 1)[0]
        assert f"`{spec.type}`" in section and f"`{spec.qos}`" in section
        for field in spec.fields:
            assert f"`{field}`" in section, (name, field)


def test_header_topic_time_is_its_stamp() -> None:
    ts = M.typestore()
    hdr = ts.types["std_msgs/msg/Header"]
    raws = [M.serialize(hdr(stamp=M._stamp(5 + i), frame_id="motor"), "std_msgs/msg/Header") for i in range(3)]
    chunk = _decode("std_msgs/msg/Header", raws, np.array([100, 200, 300]))
    assert chunk["t_ns"].tolist() == [5, 6, 7] and chunk["messages"][0].frame_id == "motor"


def test_decodes_what_rclpy_serializes() -> None:
    """CDR from the real rmw (padding bytes not zeroed, trailing padding) decodes on the fast path."""
    serialization = pytest.importorskip("rclpy.serialization")
    sensor_msgs = pytest.importorskip("sensor_msgs.msg")
    geometry_msgs = pytest.importorskip("geometry_msgs.msg")
    rosgraph_msgs = pytest.importorskip("rosgraph_msgs.msg")
    raws_js, raws_w, raws_c = [], [], []
    for i in range(20):
        js = sensor_msgs.JointState()
        js.header.stamp.sec, js.header.stamp.nanosec = i, 1000 * i
        js.name = ["motor", "plate"]
        js.position = [0.5 * i, -0.25 * i]
        raws_js.append(serialization.serialize_message(js))
        w = geometry_msgs.WrenchStamped()
        w.header.stamp.sec, w.header.frame_id = i, "plate"
        w.wrench.torque.z, w.wrench.force.x = 0.1 * i, 0.2 * i
        raws_w.append(serialization.serialize_message(w))
        c = rosgraph_msgs.Clock()
        c.clock.sec, c.clock.nanosec = i, 7
        raws_c.append(serialization.serialize_message(c))
    layout = M.joint_state_layout(("motor", "plate"), 2, 0, 0)
    _, ok = layout.decode(raws_js)
    assert ok.all()  # the fast path applies
    chunk = _decode(M.JOINT_STATE, raws_js, np.zeros(20))
    assert np.array_equal(chunk["position"], np.column_stack((0.5 * np.arange(20), -0.25 * np.arange(20))))
    assert np.array_equal(chunk["t_ns"], np.arange(20) * (10**9 + 1000))
    assert M.stamped_vector_layout(M.WRENCH_STAMPED, "plate").decode(raws_w)[1].all()
    chunk = _decode(M.WRENCH_STAMPED, raws_w, np.zeros(20))
    assert np.array_equal(chunk["torque_z"], 0.1 * np.arange(20))
    assert np.array_equal(chunk["force_x"], 0.2 * np.arange(20))
    assert np.array_equal(_decode(M.CLOCK, raws_c, np.zeros(20))["t_ns"], np.arange(20) * 10**9 + 7)


def _read_both(path: Path, topic: str, chunk_size: int = 333) -> tuple[list[dict], list[dict]]:
    with BagReader(path) as bag:
        fast = list(bag.iter_chunks(topic, chunk_size, fast=True))
        slow = list(bag.iter_chunks(topic, chunk_size, fast=False))
    return fast, slow


def _same_value(x: object, y: object) -> bool:
    if isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
        return isinstance(x, np.ndarray) and isinstance(y, np.ndarray) and x.dtype == y.dtype \
            and np.array_equal(x, y)
    if isinstance(x, (list, tuple)) and isinstance(y, (list, tuple)):
        return type(x) is type(y) and len(x) == len(y) and all(_same_value(u, v) for u, v in zip(x, y, strict=True))
    return bool(x == y)


def _equal_chunks(a: list[dict], b: list[dict]) -> bool:
    """Same chunks: same keys, and values equal in type, dtype, shape and content."""
    return len(a) == len(b) and all(x.keys() == y.keys() and all(_same_value(x[k], y[k]) for k in x)
                                    for x, y in zip(a, b, strict=True))


@pytest.mark.parametrize("compression", ["none", "storage", "file"])
def test_mcap_index_path_equals_rosbags_reader(tmp_path: Path, compression: str) -> None:
    from rosbags.rosbag2 import CompressionFormat, CompressionMode

    from shear_cell.recording import mcap_index

    ts = M.typestore()
    path = tmp_path / "bag"
    rng = np.random.default_rng(4)
    w = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
    if compression != "none":
        w.set_compression(CompressionMode[compression.upper()], CompressionFormat.ZSTD)
    with w:
        enc = w.add_connection(T.ENCODER, M.JOINT_STATE, typestore=ts)
        clk = w.add_connection(T.CLOCK, M.CLOCK, typestore=ts)
        s = np.arange(20_000) * 1_000_000
        jitter = rng.integers(-400_000, 400_000, s.size)  # log times out of order within chunks
        clock_at = rng.random(s.size) < 0.5
        for i, (stamp, data) in enumerate(zip(s.tolist(), M.joint_state_cdr(s, ("motor", "plate"),
                                                                            rng.standard_normal((s.size, 2))),
                                              strict=True)):
            w.write(enc, stamp + int(jitter[i]), data)
            if clock_at[i]:  # irregularly interleaved: the encoder's records are not evenly spaced
                w.write(clk, stamp, M.clock_cdr([stamp])[0])
    with Reader(path) as r:
        applies = mcap_index.topic_messages(r, T.ENCODER) is not None
        if compression != "file":
            chunks = r.storage.storages[0].chunks
            assert len(chunks) > 1 and {c.compression for c in chunks} == {"zstd" if compression == "storage" else ""}
    assert applies == (compression != "file")
    fast, slow = _read_both(path, T.ENCODER)
    assert _equal_chunks(fast, slow) and sum(len(c["t"]) for c in fast) == 20_000
    fast, slow = _read_both(path, T.CLOCK)
    assert _equal_chunks(fast, slow) and sum(len(c["t"]) for c in fast) == int(clock_at.sum())


def test_mcap_index_path_on_offline_bag_and_bare_file(tmp_path: Path) -> None:
    data = _synthetic(3000, np.random.default_rng(8))
    _write_synthetic(tmp_path / "bag", "mcap", data, scene_to_yaml(load_scene("paper"), 1))
    for target in (tmp_path / "bag", tmp_path / "bag" / "bag.mcap"):
        for topic in (T.ENCODER, T.GT_JOINTS, T.MOTOR_COMMAND, T.SCENE):
            fast, slow = _read_both(target, topic)
            assert _equal_chunks(fast, slow), (target, topic)


def test_mcap_index_merges_overlapping_chunks(tmp_path: Path) -> None:
    """Chunks whose time ranges overlap (time running backwards) are merged in the rosbags order."""
    from shear_cell.recording import mcap_index

    ts = M.typestore()
    path = tmp_path / "bag"
    n = 9000  # > 1 MiB: several chunks
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        a = w.add_connection(T.GT_JOINTS, M.JOINT_STATE, typestore=ts)
        s = np.arange(n) * 1000
        cdrs = M.joint_state_cdr(s, ("motor", "spring", "plate"), *np.ones((3, n, 3)))
        for stamp, data in zip(s[::-1].tolist(), cdrs, strict=True):  # time runs backwards
            w.write(a, stamp, data)
    with Reader(path) as r:
        assert len(r.storage.storages[0].chunks) > 1
        assert mcap_index.topic_batches(r, T.GT_JOINTS) is not None  # the fast path applies
    fast, slow = _read_both(path, T.GT_JOINTS)
    assert _equal_chunks(fast, slow) and sum(len(c["t"]) for c in fast) == n


def _recorder_like_bag(path: Path, rng: np.random.Generator, chunking: str, n_batches: int = 50) -> dict[str, int]:
    """Batches in arrival order as the recorder node writes them: each topic lags by its own delay,
    a command stamped 0 in every batch (every chunk then starts at 0), equal stamps across batches,
    a sparse topic, and a topic whose messages are out of order within a batch."""
    counts = {T.ENCODER: 0, T.GT_JOINTS: 0, T.MOTOR_COMMAND: 0, "/torque/estimate": 0, "/statistics/slip_event": 0,
              "/statistics/torque_pdf": 0}
    with BagWriter(path, chunk_size=8192, flush_period=60.0, chunking=chunking) as bag:
        for topic in counts:
            bag.add_contract_topic(topic)
        for k in range(n_batches):
            names, stamps, cdrs = [], [], []
            base = k * 40_000_000
            for topic, lag in ((T.GT_JOINTS, 0), (T.ENCODER, 3_000_000), ("/torque/estimate", 9_000_000)):
                m = int(rng.integers(20, 60))
                t = np.maximum(base - lag + np.sort(rng.integers(0, 40_000_000, m)) // 1_000_000 * 1_000_000, 0)
                if topic == "/torque/estimate":
                    t = rng.permutation(t)  # out of order within the batch
                    cdrs += M.wrench_stamped_cdr(t, "plate", torque_z=rng.standard_normal(m))
                else:
                    names_ = ("motor", "plate") if topic == T.ENCODER else ("motor", "spring", "plate")
                    cdrs += M.joint_state_cdr(t, names_, rng.standard_normal((m, len(names_))))
                names += [topic] * m
                stamps += t.tolist()
            names.append(T.MOTOR_COMMAND)
            stamps.append(0)
            cdrs.append(M.twist_stamped_cdr([0], "motor", angular_z=[0.005 * k])[0])
            if k % 3 == 1:  # messages of several sizes, some stamped 0 (their chunks overlap)
                names.append("/statistics/torque_pdf")
                stamps.append(base * int(rng.random() < 0.7))
                cdrs.append(M.serialize(M.float64_multi_array(rng.random(int(rng.integers(1, 30)))),
                                        M.FLOAT64_MULTI_ARRAY))
            if k % 17 == 3:
                names.append("/statistics/slip_event")
                stamps.append(base)
                cdrs.append(M.serialize(M.float64_multi_array([k, 1.0, 2.0]), M.FLOAT64_MULTI_ARRAY))
            order = list(counts)
            bag.write_batch(order, np.array([order.index(x) for x in names]), np.array(stamps), cdrs)
            for x in names:
                counts[x] += 1
    return counts


@pytest.mark.parametrize("chunking", ["time", "topic"])
def test_mcap_index_on_a_recorder_like_bag(tmp_path: Path, chunking: str) -> None:
    """Interleaved, overlapping chunks (shared by all topics, or per topic): every topic reads as the
    rosbags reader gives it, and the merge holds only the overlap (a high-rate topic comes out a few
    chunks at a time, not the whole bag at once)."""
    from shear_cell.recording import mcap_index

    path = tmp_path / "rec"
    counts = _recorder_like_bag(path, np.random.default_rng(12), chunking)
    with Reader(path) as r:
        chunks = r.storage.storages[0].chunks
        if chunking == "time":  # every chunk holds a command stamped 0: they all overlap
            assert len(chunks) > 50 and sum(c.message_start_time == 0 for c in chunks) >= 50
        else:
            assert len(chunks) > 20 and sum(len(c.channel_count) == 1 for c in chunks) > 20
        largest = max(c.channel_count.get(cid, 0) for c in chunks for cid in c.channel_count)
        for topic in counts:
            batches = mcap_index.topic_batches(r, topic)
            assert batches is not None
            sizes = [len(b) for b in batches]
            assert sum(sizes) == counts[topic]
            if topic in (T.ENCODER, T.GT_JOINTS):
                assert max(sizes) <= 3 * largest, (topic, max(sizes), largest)
    with BagReader(path) as bag:
        for topic in counts:
            for chunk_size in (7, 10**6):
                fast = list(bag.iter_chunks(topic, chunk_size, fast=True))
                assert _equal_chunks(fast, list(bag.iter_chunks(topic, chunk_size, fast=False))), (topic, chunk_size)
                assert sum(len(c["t"]) for c in fast) == counts[topic]


def test_topic_chunking_gives_busy_topics_chunks_of_their_own(tmp_path: Path) -> None:
    """write_batch with per-topic chunks: each chunk closed by time puts a busy topic in a chunk of its own
    and the quiet topics together; every topic reads back as written, by us and by rosbags."""
    path = tmp_path / "bag"
    names = [T.ENCODER, T.CLOCK, T.MOTOR_COMMAND]
    n_batches, per_batch = 30, 100
    with BagWriter(path, chunk_size=2**16, flush_period=0.0) as bag:  # every write closes its chunks
        for topic in names:
            bag.add_contract_topic(topic)
        for k in range(n_batches):
            s = (k * per_batch + np.arange(per_batch)) * 1_000_000
            cdrs = [*M.joint_state_cdr(s, ("motor", "plate"), np.column_stack((s, -s)) * 1e-9),
                    *M.clock_cdr(s[:1]), *M.twist_stamped_cdr([0], "motor", angular_z=[0.005])]
            bag.write_batch(names, np.array([0] * per_batch + [1, 2]), np.concatenate((s, s[:1], [0])), cdrs)
    with Reader(path) as r:
        chunks = r.storage.storages[0].chunks
        cid = {ch.topic: c for c, ch in r.storage.storages[0].channels.items()}
        encoder_chunks = [c for c in chunks if cid[T.ENCODER] in c.channel_count]
        assert len(encoder_chunks) == n_batches and all(len(c.channel_count) == 1 for c in encoder_chunks)
        quiet = [c for c in chunks if c not in encoder_chunks]
        assert len(quiet) == n_batches and all(set(c.channel_count) == {cid[T.CLOCK], cid[T.MOTOR_COMMAND]}
                                               for c in quiet)
    with BagReader(path) as bag:
        enc = bag.read_all(T.ENCODER)
        assert np.array_equal(enc["t_ns"], np.arange(n_batches * per_batch) * 1_000_000)
        assert np.array_equal(enc["position"][:, 0], enc["t_ns"] * 1e-9)
        assert bag.read_all(T.MOTOR_COMMAND)["t_ns"].tolist() == [0] * n_batches
    for topic in names:
        fast, slow = _read_both(path, topic, 500)
        assert _equal_chunks(fast, slow), topic


def test_a_damaged_chunk_is_a_clear_error(tmp_path: Path) -> None:
    """A byte flipped inside a compressed chunk of a finished bag: BagError naming the bag, topic and chunk."""
    data = _synthetic(3000, np.random.default_rng(3))
    _write_synthetic(tmp_path / "bag", "mcap", data, scene_to_yaml(load_scene("paper"), 1))
    file = tmp_path / "bag" / "bag.mcap"
    with Reader(file) as r:
        cid = next(c for c, ch in r.storage.channels.items() if ch.topic == T.ENCODER)
        chunk = next(c for c in r.storage.chunks if cid in c.channel_count)
    raw = bytearray(file.read_bytes())
    raw[chunk.chunk_start_offset + 9 + 40 + len(chunk.compression) + chunk.compressed_size // 2] ^= 0xFF
    file.write_bytes(bytes(raw))
    with BagReader(tmp_path / "bag") as bag, pytest.raises(BagError, match=r"bag: /encoder/joint_states: .*chunk"):
        list(bag.iter_chunks(T.ENCODER))


def test_mcap_index_ties_across_chunks(tmp_path: Path) -> None:
    """Equal log times in several chunks, and log times out of order inside chunks: the rosbags order
    (log time, then chunk, then position in the chunk) message for message."""
    ts = M.typestore()
    path = tmp_path / "ties"
    rng = np.random.default_rng(6)
    n = 30_000
    stamps = np.sort(rng.integers(0, 300, n)) * 1000  # ~100 messages per stamp: ties across chunk ends
    stamps = stamps + rng.integers(-2, 3, n) * 1000 * (rng.random(n) < 0.2)  # some out of order
    stamps = np.maximum(stamps, 0)
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conn = w.add_connection(T.ENCODER, M.JOINT_STATE, typestore=ts)
        values = np.column_stack((np.arange(n), -np.arange(n))).astype(float)  # the write position
        for stamp, data in zip(stamps.tolist(), M.joint_state_cdr(stamps, ("motor", "plate"), values),
                               strict=True):
            w.write(conn, stamp, data)
    with Reader(path) as r:
        assert len(r.storage.storages[0].chunks) > 3
    fast, slow = _read_both(path, T.ENCODER, 1000)
    assert _equal_chunks(fast, slow)
    order = concat_chunks(fast)["position"][:, 0]
    assert sorted(order.tolist()) == list(range(n)) and not np.all(np.diff(order) > 0)


def test_signals_are_held_back_while_a_bag_is_finished() -> None:
    """A Ctrl-C during close() cannot cut the footer off: it is noted, then raised once the block is done."""
    import os
    import signal

    from shear_cell.recording.signals import deferred_signals

    seen: list[list[int]] = []

    def finish() -> None:
        with deferred_signals() as caught:
            os.kill(os.getpid(), signal.SIGINT)
            os.kill(os.getpid(), signal.SIGTERM)  # a second signal: noted too, not raised
            seen.append(list(caught))

    with pytest.raises(KeyboardInterrupt):
        finish()
    assert seen == [[signal.SIGINT, signal.SIGTERM]]
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # handlers restored


def test_a_topic_of_another_type_is_a_clear_error(tmp_path: Path) -> None:
    """A documented topic carrying another message type: BagError naming topic and type, not a KeyError."""
    with BagWriter(tmp_path / "bag") as bag:
        bag.add_topic(T.ENCODER, M.WRENCH_STAMPED, "reliable_deep")  # wrong type on the encoder topic
        bag.write_many(T.ENCODER, [0, 1], M.wrench_stamped_cdr([0, 1], "plate", torque_z=[0.1, 0.2]))
    with BagReader(tmp_path / "bag") as bag:
        chunk = bag.read_all(T.ENCODER)
        with pytest.raises(BagError, match=r"/encoder/joint_states carries geometry_msgs/msg/WrenchStamped "
                                           r"messages, which have no field 'position'"):
            _ = chunk["position"]
        assert chunk["torque_z"].tolist() == [0.1, 0.2]
        with pytest.raises(BagError, match="expected sensor_msgs/msg/JointState"):
            next(bag.iter_chunks(T.ENCODER, msgtype=M.JOINT_STATE))


def test_chunk_index_in_arrays_is_the_list_rosbags_parsed(tmp_path: Path) -> None:
    """BagReader holds each MCAP file's chunk index as a ChunkTable: every ChunkInfo rosbags parsed comes back
    equal (fields and both per-channel dicts), its queries agree with the list's, and it takes a fraction of
    the list's memory (rosbags: a named tuple and two dicts per chunk)."""
    import sys

    from shear_cell.recording.chunk_table import ChunkTable

    path = tmp_path / "bag"
    _recorder_like_bag(path, np.random.default_rng(12), "topic")
    with Reader(path) as r:
        storage = r.storage.storages[0]
        parsed = list(storage.chunks)
    assert len(parsed) > 5 and len({len(c.channel_count) for c in parsed}) >= 1
    table = ChunkTable(parsed)
    assert list(table) == parsed and len(table) == len(parsed) and table
    assert table[3] == parsed[3] and table[-1] == parsed[-1] and table[1:4] == parsed[1:4]
    assert table.column("chunk_start_offset").tolist() == [c.chunk_start_offset for c in parsed]
    for cid in table.channels:
        assert table.rows_with([cid]).tolist() == [i for i, c in enumerate(parsed) if c.channel_count.get(cid, 0)]
    assert table.rows_with([9999]).size == 0

    def deep(c: object) -> int:
        return sys.getsizeof(c) + sum(sys.getsizeof(v) + (sum(sys.getsizeof(k) + sys.getsizeof(x)
                                                              for k, x in v.items()) if isinstance(v, dict) else 0)
                                      for v in c)    # type: ignore[attr-defined]

    assert table.nbytes < 0.3 * sum(deep(c) for c in parsed)
    with BagReader(path) as bag:
        assert isinstance(bag._reader.storage.storages[0].chunks, ChunkTable)
    table.clear()
    assert len(table) == 0 and not table and list(table) == []
