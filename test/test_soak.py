"""The CI version of the load soak (bench/bench_soak.py runs 30 minutes): 60 s of simulated time
at 1 kHz through the whole graph, as fast as it keeps up (R = 0: the most messages per second of
wall time the graph sustains), recorded with the sqlite3 storage (the other graph tests use the
default MCAP), with every node's resident memory sampled from /proc.

- zero loss: 60 001 ground-truth, friction and encoder messages on contiguous 1 ms stamps from
  t = 0, one torque estimate and plate velocity per encoder sample;
- memory: no node's RSS grows by more than GROWTH_MB from the warm graph (the first sample
  WARM_FRACTION of the run's wall time into the simulation: ~24 s of simulated time whatever the
  speed, the statistics window full) to the end of the run. The bound is set by what a leak
  would cost: keeping one small object (~100 bytes) per message handled would grow the encoder
  by 36 000 x 2 x 100 B = 7 MB and the recorder by ~24 MB over those last 36 s, while the
  allocator's own noise in bench_soak runs is within +-2 MB;
- bounded statistics memory: with its rolling window set to 20 000 samples (20 s), the statistics
  node reports (on /diagnostics, recorded in the bag) a window that fills to exactly 20 000
  samples and stays there for the last 40 s, and no sample waiting for a partner.
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
import pytest
from node_procs import bringup_env, children, free_domain, rss_mb

DURATION = 60.0
WINDOW = 20_000
GROWTH_MB = 5.0
WARM_FRACTION = 0.4
SAMPLE_PERIOD = 0.25
"""Wall seconds between RSS samples (the whole run may take only a few seconds)."""
SCENE_ARGS = ["--scene", "paper", "--set", "drive.omega=0.05", "--set", "friction.tau0=0.02",
              "--set", "friction.gamma=0.05", "--set", "landscape.D=1e-4"]


@pytest.fixture(scope="module")
def soak(tmp_path_factory):
    import subprocess
    tmp = tmp_path_factory.mktemp("soak")
    bag = tmp / "bag"
    cmd = [sys.executable, "-m", "shear_cell", "bringup", *SCENE_ARGS, "--duration", str(DURATION),
           "--real-time-factor", "0", "--bag", str(bag), "--domain-id", str(free_domain(130, 149)),
           "--storage", "sqlite3", "--param", f"statistics:window={WINDOW}"]
    out_file = tmp / "bringup.out"
    with open(out_file, "w") as out:
        proc = subprocess.Popen(cmd, env=bringup_env(tmp), cwd=tmp, stdout=out, stderr=subprocess.STDOUT)
        sim_log = tmp / "bag.logs" / "plate_sim.log"
        samples: list[tuple[float, dict[str, float]]] = []
        started = finished = None
        while proc.poll() is None:
            now = time.monotonic()
            log = sim_log.read_text(errors="replace") if sim_log.is_file() else ""
            if started is None and "simulation started" in log:
                started = now
            if finished is None and "reached duration" in log:
                finished = now
            if started is not None and finished is None:
                row = {n: mb for n, pid in children(proc.pid).items() if (mb := rss_mb(pid)) is not None}
                samples.append((now - started, row))
            time.sleep(SAMPLE_PERIOD)
    return {"rc": proc.returncode, "out": out_file.read_text(errors="replace"), "bag": bag, "samples": samples,
            "wall": (finished - started) if started and finished else None}


def _read(bag: Path, topic: str) -> np.ndarray:
    from shear_cell.recording.reader import BagReader
    with BagReader(bag) as r:
        return r.read_all(topic)["t_ns"]


def test_soak_loses_nothing(soak):
    assert soak["rc"] == 0, soak["out"]
    n = round(DURATION * 1000) + 1
    grid = np.arange(n, dtype=np.int64) * 1_000_000
    for topic in ("/ground_truth/joint_states", "/ground_truth/friction", "/encoder/joint_states",
                  "/torque/estimate", "/torque/plate_velocity"):
        assert np.array_equal(_read(soak["bag"], topic), grid), topic
    print(f"{DURATION:g} s simulated in {soak['wall']:.1f} s of wall time")


def test_soak_memory_of_every_node_stays_flat(soak):
    samples = soak["samples"]
    assert soak["wall"], soak["out"]
    warm = [(t, row) for t, row in samples if t >= WARM_FRACTION * soak["wall"]]
    assert len(warm) >= 4, f"too few samples after warm-up: {len(warm)} (run of {soak['wall']} s)"
    first, last = warm[0][1], warm[-1][1]
    assert set(first) == set(last) == {"motor", "plate_sim", "encoder", "torque_estimator", "statistics",
                                        "recorder"}, (first, last)
    growth = {n: last[n] - first[n] for n in first}
    print("RSS growth (MB) over the warm run: " + ", ".join(f"{n} {g:+.2f}" for n, g in growth.items()))
    assert all(g < GROWTH_MB for g in growth.values()), growth


def test_soak_statistics_window_is_bounded(soak):
    from rosbags.rosbag2 import Reader

    from shear_cell.recording.messages import deserialize
    held = []
    with Reader(soak["bag"]) as raw:
        conns = [c for c in raw.connections if c.topic == "/diagnostics"]
        for conn, t_ns, data in raw.messages(connections=conns):
            for st in deserialize(data, conn.msgtype).status:
                if st.hardware_id == "statistics":
                    values = {kv.key: kv.value for kv in st.values}
                    held.append((t_ns / 1e9, int(values["torque samples in window"]),
                                 int(values["unpaired samples"])))
    assert held, "no statistics diagnostics in the bag"
    late = [h for t, h, _ in held if t >= WINDOW / 1000 + 1.0]
    assert late and all(h == WINDOW for h in late), held
    assert max(h for _, h, _ in held) == WINDOW and max(u for _, _, u in held) == 0
