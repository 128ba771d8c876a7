"""`shear-cell simulate` end to end against its C compute + I/O limit, and bytes per simulated second.

Issue 11, target 1: the CLI (a fresh process: interpreter start, imports, the
simulator, the encoder model, CDR encoding, compressed MCAP writing, on its
default recording) against ``bench/c_reference/simulate.c`` (gcc -O2) writing
the same samples as raw binary (ground truth at the recorded ground-truth
rate, encoder at its rate), in two landscape modes:

- ``exact`` (the target's limit): the same model and algorithm as the
  simulator -- the exact quenched landscape (``c_reference/landscape.h``, a
  port of ``shear_cell.plate.landscape`` giving the same values) queried at
  every rk4 stage, closed-form sticks, located stops, samples by the
  scheme's own step (test/test_c_reference_landscape.py checks that it
  reproduces the Simulator's samples);
- ``markov`` (a different model, a lower bound on the cost): fixed-step RK4
  through slips and sticks with one forward Markov draw of tau_s per step,
  held for all four stages (tau_s at an angle then depends on the steps).

All three run side by side, alternately, ``--repeat`` times; the best wall
and CPU time of each is compared (the machine is shared). The in-process
split of the CLI's work (simulator, encoder model, encoding, writing) says
where the time goes.

Target 2: bag bytes per simulated second of each recording choice.
"""
from __future__ import annotations

import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import benchlib

from shear_cell.offline import RECORD_ALL, RECORD_DEFAULT, Recording, simulate_to_bag
from shear_cell.scenes import load_scene
from shear_cell.scenes.spec import Scene

BENCH_PROTOCOL = 1
SCENES = ("paper", "paper_gamma")


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _timed(cmd: list[str]) -> tuple[float, float, str]:
    """Wall and CPU seconds of one child process; its stdout."""
    cpu0, t0 = _children_cpu(), time.perf_counter()
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, check=False)
    wall, cpu = time.perf_counter() - t0, _children_cpu() - cpu0
    if proc.returncode != 0:
        raise RuntimeError(f"{cmd[0]} failed ({proc.returncode}): {proc.stderr[-2000:]}")
    return wall, cpu, proc.stdout


def compile_reference(work: Path) -> Path:
    gcc = shutil.which("gcc") or shutil.which("cc")
    if gcc is None:
        raise RuntimeError("no C compiler (gcc) on PATH")
    exe = work / "simulate_c"
    subprocess.run([gcc, "-O2", "-o", str(exe), str(ROOT / "bench/c_reference/simulate.c"), "-lm"], check=True)
    return exe


def c_command(exe: Path, scene: Scene, duration: float, gt_every: int, out: Path, seed: int = 1,
              mode: str = "exact") -> list[str]:
    """The C reference's command line for ``scene`` (``mode``: ``exact`` or ``markov``)."""
    f, ls = scene.friction, scene.landscape
    if f.law != "log" or scene.drive.profile != "constant" or f.static_excess != 0.0:
        raise ValueError(f"the C reference knows the log law without static excess at constant drive only "
                         f"({scene.name})")
    if mode == "exact" and (scene.integrator.scheme != "rk4" or scene.encoder.rate != scene.output.rate):
        raise ValueError(f"the exact C reference steps rk4 and samples the encoder at the output rate ({scene.name})")
    return [str(exe), repr(duration), repr(scene.integrator.dt), repr(scene.spring.kappa), repr(scene.plate.inertia),
            repr(scene.drive.omega), repr(f.tau0), repr(f.gamma), repr(f.omega0), ls.law, repr(ls.D), repr(ls.a),
            repr(ls.shape), repr(scene.output.rate), str(gt_every), repr(scene.encoder.rate),
            repr(scene.encoder.resolution), str(seed), str(out / "gt.bin"), str(out / "enc.bin"), mode]


C_MODES = ("exact", "markov")


def end_to_end(exe: Path, name: str, duration: float, repeat: int, work: Path) -> dict[str, float]:
    scene = load_scene(name)
    gt_every = round(scene.output.rate / RECORD_DEFAULT.ground_truth_rate) if RECORD_DEFAULT.ground_truth_rate else 1
    best = {f"{who}_{what}": float("inf") for who in ("py", *C_MODES) for what in ("wall", "cpu")}
    for k in range(repeat):
        for mode in C_MODES:
            cdir = work / f"c_{name}_{mode}_{k}"
            cdir.mkdir()
            wall, cpu, out = _timed(c_command(exe, scene, duration, gt_every, cdir, mode=mode))
            fields = out.split()
            best[f"{mode}_wall"], best[f"{mode}_cpu"] = min(best[f"{mode}_wall"], wall), min(best[f"{mode}_cpu"], cpu)
            best[f"{mode}_bytes"] = float(fields[4])
            best[f"{mode}_stuck"] = float(fields[1])
            shutil.rmtree(cdir)
        bag = work / f"py_{name}_{k}"
        wall, cpu, _ = _timed([sys.executable, "-m", "shear_cell", "simulate", name, "--duration", repr(duration),
                               "--seed", "1", "--out", str(bag), "--no-progress"])
        best["py_wall"], best["py_cpu"] = min(best["py_wall"], wall), min(best["py_cpu"], cpu)
        best["py_bytes"] = float(sum(p.stat().st_size for p in bag.iterdir()))
        shutil.rmtree(bag)
    # where the time goes, in process (imports and JIT warm-up excluded)
    warm = work / "warm"
    simulate_to_bag(scene, 1, min(duration, 5.0), warm, progress=False, record=RECORD_DEFAULT)
    shutil.rmtree(warm)
    res = simulate_to_bag(scene, 1, duration, work / "split", progress=False, record=RECORD_DEFAULT)
    shutil.rmtree(work / "split")
    best.update({f"t_{k}": v for k, v in res.times.items()})
    best["in_process"] = res.wall_time
    best["stuck"] = res.stuck_fraction
    return best


