"""Benchmark: throughput of the ROS 2 node graph (zero-loss real-time factor) and its input decoding.

Run: ``python bench/bench_graph.py [--duration 10] [--factors 0 1 2 5 10 20] [--smoke] [--report DIR]``.

Decoding (in process, no graph): the nodes read ``encoder/joint_states`` with
:class:`shear_cell.nodes.decode.JointStateDecoder`; measured side by side on
the same samples: the package's own layout (template), a foreign driver's
layout (other names and order, velocity, a frame: template learned from the
first message) and the general path (rclpy ``deserialize_message`` and a
lookup by name, what every message of an unknown layout costs), in
messages per second.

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

Beside every R = 0 run (alternating) it runs the ceiling of rclpy for the
same message pattern, ``bench/graph_chain.py`` (five processes passing the
same topics at the same rates, sizes and QoS, with the same batching and
flow control, but no work), and reports the ratio of the two zero-loss
real-time factors (issue 11 target 5: ceiling / graph <= 1.5;
``--no-chain`` skips it).

``--root DIR`` runs the nodes from another source tree (a copy of
``shear_cell/``, ``config/`` and ``msg_docs/``), to compare two versions
under the same load, e.g. ``--root ../baseline --root .``; the runs are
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
import math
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

import benchlib

from shear_cell.recording.reader import BagReader

BENCH_PROTOCOL = 1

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
    n = round(duration * 1000) + 1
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
    proc = subprocess.run(cmd, env=env, cwd=work, text=True, capture_output=True, check=False)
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
        tail = proc.stdout[-2000:] + proc.stderr[-2000:]
        row.update(ok=False, problems=[f"bringup exit code {proc.returncode}: {tail}"])
    if not row["ok"] and keep is not None:  # keep the evidence
        keep.mkdir(parents=True, exist_ok=True)
        for src in (bag, Path(f"{bag}.logs")):
            if src.exists():
                shutil.copytree(src, keep / src.name)
        row["kept"] = str(keep / bag.name)
    return row


def pairwise(chains: list[dict[str, object]], graphs: list[dict[str, object]]) -> list[float]:
    """Ceiling / graph of each chain run and the graph run measured right after it (both zero-loss)."""
    return [float(c["achieved"]) / float(g["achieved"])  # type: ignore[arg-type]
            for c, g in zip(chains, graphs, strict=False)
            if c["ok"] and g["ok"] and "achieved" in c and "achieved" in g and float(g["achieved"]) > 0]  # type: ignore[arg-type]


def ceiling_note(chains: list[dict[str, object]], graphs: list[dict[str, object]]) -> str:
    """How the ceiling was measured in this run (the targets table's note)."""
    pairs = pairwise(chains, graphs)
    loads = [float(r["load"]) for r in chains + graphs]  # type: ignore[arg-type]
    spread = (f"; pairwise {min(pairs):.2f}-{max(pairs):.2f} over {len(pairs)} pairs" if pairs else "")
    return ("ceiling: bench/graph_chain.py (same topics, rates, sizes, QoS, batching, flow control; no work), "
            f"side by side with the graph, alternating{spread}"
            + (f", load average {min(loads):.1f}-{max(loads):.1f}" if loads else ""))


def ceiling_text(ceiling: float, graph: float, ratio: float, chains: list[dict[str, object]],
                 pairs: list[float] | None = None) -> str:
    """The paragraph on issue 11 target 5."""
    if not chains:
        return "The rclpy ceiling was not measured in this run (it runs beside each R = 0 run)."
    return (f"The rclpy ceiling for this message pattern: `bench/graph_chain.py`, five processes passing the "
            f"same topics at the same rates, sizes and QoS, with the same batching (polled takes every 5 ms, "
            f"raw publishing) and the same flow control (max_lead 0.8 s, steps 0.05-0.2 s), but no work at "
            f"all (every message serialized before the run). Median zero-loss R: chain {ceiling:.2f}x, graph "
            f"{graph:.2f}x; ceiling / graph = {ratio:.2f} (target <= 1.5: "
            f"{'met' if ratio <= 1.5 else 'NOT met'}). Both are measured side by side, alternating"
            + (f"; the ratio of each pair: {', '.join(f'{r:.2f}' for r in pairs)}." if pairs else "."))


CHAIN_ROLES = ("recorder", "statistics", "torque_estimator", "encoder", "source")
"""Processes of the bare chain (bench/graph_chain.py), consumers first."""


def _median(values: list[object]) -> float:
    got = [float(v) for v in values if isinstance(v, (int, float))]
    return float(np.median(got)) if got else float("nan")


def run_chain(duration: float, work: Path, domain: int) -> dict[str, object]:
    """One run of the bare raw publisher/subscriber chain (the rclpy ceiling); returns its row."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               ROS_LOG_DIR=str(work / "ros_log"), PYTHONUNBUFFERED="1")
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT)] + [p for p in [env.get("PYTHONPATH")] if p])
    load = os.getloadavg()[0]
    t0 = time.monotonic()
    procs = {role: subprocess.Popen([sys.executable, str(ROOT / "bench" / "graph_chain.py"), role, "--duration",
                                     str(duration)], env=env, cwd=work, text=True, stdout=subprocess.PIPE,
                                    stderr=subprocess.STDOUT) for role in CHAIN_ROLES}
    outs: dict[str, str] = {}
    end = time.monotonic() + 120.0 + 10.0 * duration
    for role, proc in procs.items():
        try:
            outs[role] = proc.communicate(timeout=max(end - time.monotonic(), 1.0))[0]
        except subprocess.TimeoutExpired:
            proc.kill()
            outs[role] = proc.communicate()[0] + f"\n(killed: no exit within {120.0 + 10.0 * duration:.0f} s)"
    row: dict[str, object] = {"root": "bare rclpy chain", "requested": 0.0, "load": load,
                              "wall_total": time.monotonic() - t0,
                              "rc": max(abs(p.returncode) for p in procs.values())}
    m = re.search(r"chain: achieved rtf ([0-9.]+)", outs["source"])
    if m:
        row["achieved"] = float(m.group(1))
    cpu = {}
    for role, out in outs.items():
        c = re.search(rf"^{role}: ([0-9.]+) s of CPU time", out, re.MULTILINE)
        if c:
            cpu[role] = float(c.group(1))
    row["cpu"] = cpu
    row["ok"] = row["rc"] == 0 and m is not None
    if not row["ok"]:
        row["problems"] = [f"chain {role}: {out[-1500:]}" for role, out in outs.items()]
    return row


def fmt(row: dict[str, object], label: str) -> str:
    cpu = row.get("cpu") or {}
    cpu_txt = " ".join(f"{k[:5]}={v:.1f}" for k, v in cpu.items())  # type: ignore[union-attr]
    total = sum(cpu.values()) if cpu else float("nan")  # type: ignore[union-attr]
    achieved = row.get("achieved", float("nan"))
    return (f"{label:>10s} R={row['requested']:<5g} achieved {achieved:7.2f}x  "
            f"{'no loss' if row['ok'] else 'LOSS':7s} stalls {row.get('stalls', '?'):>5}  "
            f"load {row['load']:.1f}  CPU {total:5.1f} s ({cpu_txt})")


def decode_rates(n: int, repeat: int = 3) -> list[tuple[str, float, int]]:
    """Messages per second of the three decode paths, on ``n`` encoder messages each (best of ``repeat``)."""
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState

    from shear_cell.nodes.decode import JointStateDecoder
    from shear_cell.recording import messages

    t_ns = np.arange(n, dtype=np.int64) * 1_000_000
    pos = np.column_stack([np.arange(n) * 5e-5, np.arange(n) * 3e-5])
    own = messages.joint_state_cdr(t_ns, ("motor", "plate"), pos)
    foreign = messages.joint_state_cdr(t_ns, ("plate_joint", "aux", "motor_joint"),
                                       np.column_stack([pos[:, 1], np.zeros(n), pos[:, 0]]),
                                       np.ones((n, 3)), frame_id="encoder_link")

    def rclpy_msg(raw: bytes) -> object:
        return deserialize_message(raw, JointState)

    def decode_all(dec: JointStateDecoder, raws: list[bytes]) -> int:
        return sum(len(dec.decode(raws[k:k + 50])) for k in range(0, len(raws), 50))  # the nodes' batches

    def general_all(dec: JointStateDecoder, raws: list[bytes]) -> int:
        # every message by the general path: what each message of an unknown layout costs
        return sum(not isinstance(dec._general(raw), str) for raw in raws)

    cases = (("own layout, template", ["motor", "plate"], own, decode_all),
             ("foreign layout, template learned from its first message", ["motor_joint", "plate_joint"],
              foreign, decode_all),
             ("general path (rclpy deserialize_message, joints by name)", ["motor_joint", "plate_joint"],
              foreign, general_all))
    rows = []
    for label, joints, raws, run in cases:
        best, decoded = float("inf"), 0
        for _ in range(repeat):
            dec = JointStateDecoder(joints, rclpy_msg)
            t0 = time.perf_counter()
            decoded = run(dec, raws)
            best = min(best, time.perf_counter() - t0)
        rows.append((label, len(raws) / best, decoded))
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    benchlib.add_report_args(ap)
    ap.add_argument("--duration", type=float, default=None,
                    help="simulated seconds per graph run (default 10; --smoke: 1)")
    ap.add_argument("--factors", type=float, nargs="+", default=None,
                    help="requested real-time factors; 0 = as fast as possible (default 0 1 5; --smoke: none, "
                         "the graph's start-up alone takes longer than a smoke run may: give --factors 0 to run one)")
    ap.add_argument("--decode-messages", type=int, default=None,
                    help="messages per decode measurement (default 100000; --smoke: 2000)")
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
    ap.add_argument("--no-chain", action="store_true",
                    help="skip the bare rclpy chain (the ceiling) that runs beside every R = 0 run")
    args = ap.parse_args()
    duration = args.duration or (1.0 if args.smoke else 10.0)
    factors = args.factors if args.factors is not None else ([] if args.smoke else [0.0, 1.0, 5.0])
    n_decode = args.decode_messages or (2000 if args.smoke else 100_000)
    roots = [r.resolve() for r in (args.root or [ROOT])]
    scene_args = args.scene_args.split() if args.scene_args else SCENE_ARGS
    print(f"decoding {n_decode} encoder messages per path")
    decode = decode_rates(n_decode)
    for label, rate, checked in decode:
        print(f"  {label}: {rate:,.0f} msg/s ({checked} decoded)")
    rows = []
    chains: list[dict[str, object]] = []
    print(f"{duration:g} s simulated per run; {os.cpu_count()} cores; roots {[str(r) for r in roots]}")
    with tempfile.TemporaryDirectory(prefix="bench_graph_") as tmp:
        for factor in factors:
            for _ in range(args.repeat):
                if factor == 0 and not args.no_chain:   # the ceiling, side by side with each R = 0 run
                    chain = run_chain(duration, Path(tmp), args.domain_id)
                    chains.append(chain)
                    print(fmt(chain, "chain"), flush=True)
                    for p in chain.get("problems", []):  # type: ignore[union-attr]
                        print(f"{'':12s}{p}")
                for root in roots:
                    row = run_once(root, factor, duration, scene_args, args.param, Path(tmp),
                                   args.domain_id, args.keep_failed)
                    rows.append(row)
                    print(fmt(row, root.name), flush=True)
                    for p in row.get("problems", []):  # type: ignore[union-attr]
                        print(f"{'':12s}{p}")
    ceiling = _median([c.get("achieved") for c in chains if c["ok"]])
    graph_rows = [r for r in rows if r["requested"] == 0 and Path(str(r["root"])) == roots[-1]]
    graph_r0 = _median([r.get("achieved") for r in graph_rows if r["ok"]])
    ratio = ceiling / graph_r0 if ceiling and graph_r0 else float("nan")
    if chains:
        print(f"rclpy ceiling (bare chain) {ceiling:.2f}x, graph {graph_r0:.2f}x: ceiling / graph = {ratio:.2f} "
              f"(target <= 1.5); {ceiling_note(chains, graph_rows)}")
    if not args.smoke:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"graph": rows, "chain": chains, "decode": decode, "ratio": ratio},
                                        indent=1, default=str))
        print(f"wrote {args.json}")
    own_rate = decode[0][1]
    intro = (f"Node graph: `shear-cell bringup` (six node processes, 1 kHz ground truth and encoder) for "
             f"{duration:g} s of simulated time per run; zero loss checked in the bag (contiguous 1 ms stamps "
             "of ground truth and encoder, one estimate per encoder sample). R = 0: as fast as the graph "
             "keeps up.")
    decode_intro = (f"Decoding `encoder/joint_states` ({n_decode} messages per path, batches of 50 as in the "
                    "nodes, best of 3, in one process):")
    if not rows:
        intro += " (Not run here: --smoke without --factors.)"
    body = "\n\n".join([
        intro,
        benchlib.md_table(["tree", "requested R", "achieved R", "loss", "lead stalls", "CPU s (all nodes)",
                           "load"],
                          [(Path(str(r["root"])).name, r["requested"], r.get("achieved", float("nan")),
                            "none" if r["ok"] else "LOSS", r.get("stalls", "?"),
                            sum(r.get("cpu", {}).values()) if r.get("cpu") else float("nan"),  # type: ignore[union-attr]
                            r["load"]) for r in chains + rows]),
        ceiling_text(ceiling, graph_r0, ratio, chains, pairwise(chains, graph_rows)),
        decode_intro,
        benchlib.md_table(["path", "messages/s", "/ own template"],
                          [(label, rate, rate / own_rate) for label, rate, _ in decode]),
    ])
    measured = (f"ceiling {ceiling:.2f}x / graph {graph_r0:.2f}x = {ratio:.2f}" if math.isfinite(ratio)
                else "not measured")
    targets = [benchlib.Target(11, 5, "node graph at 1 kHz within 1.5x of the rclpy ceiling",
                               "zero-loss R of the bare chain / R of the graph <= 1.5", measured,
                               bool(ratio <= 1.5) if math.isfinite(ratio) else None,
                               ceiling_note(chains, graph_rows))]
    benchlib.write_section(args.report, __file__, "Node graph (bench_graph)", body, targets=targets)
    return 0 if all(r["ok"] for r in rows) else 1


if __name__ == "__main__":
    raise SystemExit(main())
