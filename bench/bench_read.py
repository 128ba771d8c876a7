"""Reading one topic of a long bag: the reader against its previous version, rosbags and decompression alone.

Issue 11, target 6 (a 1 h, 1 kHz bag analysed in <= 30 s of compute, memory
flat in bag length): the part of it that reads the bag. Each candidate reads
whole topics through ``BagReader.iter_chunks`` (default chunk size) in a
fresh process, side by side in one run, alternately, ``--repeat`` times;
the best CPU time of each is shown (the machine is shared: CPU seconds are
the fairer figure; wall seconds are listed too).

Candidates:

- ``new``: this tree (MCAP: only the chunks holding the topic are
  decompressed, fixed-layout messages decoded as numpy views of each
  chunk, overlapping chunks merged in the rosbags order);
- ``previous``: ``shear_cell`` of commit :data:`BASELINE_REV` (the reader
  before this benchmark: rosbags' index, per-message bytes objects, the
  rosbags reader whenever chunks overlap in time), extracted with
  ``git archive`` (skipped when the commit is not available);
- ``rosbags``: this tree with ``fast=False`` (the rosbags reader, every
  chunk parsed record by record, with our batch decoder);
- ``floor``: read, decompress and CRC-check the chunks holding the topic,
  no parsing or decoding: the speed of decompression.

Bags (built first, not timed): the default recording of ``shear-cell
simulate paper`` (encoder at 1 kHz, ground truth at 100 Hz, zstd; MCAP
chunks cut by time, all topics together) for ``--duration`` s, the same with
per-topic chunks, and a quarter of it (memory flat in bag length); and a
recorder-like bag of the node graph (six topics at 1 kHz and the quiet ones,
written in arrival batches as the recorder node writes them, the motor's
keep-alive command stamped 0 in every batch) for ``--graph-duration`` s, in
chunks shared by all topics (the layout before) and in per-topic chunks (the
default of ``BagWriter.write_batch`` now).
"""
from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import benchlib
import numpy as np

from shear_cell.offline import RECORD_DEFAULT, simulate_encoder, simulate_to_bag
from shear_cell.recording import BagWriter
from shear_cell.recording import messages as M  # noqa: N812 (M: the message module)
from shear_cell.recording import topics as T  # noqa: N812 (T: the topic contract)
from shear_cell.scenes import load_scene

BENCH_PROTOCOL = 1
#: The commit whose reader ``previous`` is (the last one before this benchmark).
BASELINE_REV = "a238c5e"

SLIP_EVENT = "/statistics/slip_event"
TORQUE_PDF = "/statistics/torque_pdf"
TORQUE = "/torque/estimate"
VELOCITY = "/torque/plate_velocity"

#: Run in a fresh process: ``python -c WORKER ROOT MODE BAG TOPIC[,TOPIC...]``; prints JSON, one entry per topic.
WORKER = r"""
import json, sys, time, zlib
root, mode, bag, topics = sys.argv[1], sys.argv[2], sys.argv[3], sys.argv[4].split(",")
sys.path.insert(0, root)
from shear_cell.recording.reader import BagReader

def status_mb(key):  # VmRSS now, VmHWM the peak of this process image (ru_maxrss survives exec)
    with open("/proc/self/status") as f:
        return next(int(line.split()[1]) for line in f if line.startswith(key + ":")) / 1024

def floor(reader, topic):
    from shear_cell.recording.compression import decompress
    n = 0
    for st in reader.storage.storages:
        cids = [c for c, ch in st.channels.items() if ch.topic == topic]
        for chunk in st.chunks:
            k = sum(chunk.channel_count.get(c, 0) for c in cids)
            if not k:
                continue
            st.bio.seek(chunk.chunk_start_offset + 9 + 40 + len(chunk.compression))
            raw = decompress(st.bio.read(chunk.compressed_size), chunk.compression, chunk.uncompressed_size)
            zlib.crc32(raw)
            n += k
    return n

out = []
from shear_cell.recording import messages
messages.typestore()  # loaded once per process whatever the reader: not part of reading a topic
with BagReader(bag) as r:
    r0 = status_mb("VmRSS")
    for topic in topics:
        c0, w0 = time.process_time(), time.perf_counter()
        if mode == "floor":
            n = floor(r._reader, topic)
        else:
            n = 0
            for ch in r.iter_chunks(topic, fast=mode != "rosbags"):
                n += len(ch["t"])
        out.append({"topic": topic, "n": n, "cpu": time.process_time() - c0, "wall": time.perf_counter() - w0})
print(json.dumps({"rows": out, "rss_open_mb": r0, "rss_peak_mb": status_mb("VmHWM")}))
"""


