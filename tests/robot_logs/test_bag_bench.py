"""The benchmark module runs end to end (its figures go to docs/own_robot.md; nothing here is timed)."""

from __future__ import annotations

import pytest


@pytest.mark.slow  # writes two 640 x 480 bags of ~170 MB
def test_the_bench_reads_its_bags_into_episodes(tmp_path):
    from unilm_nav.engine.robot_logs.bench import CASES, run

    rows = run(repeats=1, storages=("mcap",), workdir=str(tmp_path))
    assert [row["case"] for row in rows] == list(CASES)
    assert all(row["storage"] == "mcap" and row["messages"] == 1215 and row["bag_mb"] > 100 for row in rows)
    assert all(row["read_best_s"] > 0 and row["write_median_s"] > 0 for row in rows)
    assert (tmp_path / "episode" / "episode.json").is_file()
