"""``python -m unilm_nav.engine.start_bench`` runs each quick command in fresh processes and reports a
table; checked for its structure and for what does not vary with load (exit codes, imports), never
for its times (a benchmark, not a timed test: docs/start_time.md)."""

from __future__ import annotations

import os
import re
import subprocess
import sys


def test_one_repeat_reports_every_command_with_its_times_imports_and_exit(tmp_path):
    out = tmp_path / "start.md"
    done = subprocess.run(
        [sys.executable, "-m", "unilm_nav.engine.start_bench", "--repeats", "1", "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=900,
        env=dict(os.environ, HF_HUB_OFFLINE="1"),
    )
    assert done.returncode == 0, done.stderr
    report = out.read_text()
    assert done.stdout == report
    lines = report.splitlines()
    assert lines[0].startswith("`python -m unilm_nav.engine.start_bench --repeats 1` on ")
    assert re.search(r"load average \(1, 5, 15 min\) .* before, .* after\.$", lines[0])
    assert lines[2] == "| command | runs | median s | min s | ≤ 2 s (median) | imported | exit |"
    rows = {}
    for line in lines[4:]:
        cells = [c.strip() for c in line.strip("|").split("|")]
        assert len(cells) == 7, line
        rows[cells[0]] = cells
    assert list(rows) == [
        "unilm-nav --help",
        "unilm-nav --version",
        "unilm-nav parse",
        "unilm-nav run (replay)",
    ]
    for name, (_, runs, median, minimum, within, imported, codes) in rows.items():
        assert runs == "1" and codes == "0", (name, codes)
        assert float(median) >= float(minimum) > 0 and within in ("yes", "no")
    for name in ("unilm-nav --help", "unilm-nav --version", "unilm-nav parse"):
        assert rows[name][5] == "none of torch, transformers, mujoco, jsonargparse", rows[name]
