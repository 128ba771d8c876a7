"""The main job (`shear-cell demo`, what `scripts/main.sh` runs), reduced: the real node graph and a
long offline record, analysed, in one results.json and one report.

Slow (about a minute): it starts the six node processes, records a bag and analyses two records,
which is what the README's main command does; the durations are cut to the least that still has slip
events on the graph and enough correlation angles offline (`landscape.a = 20`: phi_c = 0.05 rad).
"""
from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from html import unescape
from pathlib import Path

import pytest

from shear_cell.cli.demo import window_for

ROOT = Path(__file__).resolve().parents[1]


def test_window_keeps_the_smoothing_time() -> None:
    # 51 samples at 1 kHz (the torque_estimator default) = 51 ms; odd, at least 5 samples
    assert [window_for(r) for r in (1000.0, 200.0, 100.0, 20.0)] == [51, 11, 5, 5]


@pytest.mark.slow
def test_reduced_demo_runs_end_to_end(tmp_path: Path) -> None:
    out = tmp_path / "demo"
    env = dict(os.environ, PYTHONPATH=f"{ROOT}{os.pathsep}{os.environ.get('PYTHONPATH', '')}")
    proc = subprocess.run(
        [sys.executable, "-m", "shear_cell", "demo", "--duration", "80", "--long-duration", "1500",
         "--long-rate", "100", "--set", "landscape.a=20", "--progress-interval", "2", "--out", str(out)],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=600, check=False)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert "Traceback" not in proc.stderr, proc.stderr
    data = json.loads((out / "report" / "results.json").read_text())
    graph, long = data["records"]["graph"], data["records"]["long"]

    # the short graph record (80 s: 0.1 rad, a few correlation angles): landscape statistics not resolved
    for key in ("autocorrelation.phi_c", "torque.gamma_shape", "stochastic_torque.D"):
        v = graph[f"validity.{key}"]
        assert v["resolved"] is False and v["code"] and v["reason"], (key, v)
        assert graph[key] is None
    # the long record (1500 s = 7.5 rad = 150 correlation angles at a = 20): resolved, near the scene's 1/a
    v = long["validity.autocorrelation.phi_c"]
    assert v["resolved"] is True, v
    assert long["record.correlation_angles"] > 10 * graph["record.correlation_angles"]
    assert long["analysis.rate"] == 100.0 and graph["analysis.rate"] == 1000.0
    assert long["scene.landscape.a"] == graph["scene.landscape.a"] == 20.0
    assert long["velocity.mean"] == pytest.approx(0.005, rel=0.05)     # <phi'> = omega_D on the long record

    # the live statistics agree with the offline ones on the same bag: same events, same estimate
    (table,) = data["demo"]["tables"]["graph"]
    rows = {r["what"].split(" (")[0]: r for r in table["rows"]}
    live, offline = map(int, re.findall(r"(\d+) live, (\d+) offline", rows["slip events"]["compared"])[0])
    assert live == offline
    dtau = float(re.search(r"max \|difference\| ([-+.\de]+) N m", rows["torque estimate tau"]["agreement"])[1])
    assert dtau < 1e-9

    # which numbers each record supports, on stdout and in the report
    assert "Landscape and correlation statistics: none resolved" in proc.stdout
    assert re.search(r"demo: node graph: \d+ s", proc.stdout)               # a progress line every 2 s
    text = (out / "report" / "report.html").read_text(encoding="utf-8")
    html = unescape(text)
    assert "Record 1: the ROS 2 node graph" in html and "Record 2: a long offline record" in html
    for name in re.findall(r"href='([^']*)'", text):
        assert (out / "report" / name).is_file(), name
    assert "Estimates vs the scene's truth" in html and "Live statistics vs offline" in html
