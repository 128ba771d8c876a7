"""Benchmark: throughput of the ROS 2 node graph (zero-loss real-time factor).

Run: ``python bench/bench_graph.py [--duration 10] [--factors 0 1 2 5 10 20]``.
For each requested real-time factor R it runs ``shear-cell bringup`` (six
node processes on a private domain) for ``--duration`` seconds of simulated
time, then checks the bag for zero loss: ``/ground_truth/joint_states``,
``/ground_truth/friction`` and ``/encoder/joint_states`` hold exactly
``duration * 1000 + 1`` messages on contiguous 1 ms stamps from t = 0, and
``/torque/estimate`` / ``/torque/plate_velocity`` hold one message per
encoder sample (stamps equal to the encoder's; at most ``window // 2``
missing at the very end if the estimator does not flush). It prints, per
requested factor, the achieved factor (simulated time / wall time from the
first step to the last, as plate_sim reports it), the lead stalls (steps
held back by flow control), loss, and CPU seconds per process (each node
prints its ``time.process_time()`` at exit). R = 0 means "as fast as the
graph keeps up"; a fixed R above what the graph sustains is met as far as
possible (achieved < R), never by dropping messages.

``--root DIR`` runs the nodes from another source tree (a copy of
``shear_cell/``, ``config/`` and ``msg_docs/``), to compare two versions
under the same load, e.g. ``--root /tmp/baseline --root .``; the runs are
interleaved (A, B, A, B per factor) with ``--repeat``. The machine's load
average is printed with each row: the graph shares the cores with whatever
else runs, so compare only rows measured together. Runs with loss keep their
bag and logs (``--keep-failed``). To see where a node's CPU goes, set
``SHEAR_CELL_PROFILE=DIR``: every node then writes ``DIR/<node>.prof``
(cProfile over CPU time; ``python -m pstats DIR/recorder.prof``).
"""
from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from shear_cell.recording.reader import BagReader

SCENE_ARGS = ["--scene", "paper", "--set", "drive.omega=0.05", "--set", "friction.tau0=0.02",
              "--set", "friction.gamma=0.05", "--set", "landscape.D=1e-4"]
"""Default scene: the one of test/test_bringup.py (stick-slip with a few events per second)."""

NODES = ("plate_sim", "encoder", "torque_estimator", "statistics", "recorder", "motor")
PERIOD_NS = 1_000_000


def check_bag(bag: Path, duration: float, window: int = 51) -> dict[str, object]:
    """Loss report of a bringup bag (1 kHz ground truth and encoder).

    Returns a dict with ``ok`` (no loss), ``counts`` per topic and ``problems``
    (a list of strings, empty when ok). ``est_tail`` is the number of encoder
    samples without an estimate at the end (0 when the estimator flushes, at
    most ``window // 2`` otherwise).
    """
    n = int(round(duration * 1000)) + 1
    problems: list[str] = []
    with BagReader(bag) as r:
        data = {t: r.read_all(t)["t_ns"] for t in ("/ground_truth/joint_states", "/ground_truth/friction",
                                                   "/encoder/joint_states", "/torque/estimate",
                                                   "/torque/plate_velocity")}
    counts = {t: int(v.size) for t, v in data.items()}
    for topic in ("/ground_truth/joint_states", "/ground_truth/friction", "/encoder/joint_states"):
        t = data[topic]
        if t.size != n:
            problems.append(f"{topic}: {t.size} messages, expected {n}")
        if t.size and (t[0] != 0 or not np.all(np.diff(t) == PERIOD_NS)):
            missing = np.setdiff1d(np.arange(n, dtype=np.int64) * PERIOD_NS, t)
            problems.append(f"{topic}: stamps not contiguous from 0; missing (s): "
                            f"{(missing[:10] / 1e9).tolist()}{' ...' if missing.size > 10 else ''}")
        elif t.size and t.size < n:
            problems.append(f"{topic}: the last {n - t.size} stamp(s) missing")
    enc, est, vel = (data[t] for t in ("/encoder/joint_states", "/torque/estimate", "/torque/plate_velocity"))
    tail = int(enc.size - est.size)
    if not (0 <= tail <= window // 2) or not np.array_equal(est, enc[:est.size]):
        problems.append(f"/torque/estimate: {est.size} messages do not match the first encoder stamps "
                        f"({enc.size} samples, at most {window // 2} may be missing at the end)")
    if not np.array_equal(vel, est):
        problems.append("/torque/plate_velocity: stamps differ from /torque/estimate")
    return {"ok": not problems, "counts": counts, "problems": problems, "est_tail": tail}


def cpu_seconds(logs: Path) -> dict[str, float]:
    """CPU seconds per node process, from the 'NAME: X s of CPU time' line of its log."""
    out = {}
    for name in NODES:
        log = logs / f"{name}.log"
        if log.is_file():
            m = re.search(rf"^{name}: ([0-9.]+) s of CPU time", log.read_text(errors="replace"), re.MULTILINE)
            if m:
                out[name] = float(m.group(1))
    return out


def run_once(root: Path, factor: float, duration: float, scene_args: list[str], params: list[str],
             work: Path, domain: int, keep: Path | None = None) -> dict[str, object]:
    """One bringup; returns the measured row."""
    bag = work / f"bag_{factor:g}_{time.monotonic_ns()}"
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(root)] + [p for p in [env.get("PYTHONPATH")] if p])
    cmd = [sys.executable, "-m", "shear_cell", "bringup", *scene_args, "--duration", str(duration),
           "--real-time-factor", str(factor), "--bag", str(bag), "--domain-id", str(domain)]
    for p in params:
        cmd += ["--param", p]
    load = os.getloadavg()[0]
    t0 = time.monotonic()
    proc = subprocess.run(cmd, env=env, cwd=work, text=True, capture_output=True)
    wall = time.monotonic() - t0
    row: dict[str, object] = {"root": str(root), "requested": factor, "rc": proc.returncode,
                              "wall_total": wall, "load": load}
    m = re.search(r"achieved rtf ([0-9.]+)\), late commands (\d+), lead stalls (\d+)", proc.stdout)
    if m:
        row.update(achieved=float(m.group(1)), late=int(m.group(2)), stalls=int(m.group(3)))
    row["cpu"] = cpu_seconds(Path(f"{bag}.logs"))
    if proc.returncode == 0 and bag.exists():
        row.update(check_bag(bag, duration))
    else:
        row.update(ok=False, problems=[f"bringup exit code {proc.returncode}: {proc.stdout[-2000:]}"
                                       f"{proc.stderr[-2000:]}"])
    if not row["ok"] and keep is not None:  # keep the evidence
        keep.mkdir(parents=True, exist_ok=True)
        for src in (bag, Path(f"{bag}.logs")):
            if src.exists():
                shutil.copytree(src, keep / src.name)
        row["kept"] = str(keep / bag.name)
    return row


