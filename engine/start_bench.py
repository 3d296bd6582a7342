"""``python -m unilm_nav.engine.start_bench``: how long the quick commands take to start and finish.

Each of ``unilm-nav --help``, ``--version``, ``parse`` (one answer on stdin) and ``run`` on the
replay backend (a synthetic episode, recorded answers, ``--no-picture``) runs ``--repeats`` times,
each in a fresh Python process, the way a user's shell starts it. The wall time is measured around
the whole process (interpreter start included); the process itself records, when it exits, which
heavy packages it imported (``torch``, ``transformers``, ``mujoco``, ``jsonargparse``), since an
import of one of them is what makes a start slow. The report is a markdown table with the machine's
load average before and after, so a figure is read against how busy the machine was; the figures
belong in docs/start_time.md with the command that made them, not in code.

Why a benchmark and not a timed test: wall time on a shared machine varies with its load, so a
test asserting ``< 2 s`` would fail for reasons that are not ours; the report says the time and the
load together, and the imports (which do not vary) are the part a test can check.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

HEAVY = ("torch", "transformers", "mujoco", "jsonargparse")
# Runs the console script's main() in this fresh process and writes, at exit, which HEAVY packages
# ended up in sys.modules (atexit runs after argparse's sys.exit for --help and --version too).
_WRAPPER = """
import atexit, json, os, sys
def _report():
    with open(os.environ["UNILM_NAV_START_BENCH_REPORT"], "w") as f:
        json.dump(sorted(m for m in {heavy!r} if m in sys.modules), f)
atexit.register(_report)
from unilm_nav.engine.cli import main
sys.exit(main(sys.argv[1:]))
"""
TARGET_S = 2.0  # issue 29: --help, --version, parse and a replay run start in 2 s or less


@dataclass(frozen=True)
class Case:
    """One command: its name in the table, its arguments after ``unilm-nav`` and its stdin."""

    name: str
    argv: tuple[str, ...]
    stdin: bytes = b""


@dataclass(frozen=True)
class Timing:
    name: str
    runs: int
    median_s: float
    min_s: float
    imported: tuple[str, ...]  # the HEAVY packages any of its runs imported
    exit_codes: tuple[int, ...]


def replay_inputs(folder: Path) -> tuple[Path, Path]:
    """A synthetic episode (closed-form geometry) and the recorded answers a replay run reads."""
    from unilm_nav.engine.episode import save_episode
    from unilm_nav.engine.synthetic_episode import make_episode

    episode = save_episode(make_episode("stretch", "pick"), folder / "episode")
    pose = {"x": 0.5, "y": 0.8, "theta": 0.3, "arm_reach": 0.4, "arm_lift": 0.9}
    rows = [
        {"_meta": {"grammar": "qwen3-vl", "arch": "qwen3_vl"}},
        {"stage": "view_selection", "text": '{"ID": 3}'},
        {"stage": "affordance", "text": '[{"point_2d": [250, 750], "label": "cup"}]'},
        {"stage": "base_pose", "text": json.dumps(pose)},
    ]
    answers = folder / "answers.jsonl"
    answers.write_text("".join(json.dumps(row) + "\n" for row in rows), encoding="utf-8")
    return Path(episode), answers


def cases(folder: Path) -> list[Case]:
    episode, answers = replay_inputs(folder)
    parse = ("parse", "--format", "qwen3-vl", "--width", "480", "--height", "640")
    run = ("run", str(episode), "--backend", "replay", "--answers", str(answers), "--no-picture", "--quiet")
    return [
        Case("unilm-nav --help", ("--help",)),
        Case("unilm-nav --version", ("--version",)),
        Case("unilm-nav parse", parse, b'[{"point_2d": [512, 300]}]'),
        Case("unilm-nav run (replay)", (*run, "--out", str(folder / "run"))),
    ]


def time_case(case: Case, repeats: int, folder: Path) -> Timing:
    """``case`` run ``repeats`` times, each in a new interpreter (``sys.executable``)."""
    seconds, imported, codes = [], set(), []
    report = folder / "imports.json"
    env = dict(os.environ, UNILM_NAV_START_BENCH_REPORT=str(report), HF_HUB_OFFLINE="1")
    code = _WRAPPER.format(heavy=HEAVY)
    for _ in range(repeats):
        report.unlink(missing_ok=True)
        tic = time.perf_counter()
        done = subprocess.run(
            [sys.executable, "-c", code, *case.argv],
            input=case.stdin,
            capture_output=True,
            env=env,
            timeout=600,
        )
        seconds.append(time.perf_counter() - tic)
        codes.append(done.returncode)
        if report.exists():
            imported.update(json.loads(report.read_text()))
    return Timing(
        case.name, repeats, statistics.median(seconds), min(seconds), tuple(sorted(imported)), tuple(codes)
    )


def load_average() -> str:
    try:
        return ", ".join(f"{value:.2f}" for value in os.getloadavg())
    except OSError:  # no load average on this platform
        return "unknown"


def markdown_report(timings: list[Timing], repeats: int, load_before: str, load_after: str) -> str:
    lines = [
        f"`python -m unilm_nav.engine.start_bench --repeats {repeats}` on {platform.node() or 'this machine'}: "
        f"Python {platform.python_version()}, {os.cpu_count()} CPUs; load average (1, 5, 15 min) "
        f"{load_before} before, {load_after} after.",
        "",
        "| command | runs | median s | min s | ≤ 2 s (median) | imported | exit |",
        "|---|---|---|---|---|---|---|",
    ]
    for t in timings:
        within = "yes" if t.median_s <= TARGET_S else "no"
        imported = ", ".join(t.imported) if t.imported else "none of " + ", ".join(HEAVY)
        codes = ", ".join(str(c) for c in sorted(set(t.exit_codes)))
        lines.append(
            f"| {t.name} | {t.runs} | {t.median_s:.2f} | {t.min_s:.2f} | {within} | {imported} | {codes} |"
        )
    return "\n".join(lines) + "\n"


def run(repeats: int = 5, out: str | None = None) -> str:
    """Time every case; return (and write to ``out``, if given) the markdown report."""
    load_before = load_average()
    with tempfile.TemporaryDirectory(prefix="unilm-nav-start-bench-") as tmp:
        folder = Path(tmp)
        timings = [time_case(case, repeats, folder) for case in cases(folder)]
    report = markdown_report(timings, repeats, load_before, load_average())
    if out:
        Path(out).write_text(report, encoding="utf-8")
    return report


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m unilm_nav.engine.start_bench", description=__doc__.split("\n")[0]
    )
    parser.add_argument("--repeats", type=int, default=5, help="fresh processes per command (default 5)")
    parser.add_argument("--out", help="also write the markdown report here")
    args = parser.parse_args(argv)
    if args.repeats < 1:
        parser.error(f"--repeats must be 1 or more, got {args.repeats}")
    print(run(args.repeats, args.out), end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