def run_worker(root: Path, mode: str, bag: Path, topics: Sequence[str]) -> dict[str, Any]:
    """One candidate reading ``topics`` of ``bag`` in a fresh process."""
    env = dict(os.environ, PYTHONHASHSEED="0")
    proc = subprocess.run([sys.executable, "-c", WORKER, str(root), mode, str(bag), ",".join(topics)],
                          cwd=ROOT, env=env, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise RuntimeError(f"{mode} on {bag.name} failed: {proc.stderr[-2000:]}")
    result: dict[str, Any] = json.loads(proc.stdout.strip().splitlines()[-1])
    return result


def previous_tree(work: Path) -> Path | None:
    """``shear_cell`` of :data:`BASELINE_REV` under ``work/previous``, or None without git or that commit."""
    dest = work / "previous"
    dest.mkdir()
    try:
        archive = subprocess.run(["git", "-C", str(ROOT), "archive", BASELINE_REV, "shear_cell"],
                                 capture_output=True, check=True).stdout
        subprocess.run(["tar", "-x", "-C", str(dest)], input=archive, check=True, capture_output=True)
    except (OSError, subprocess.CalledProcessError):
        return None
    return dest


# --- the bags ------------------------------------------------------------------------------------

def simulate_bags(work: Path, duration: float, every: bool = True) -> dict[str, Path]:
    """The default `simulate paper` recording; with ``every`` also in per-topic chunks and a quarter as long."""
    scene = load_scene("paper")
    bags = {"simulate": work / "sim_time"}
    simulate_to_bag(scene, 1, duration, bags["simulate"], progress=False, record=RECORD_DEFAULT)
    if every:
        bags["simulate, per-topic chunks"] = work / "sim_topic"
        simulate_to_bag(scene, 1, duration, bags["simulate, per-topic chunks"], progress=False,
                        record=dataclasses.replace(RECORD_DEFAULT, chunking="topic"))
        bags["simulate, 1/4 of the length"] = work / "sim_quarter"
        simulate_to_bag(scene, 1, duration / 4, bags["simulate, 1/4 of the length"], progress=False,
                        record=RECORD_DEFAULT)
    return bags


#: (topic, lag behind the simulation when it reaches the recorder (s)) of the graph's 1 kHz topics.
_GRAPH_FAST = ((T.GT_JOINTS, 0.0), (T.GT_FRICTION, 0.0), (T.ENCODER, 0.001), (TORQUE, 0.026), (VELOCITY, 0.026))


def graph_bags(work: Path, duration: float, batch: float = 0.05) -> dict[str, Path]:
    """A recorder-like bag of the node graph, in shared and in per-topic chunks (same messages)."""
    scene = load_scene("paper")
    names = [T.CLOCK, T.MOTOR_COMMAND, *(t for t, _ in _GRAPH_FAST), TORQUE_PDF, SLIP_EVENT]
    bags = {"recorder, shared chunks": work / "rec_time", "recorder, per-topic chunks": work / "rec_topic"}
    writers = [BagWriter(bags["recorder, shared chunks"], chunking="time"),
               BagWriter(bags["recorder, per-topic chunks"], chunking="auto")]
    for w in writers:
        w.open()
        for topic in names:
            w.add_contract_topic(topic)
    rng = np.random.default_rng(1)
    held: dict[str, tuple[np.ndarray, list[bytes]]] = {t: (np.empty(0, dtype=np.int64), []) for t in names}
    next_batch = batch
    for gt, enc in simulate_encoder(scene, 1, duration, chunk_duration=10.0):
        t_ns = np.rint(np.asarray(gt.t) * 1e9).astype(np.int64)
        e_ns = np.rint(np.asarray(enc.t) * 1e9).astype(np.int64)
        tau = np.asarray(gt.tau_d) + np.asarray(gt.tau_s)
        new = {
            T.GT_JOINTS: (t_ns, M.joint_state_cdr(t_ns, ("motor", "spring", "plate"),
                                                  np.column_stack((gt.theta_d, gt.stretch, gt.phi)),
                                                  np.column_stack((gt.omega_d, gt.omega_d - gt.v, gt.v)),
                                                  np.column_stack((tau, tau, tau)))),
            T.GT_FRICTION: (t_ns, M.joint_state_cdr(t_ns, ("tau_d", "tau_s"), None, None,
                                                    np.column_stack((gt.tau_d, gt.tau_s)))),
            T.ENCODER: (e_ns, M.joint_state_cdr(e_ns, ("motor", "plate"), np.column_stack((enc.theta_d, enc.phi)))),
            TORQUE: (t_ns, M.wrench_stamped_cdr(t_ns, "plate", torque_z=tau + 1e-4 * rng.standard_normal(tau.size))),
            VELOCITY: (t_ns, M.twist_stamped_cdr(t_ns, "plate", angular_z=np.asarray(gt.v))),
        }
        for topic, (stamps, cdrs) in new.items():
            old_t, old_c = held[topic]
            held[topic] = (np.concatenate((old_t, stamps)), old_c + cdrs)
        end = float(gt.t[-1])
        while next_batch <= end - 0.05:  # arrival batches: what reached the recorder by then
            _write_arrivals(writers, names, held, next_batch, batch, rng, scene.drive.omega)
            next_batch += batch
    _write_arrivals(writers, names, held, float("inf"), batch, rng, scene.drive.omega)
    for w in writers:
        w.close()
    return bags


def _write_arrivals(writers: Sequence[BagWriter], names: Sequence[str],
                    held: dict[str, tuple[np.ndarray, list[bytes]]], at: float, batch: float,
                    rng: np.random.Generator, omega: float) -> None:
    """One write_batch of what reached the recorder by simulated time ``at`` (inf: everything held)."""
    idx: list[int] = []
    stamps_out: list[int] = []
    cdrs_out: list[bytes] = []
    lags = dict(_GRAPH_FAST)
    for k, topic in enumerate(names):
        if topic not in lags:
            continue
        stamps, cdrs = held[topic]
        cut = stamps.size if at == float("inf") else int(np.searchsorted(stamps, round((at - lags[topic]) * 1e9)))
        idx += [k] * cut
        stamps_out += stamps[:cut].tolist()
        cdrs_out += cdrs[:cut]
        held[topic] = (stamps[cut:], cdrs[cut:])
    if at != float("inf"):
        b_ns = round(at * 1e9)
        tick = round(at / batch)
        if tick % 2 == 0:  # the clock at 10 Hz
            idx.append(names.index(T.CLOCK))
            stamps_out.append(b_ns)
            cdrs_out.append(M.clock_cdr([b_ns])[0])
        if tick % 20 == 0:  # 1 Hz: the motor's keep-alive command (stamped 0: it applies from 0), a torque PDF
            idx += [names.index(T.MOTOR_COMMAND), names.index(TORQUE_PDF)]
            stamps_out += [0, b_ns]
            pdf = M.float64_multi_array(rng.random(126), [("edges", 61), ("density", 60), ("summary", 5)])
            cdrs_out += [M.twist_stamped_cdr([0], "motor", angular_z=[omega])[0],
                         M.serialize(pdf, M.FLOAT64_MULTI_ARRAY)]
        if rng.random() < batch / 4:  # a slip event every ~4 s
            idx.append(names.index(SLIP_EVENT))
            stamps_out.append(b_ns)
            cdrs_out.append(M.serialize(M.float64_multi_array(rng.random(5), [("event", 5)]), M.FLOAT64_MULTI_ARRAY))
    if idx:
        for w in writers:
            w.write_batch(names, np.array(idx), np.array(stamps_out, dtype=np.int64), cdrs_out)


def bag_mb(path: Path) -> float:
    return sum(p.stat().st_size for p in path.iterdir()) / 1e6


# --- measuring ---------------------------------------------------------------------------------------

def measure(candidates: dict[str, Path], plan: dict[str, tuple[Path, list[str]]], repeat: int
            ) -> dict[tuple[str, str, str], dict[str, float]]:
    """Best CPU (and its wall) of each (bag, topic, candidate), candidates alternating."""
    best: dict[tuple[str, str, str], dict[str, float]] = {}
    for _ in range(repeat):
        for label, (bag, topics) in plan.items():
            for cand, root in candidates.items():
                mode = cand if cand in ("rosbags", "floor") else "fast"
                res = run_worker(root, mode, bag, topics)
                for row in res["rows"]:
                    key = (label, row["topic"], cand)
                    if key not in best or row["cpu"] < best[key]["cpu"]:
                        best[key] = {"cpu": row["cpu"], "wall": row["wall"], "n": row["n"]}
    return best


def memory(candidates: dict[str, Path], bags: Sequence[tuple[str, Path]], topic: str) -> list[list[Any]]:
    """RSS growth while reading ``topic`` (each in its own process)."""
    rows = []
    for label, bag in bags:
        for cand, root in candidates.items():
            if cand == "floor":
                continue
            res = run_worker(root, "rosbags" if cand == "rosbags" else "fast", bag, [topic])
            rows.append([label, cand, bag_mb(bag), res["rows"][0]["n"], res["rss_peak_mb"] - res["rss_open_mb"]])
    return rows


def main() -> int:
    ap = benchlib.parser(__doc__)
    ap.add_argument("--duration", type=float, default=None, help="simulated s of the simulate bag (default 3600)")
    ap.add_argument("--graph-duration", type=float, default=None,
                    help="simulated s of the recorder-like bag (default 600)")
    ap.add_argument("--repeat", type=int, default=None, help="alternating repeats (default 2; smoke 1)")
    args = ap.parse_args()
    duration = args.duration or (5.0 if args.smoke else 3600.0)
    graph_duration = args.graph_duration or (2.0 if args.smoke else 600.0)
    repeat = args.repeat or (1 if args.smoke else 2)
    t_start = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="bench_read_") as tmp:
        work = Path(tmp)
        prev = None if args.smoke else previous_tree(work)
        candidates = {"new": ROOT, **({"previous": prev} if prev else {}), "rosbags": ROOT, "floor": ROOT}
        if args.smoke:  # a few processes: that the script runs, not what it measures
            candidates = {"new": ROOT, "floor": ROOT}
        sim = simulate_bags(work, duration, every=not args.smoke)
        rec = graph_bags(work, graph_duration)
        sim_topics = [T.ENCODER, T.GT_JOINTS, T.MOTOR_COMMAND]
        rec_topics = [T.ENCODER, TORQUE, T.MOTOR_COMMAND, SLIP_EVENT]
        plan = {label: (path, sim_topics) for label, path in sim.items() if "1/4" not in label}
        plan.update({label: (path, rec_topics) for label, path in rec.items()})
        best = measure(candidates, plan, repeat)
        mem_bags = [(label, sim[label]) for label in ("simulate", "simulate, 1/4 of the length") if label in sim]
        mem_rows = memory(candidates, [*mem_bags, ("recorder, shared chunks", rec["recorder, shared chunks"])],
                          T.ENCODER)
        sizes = {label: bag_mb(path) for label, path in {**sim, **rec}.items()}
    rows = []
    for (label, topic, cand), r in sorted(best.items(), key=lambda kv: (list(plan).index(kv[0][0]),
                                                                         plan[kv[0][0]][1].index(kv[0][1]))):
        if cand != "new":
            continue
        row: list[Any] = [label, topic, r["n"], r["cpu"], r["wall"], r["n"] / r["cpu"] / 1e6 if r["cpu"] > 0 else 0.0,
                          sizes[label] / r["cpu"] if topic == T.ENCODER and r["cpu"] > 0 else float("nan")]
        for other in ("previous", "rosbags", "floor"):
            o = best.get((label, topic, other))
            row.append(o["cpu"] if o else float("nan"))
            row.append(o["cpu"] / r["cpu"] if o and r["cpu"] > 0 and other != "floor"
                       else (r["cpu"] / o["cpu"] if o and o["cpu"] > 0 else float("nan")))
        rows.append(row)
    why_no_previous = "smoke run" if args.smoke else f"commit {BASELINE_REV} not available"
    enc = best[("simulate", T.ENCODER, "new")]
    enc_prev = best.get(("simulate", T.ENCODER, "previous"))
    hours = duration / 3600.0
    per_hour = enc["cpu"] / hours
    met = None if args.smoke else per_hour <= 3.0
    targets = [benchlib.Target(
        11, 6, "reading the encoder topic of a 1 h, 1 kHz `simulate` bag (the reading under the 30 s analysis budget)",
        "a small fraction of 30 s (<= 3 s, 10 %)", f"{per_hour:.3g} s CPU per hour of bag",
        met, f"{enc['n']} messages in {enc['cpu']:.3g} s CPU ({enc['n'] / enc['cpu'] / 1e6:.3g} M msg/s)"
        + (f"; previous reader {enc_prev['cpu']:.3g} s" if enc_prev else "")
        + f"; memory: see the RSS table (bag of {duration:g} s)")]
    intro = (f"Whole topics read with `BagReader.iter_chunks` in fresh processes, best CPU of {repeat} alternating "
             f"repeat(s); `simulate`: the default recording of `shear-cell simulate paper --duration {duration:g}` "
             f"({sizes['simulate']:.1f} MB); recorder: {graph_duration:g} s of a recorder-like graph bag "
             f"({sizes['recorder, shared chunks']:.1f} MB shared chunks, {sizes['recorder, per-topic chunks']:.1f} "
             "MB per-topic). M msg/s and file MB/s per CPU second (MB/s: the whole bag file over the time to read "
             "the encoder topic). `previous`/`rosbags`: their CPU s and how many times slower than `new`; `floor`: "
             "decompression alone, and `new` as a multiple of it."
             + ("" if prev else f" (`previous` not measured: {why_no_previous}.)"))
    header = ["bag", "topic", "messages", "new CPU s", "new wall s", "M msg/s", "file MB/s",
              "previous CPU s", "x slower", "rosbags CPU s", "x slower", "floor CPU s", "new / floor"]
    mem_intro = ("Memory: RSS growth while reading the encoder topic (peak RSS minus RSS after opening the bag), "
                 "each in its own process; flat in bag length when the full and the 1/4 bag grow alike.")
    size_intro = "Bag sizes (MB) of each layout:"
    body = "\n\n".join([
        intro,
        benchlib.md_table(header, rows),
        mem_intro,
        benchlib.md_table(["bag", "reader", "bag MB", "messages", "RSS growth MB"], mem_rows),
        size_intro,
        benchlib.md_table(["bag", "MB"], sorted(sizes.items())),
        f"(bench wall time {time.perf_counter() - t_start:.0f} s)",
    ])
    benchlib.write_section(args.report, __file__, "Reading bags", body, targets=targets)
    print(body)
    return 0


if __name__ == "__main__":
    os.environ.setdefault("PYTHONHASHSEED", "0")
    raise SystemExit(main())
