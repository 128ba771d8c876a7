"""Helpers for the ``bench/run`` protocol (see bench/README.md, "How to add a benchmark").

A benchmark script ``bench/bench_X.py`` (or one named in ``bench/run``'s
order) that declares ``BENCH_PROTOCOL = 1`` at module level is run as
``python bench/bench_X.py [--smoke] --report DIR``. It writes the section
``DIR/bench_X.md`` (what was measured, a table, the command to rerun it),
its figures (PNG) into ``DIR``, and optionally the targets it measures
(``DIR/bench_X.targets.json``, collected into the report's targets table).

This module only formats; it never measures. Import it from a script in
bench/ (the script's directory is on ``sys.path``)::

    import benchlib
    args = benchlib.parser(__doc__).parse_args()
    ...
    benchlib.write_section(args.report, __file__, "Title", body, targets=[...])
"""
from __future__ import annotations

import argparse
import json
import math
import resource
import shlex
import sys
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class Target:
    """One numbered target of an issue, as measured by a benchmark.

    Attributes
    ----------
    issue : int
        Issue number (e.g. 11).
    number : int
        Target number within the issue.
    what : str
        The target in words, e.g. ``"stick phases O(1): one day at 1e-5 rad/s"``.
    goal : str
        The threshold, e.g. ``"< 1 s of compute"``.
    measured : str
        The measured value with units, e.g. ``"0.31 s"``.
    met : bool or None
        True / False, or None when the run could not decide (e.g. smoke sizes).
    note : str
        The measured cause of a shortfall, or how it was measured.
    """

    issue: int
    number: int
    what: str
    goal: str
    measured: str
    met: bool | None
    note: str = ""


def parser(doc: str | None) -> argparse.ArgumentParser:
    """An argument parser with the protocol's ``--smoke`` and ``--report DIR``."""
    first = (doc or "").strip().splitlines()
    ap = argparse.ArgumentParser(description=first[0] if first else None)
    add_report_args(ap)
    return ap


def add_report_args(ap: argparse.ArgumentParser) -> None:
    """Add ``--smoke`` (a few seconds, tiny sizes) and ``--report DIR`` to ``ap``."""
    ap.add_argument("--smoke", action="store_true",
                    help="tiny sizes: checks that the benchmark runs (seconds), numbers not meaningful")
    ap.add_argument("--report", type=Path, default=None, metavar="DIR",
                    help="write the report section (DIR/<script>.md) and figures into DIR")


def rerun_command(script: str | Path, extra: Sequence[str] = ()) -> str:
    """The shell command that reruns ``script`` from the repository root."""
    rel = Path(script).resolve().relative_to(ROOT)
    return " ".join(shlex.quote(a) for a in ["python", str(rel), *extra])


def fmt(x: Any, digits: int = 3) -> str:
    """Compact number formatting for tables (``nan`` -> ``—``)."""
    if isinstance(x, bool) or x is None:
        return {True: "yes", False: "no", None: "—"}[x]
    if isinstance(x, int):
        return str(x)
    if isinstance(x, float):
        if not math.isfinite(x):
            return "—"
        if x == 0.0:
            return "0"
        if 1e-3 <= abs(x) < 1e5:
            return f"{x:.{digits}g}"
        return f"{x:.{max(digits - 1, 1)}e}"
    return str(x)


def md_table(header: Sequence[str], rows: Iterable[Sequence[Any]], digits: int = 3) -> str:
    """A GitHub markdown table; floats through :func:`fmt`."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for row in rows:
        lines.append("| " + " | ".join(fmt(c, digits) for c in row) + " |")
    return "\n".join(lines)


def save_figure(fig: Any, report: Path | None, filename: str, alt: str) -> str:
    """Save a matplotlib figure as ``report/filename`` (PNG); return its markdown link."""
    if report is None:
        return ""
    report.mkdir(parents=True, exist_ok=True)
    fig.savefig(report / filename, dpi=90)
    return f"![{alt}]({filename})"


def _portable(args: Sequence[str]) -> list[str]:
    """``args`` with every absolute path outside the repository replaced by a placeholder (``PATH``).

    The rerun command goes into a committed report: no machine path in it.
    """
    def one(value: str) -> str:
        if not value.startswith("/"):
            return value
        try:
            return str(Path(value).resolve().relative_to(ROOT))
        except ValueError:
            return "PATH"

    out = []
    for a in args:
        if a.startswith("--") and "=" in a:
            key, _, value = a.partition("=")
            out.append(f"{key}={one(value)}")
        else:
            out.append(one(a))
    return out


def write_section(report: Path | None, script: str | Path, title: str, body: str, *,
                  command: str | None = None, targets: Sequence[Target] = ()) -> Path | None:
    """Write ``report/<script stem>.md`` (and the targets JSON); no-op without ``--report``.

    The section starts with ``## title``; ``body`` is markdown; the command
    that reruns the benchmark (default: the script with this run's
    arguments) closes it.
    """
    if report is None:
        return None
    report.mkdir(parents=True, exist_ok=True)
    stem = Path(script).stem
    if command is None:
        args = list(sys.argv[1:])
        if "--report" in args:
            i = args.index("--report")
            del args[i:i + 2]
        command = rerun_command(script, [*_portable(args), "--report", "DIR"])
    text = f"## {title}\n\n{body.strip()}\n\nRerun: `{command}`\n"
    path = report / f"{stem}.md"
    path.write_text(text, encoding="utf8")
    tpath = report / f"{stem}.targets.json"
    if targets:
        tpath.write_text(json.dumps([asdict(t) for t in targets], indent=1), encoding="utf8")
    elif tpath.exists():
        tpath.unlink()
    return path


def node_pids(parent: int, names: Sequence[str]) -> dict[str, int]:
    """Processes whose parent is ``parent`` (e.g. a bringup) running one of the node executables ``names``.

    Returns node name -> pid, from ``/proc`` (Linux): the executable is
    recognised in the first three words of the command line, by its base
    name or the last component of a dotted module path.
    """
    out: dict[str, int] = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            if int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1]) != parent:
                continue
            words = [w.decode(errors="replace") for w in (entry / "cmdline").read_bytes().split(b"\0") if w]
        except (OSError, ValueError, IndexError):
            continue
        for word in words[:3]:
            name = word.rsplit("/", 1)[-1].rsplit(".", 1)[-1]
            if name in names:
                out[name] = int(entry.name)
                break
    return out


def _status_mb(pid: int | str, key: str) -> float | None:
    """Field ``key`` (kB) of /proc/PID/status in MB (2**20 bytes); None when the process or the field is gone."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith(key + ":"):
                return int(line.split()[1]) / 1024.0
    except (OSError, ValueError):
        return None
    return None


def rss_mb(pid: int) -> float | None:
    """Resident memory (VmRSS) of a process in MB (2**20 bytes); None when it is gone."""
    return _status_mb(pid, "VmRSS")


def peak_rss_mb() -> float:
    """Peak resident memory of this process image in MB: ``VmHWM`` where /proc has it, else ``ru_maxrss``.

    ``ru_maxrss`` survives exec: a spawned child (fork, then exec) reports at
    least the parent's resident memory at the fork.
    """
    peak = _status_mb("self", "VmHWM")
    if peak is not None:
        return peak
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