def fmt(row: dict[str, object], label: str) -> str:
    cpu = row.get("cpu") or {}
    cpu_txt = " ".join(f"{k[:5]}={v:.1f}" for k, v in cpu.items())  # type: ignore[union-attr]
    total = sum(cpu.values()) if cpu else float("nan")  # type: ignore[union-attr]
    achieved = row.get("achieved", float("nan"))
    return (f"{label:>10s} R={row['requested']:<5g} achieved {achieved:7.2f}x  "
            f"{'no loss' if row['ok'] else 'LOSS':7s} stalls {row.get('stalls', '?'):>5}  "
            f"load {row['load']:.1f}  CPU {total:5.1f} s ({cpu_txt})")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=10.0, help="simulated seconds per run (default 10)")
    ap.add_argument("--factors", type=float, nargs="+", default=[0, 1, 2, 5, 10, 20],
                    help="requested real-time factors; 0 = as fast as possible")
    ap.add_argument("--root", action="append", default=None, type=Path,
                    help="source tree(s) to run (default: this checkout); repeat to compare")
    ap.add_argument("--repeat", type=int, default=1, help="runs per factor and root (default 1)")
    ap.add_argument("--param", action="append", default=[], metavar="NODE:NAME=VALUE",
                    help="node parameter passed to bringup (repeatable)")
    ap.add_argument("--scene-args", default=None,
                    help="bringup scene arguments as one string (default: the test_bringup scene)")
    ap.add_argument("--domain-id", type=int, default=90 + os.getpid() % 9)
    ap.add_argument("--keep-failed", type=Path, default=Path(tempfile.gettempdir()) / "bench_graph_failed",
                    help="copy bags and logs of runs with loss here")
    ap.add_argument("--json", type=Path, default=ROOT / "bench" / "out" / "bench_graph.json")
    args = ap.parse_args()
    roots = [r.resolve() for r in (args.root or [ROOT])]
    scene_args = args.scene_args.split() if args.scene_args else SCENE_ARGS
    rows = []
    print(f"{args.duration:g} s simulated per run; {os.cpu_count()} cores; roots {[str(r) for r in roots]}")
    with tempfile.TemporaryDirectory(prefix="bench_graph_") as tmp:
        for factor in args.factors:
            for _ in range(args.repeat):
                for root in roots:
                    row = run_once(root, factor, args.duration, scene_args, args.param, Path(tmp),
                                   args.domain_id, args.keep_failed)
                    rows.append(row)
                    print(fmt(row, root.name), flush=True)
                    for p in row.get("problems", []):  # type: ignore[union-attr]
                        print(f"{'':12s}{p}")
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(rows, indent=1, default=str))
    print(f"wrote {args.json}")
    return 0 if all(r["ok"] for r in rows) else 1


if __name__ == "__main__":
    raise SystemExit(main())