CHOICES: tuple[tuple[str, Recording, str], ...] = (
    ("default: encoder + ground truth at 100 Hz (zstd)", RECORD_DEFAULT, "mcap"),
    ("encoder only (a lab bag)", Recording(groups=("encoder",)), "mcap"),
    ("encoder + ground truth at 1 kHz", Recording(groups=("encoder", "ground_truth")), "mcap"),
    ("everything at 1 kHz (zstd)", RECORD_ALL, "mcap"),
    ("everything at 1 kHz (lz4)", Recording(compression="lz4"), "mcap"),
    ("everything at 1 kHz (no compression)", Recording(compression="none"), "mcap"),
    ("default recording, sqlite3", RECORD_DEFAULT, "sqlite3"),
)


def sizes(duration: float, work: Path, choices: tuple[tuple[str, Recording, str], ...]
          ) -> list[tuple[str, float, float]]:
    """(choice, kB per simulated second, wall ms per simulated second) on the paper scene."""
    scene = load_scene("paper")
    rows = []
    for label, rec, storage in choices:
        bag = work / "size"
        res = simulate_to_bag(scene, 1, duration, bag, storage=storage, progress=False, record=rec)
        rows.append((label, res.bag_bytes / duration / 1e3, res.wall_time / duration * 1e3))
        shutil.rmtree(bag)
    return rows


def main() -> int:
    args = benchlib.parser(__doc__).parse_args()
    duration = 5.0 if args.smoke else 2000.0
    repeat = 1 if args.smoke else 2
    size_duration = 5.0 if args.smoke else 1000.0
    with tempfile.TemporaryDirectory(prefix="bench_simulate_") as tmp:
        work = Path(tmp)
        exe = compile_reference(work)
        results = {name: end_to_end(exe, name, duration, repeat, work) for name in SCENES[:1 if args.smoke else None]}
        size_rows = sizes(size_duration, work, CHOICES[:2] if args.smoke else CHOICES)
    rows = []
    targets = []
    for name, r in results.items():
        ratio = r["exact_wall"] / r["py_wall"]
        ratio_cpu = r["exact_cpu"] / r["py_cpu"]
        split = ", ".join(f"{k[2:]} {r[k]:.3g} s" for k in ("t_simulate", "t_encoder", "t_encode", "t_write") if k in r)
        rows.append((name, duration, r["exact_wall"], r["exact_cpu"], r["markov_wall"], r["markov_cpu"], r["py_wall"],
                     r["py_cpu"], ratio, ratio_cpu, r["markov_wall"] / r["py_wall"], r["markov_cpu"] / r["py_cpu"],
                     r["in_process"], split))
        targets.append(benchlib.Target(
            11, 1, f"`shear-cell simulate {name}` end to end vs the C compute + I/O limit (exact landscape)",
            ">= 0.25x", f"{ratio:.3g}x (wall; CPU {ratio_cpu:.3g}x)", None if args.smoke else ratio >= 0.25,
            f"{duration:g} s simulated; against the markov C loop (a different model, lower bound) "
            f"{r['markov_wall'] / r['py_wall']:.3g}x wall, {r['markov_cpu'] / r['py_cpu']:.3g}x CPU; "
            f"in process: {split}"))
    default_kbs = size_rows[0][1]
    targets.append(benchlib.Target(11, 2, "default `simulate` recording, bytes per simulated second (paper)",
                                   "<= 50 kB/s", f"{default_kbs:.3g} kB/s", None if args.smoke else default_kbs <= 50,
                                   f"{size_duration:g} s of paper, MCAP zstd chunks"))
    intro = ("`shear-cell simulate SCENE --duration D --seed 1` (a fresh process, default recording: encoder at "
             "1 kHz, ground truth at 100 Hz, zstd MCAP) against `bench/c_reference/simulate.c` writing the same "
             "samples as raw binary, in two landscape modes: **exact** (the same model and algorithm as the "
             "simulator: the exact quenched landscape at every rk4 stage, closed-form sticks, located stops; "
             "it reproduces the Simulator's samples, test/test_c_reference_landscape.py) -- the limit of target 1 "
             "-- and **markov** (a different model: one forward Markov draw of tau_s per fixed step, held for the "
             "four stages, sticks stepped; a lower bound on the cost, not the same computation). Best of the "
             "alternating repeats (wall s, and CPU s of the process: the machine is shared). \"split\": the same "
             "run in process after a warm-up (simulator / encoder model / CDR encoding / writing, wall s; the "
             "MCAP writer thread compresses on a second core).")
    sizes_intro = (f"Bag size per recording choice (`paper`, {size_duration:g} s simulated, seed 1; the scene's "
                   "1 kHz ground truth and encoder):")
    body = "\n\n".join([
        intro,
        benchlib.md_table(["scene", "simulated s", "C exact wall", "C exact cpu", "C markov wall", "C markov cpu",
                           "simulate wall", "simulate cpu", "speed vs C exact (wall)", "(cpu)",
                           "vs C markov (wall)", "(cpu)", "in process", "split"], rows),
        sizes_intro,
        benchlib.md_table(["recording", "kB per simulated s", "wall ms per simulated s"], size_rows),
    ])
    benchlib.write_section(args.report, __file__, "simulate end to end, and bag sizes", body, targets=targets)
    for line in body.splitlines():
        print(line)
    return 0


if __name__ == "__main__":
    os.environ.setdefault("PYTHONHASHSEED", "0")
    raise SystemExit(main())
