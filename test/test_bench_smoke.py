"""bench/run: the protocol (missing and failing scripts tolerated) and CI's smoke run of every benchmark."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
RUN = ROOT / "bench" / "run"

OK_SCRIPT = '''"""A benchmark that works."""
import sys
from pathlib import Path
sys.path.insert(0, str(Path(__file__).resolve().parent))
import benchlib

BENCH_PROTOCOL = 1
args = benchlib.parser(__doc__).parse_args()
import matplotlib.pyplot as plt
fig, ax = plt.subplots()
ax.plot([1, 2], [3, 4])
link = benchlib.save_figure(fig, args.report, "okfig.png", "a line")
body = benchlib.md_table(["n", "x"], [[1, 0.5], [2, float("nan")]]) + "\\n\\n" + link
t = benchlib.Target(11, 3, "stick phases", "< 1 s", "0.2 s", True, "smoke" if args.smoke else "")
benchlib.write_section(args.report, __file__, "It works", body, targets=[t])
'''
FAIL_SCRIPT = '''"""A benchmark that fails."""
import sys
BENCH_PROTOCOL = 1
print("something broke here", file=sys.stderr)
sys.exit(3)
'''
OLD_SCRIPT = '''"""A benchmark not on the protocol yet (must not be run)."""
raise SystemExit("ran although it does not declare the protocol")
'''


def _env() -> dict[str, str]:
    return {**os.environ, "MPLBACKEND": "Agg"}


@pytest.fixture
def fake_tree(tmp_path: Path) -> Path:
    """A copy of bench/run and benchlib with one working, one failing and one old-style script."""
    bench = tmp_path / "bench"
    bench.mkdir()
    shutil.copy(RUN, bench / "run")
    shutil.copy(ROOT / "bench" / "benchlib.py", bench / "benchlib.py")
    (bench / "bench_ok.py").write_text(OK_SCRIPT)
    (bench / "bench_fail.py").write_text(FAIL_SCRIPT)
    (bench / "bench_old.py").write_text(OLD_SCRIPT)
    return tmp_path


def test_protocol_tolerates_missing_failing_and_old_scripts(fake_tree: Path) -> None:
    out = fake_tree / "out"
    proc = subprocess.run([sys.executable, str(fake_tree / "bench" / "run"), "--smoke", "--out", str(out)],
                          capture_output=True, text=True, env=_env(), timeout=120, check=False)
    assert proc.returncode == 1, proc.stdout + proc.stderr  # --smoke: a failing script fails the run
    report = (out / "REPORT.md").read_text()
    # machine header
    for key in ("| cpu |", "| cores |", "| python |", "| numpy |", "| numba |", "| date |"):
        assert key in report
    # the working section, its figure linked relative to REPORT.md, its table and its target
    assert "## It works" in report and "](report/okfig.png)" in report and (out / "report" / "okfig.png").is_file()
    assert "| 2 | — |" in report
    assert "| 3 | stick phases | < 1 s | 0.2 s | **met** | bench_ok |" in report
    # the failing script: reported with its reason and stderr; missing and old-style ones listed
    assert "## bench_fail\n\n**Failed** (exit code 3)" in report and "something broke here" in report
    assert "`bench/work_precision.py` does not exist yet" in report
    assert "`bench/bench_old.py` does not declare `BENCH_PROTOCOL = 1`" in report
    assert "ran although" not in report
    # sections in the fixed order, then the others alphabetically
    assert report.index("## work_precision") < report.index("## bench_fail") < report.index("## It works")
    # without --smoke a failure is reported but the exit status is 0; --only keeps the other sections
    full = fake_tree / "full"
    proc = subprocess.run([sys.executable, str(fake_tree / "bench" / "run"), "--out", str(full)],
                          capture_output=True, text=True, env=_env(), timeout=120, check=False)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    (fake_tree / "bench" / "bench_ok.py").write_text(OK_SCRIPT.replace("It works", "It still works"))
    proc = subprocess.run([sys.executable, str(fake_tree / "bench" / "run"), "--out", str(full), "--only", "fail"],
                          capture_output=True, text=True, env=_env(), timeout=120, check=False)
    assert proc.returncode == 0
    report = (full / "REPORT.md").read_text()
    assert "## It works" in report and "It still works" not in report and "**Failed** (exit code 3)" in report
    runs = json.loads((full / "report" / "_runs.json").read_text())
    assert runs["bench_ok"]["status"] == "ok" and runs["bench_fail"]["status"] == "failed"
    # a script that exists but was not run for this report is said to be so (not "does not exist")
    part = fake_tree / "part"
    proc = subprocess.run([sys.executable, str(fake_tree / "bench" / "run"), "--out", str(part), "--only", "fail"],
                          capture_output=True, text=True, env=_env(), timeout=120, check=False)
    assert "## bench_ok\n\nNot run for this report (`bench/run --only bench_ok` adds it)" in \
        (part / "REPORT.md").read_text()
    bad = subprocess.run([sys.executable, str(fake_tree / "bench" / "run"), "--only", "nosuch"],
                         capture_output=True, text=True, env=_env(), timeout=60, check=False)
    assert bad.returncode == 2 and "unknown benchmark" in bad.stderr


def test_bench_run_smoke(tmp_path: Path) -> None:
    """CI's smoke run: every benchmark on the protocol runs at tiny sizes and writes its section.

    The timeouts only catch a hung benchmark: they are wall-clock limits, and
    on a shared machine under a load of 10-20 a smoke run that needs ~18 s of
    CPU (bench_calibration) takes over two minutes of wall time.
    """
    proc = subprocess.run([sys.executable, str(RUN), "--smoke", "--out", str(tmp_path), "--timeout", "400"],
                          capture_output=True, text=True, env=_env(), timeout=1800, check=False, cwd=ROOT)
    report = (tmp_path / "REPORT.md").read_text() if (tmp_path / "REPORT.md").is_file() else ""
    assert proc.returncode == 0, proc.stdout + proc.stderr + report[-3000:]
    runs = json.loads((tmp_path / "report" / "_runs.json").read_text())
    ran = [n for n, r in runs.items() if r["status"] == "ok"]
    # every committed benchmark script is on the protocol and ran (a typo in BENCH_PROTOCOL silently skips it)
    scripts = {p.stem for p in (ROOT / "bench").glob("*.py")
               if p.stem.startswith("bench_") or p.stem == "work_precision"}
    assert scripts <= set(ran), {n: runs.get(n, {}).get("status", "not listed") for n in scripts - set(ran)}
    for name in ran:
        assert (tmp_path / "report" / f"{name}.md").read_text().startswith("## ")
        assert "Rerun: `python bench/" in report


def test_rerun_commands_carry_no_machine_path() -> None:
    """The rerun line of a committed section names paths in the repository relatively, others as PATH."""
    sys.path.insert(0, str(ROOT / "bench"))
    try:
        import benchlib
    finally:
        sys.path.remove(str(ROOT / "bench"))
    args = ["--out", "/tmp/x/y", f"--json={ROOT}/bench/out/a.json", "--seeds", "200", f"{ROOT}/bench/out/z"]
    assert benchlib._portable(args) == ["--out", "PATH", "--json=bench/out/a.json", "--seeds", "200", "bench/out/z"]
