"""``unilm-nav eval --shard i/n`` and ``eval merge``: shards of smoke episodes merged equal one run over
the same episodes (metrics.json, report.md, predictions), on two baselines and on the replay backend
through the real pipeline; shards that are not one run are refused by name."""

from __future__ import annotations

import json
import shutil

import pytest
from unilm_nav.engine.cli import main
from unilm_nav.eval.merge import MergeError, merge_runs

SCALE = "0.5"
EPISODES = "3"  # odd: shard 0/2 owns episodes 0 and 2, shard 1/2 episode 1


def _eval(out, *extra) -> None:
    code = main(
        [
            "eval",
            "--split",
            "smoke",
            "--episodes",
            EPISODES,
            "--image-scale",
            SCALE,
            "--batch",
            "2",
            "--no-progress",
            "--out",
            str(out),
            *extra,
        ]
    )
    assert code == 0


def _rows(folder) -> list[dict]:
    """predictions.jsonl without what measures time (latencies, seconds), which no two runs share."""
    rows = []
    for line in (folder / "predictions.jsonl").read_text().splitlines():
        row = json.loads(line)
        row.pop("stage_latency_s")
        row["details"].pop("seconds")
        for leg in row["legs"]:
            for key in [k for k in leg if "latency" in k]:
                leg.pop(key)
        rows.append(row)
    return rows


def _metrics(folder) -> dict:
    metrics = json.loads((folder / "metrics.json").read_text())
    metrics.pop("latency_s", None)  # wall time of the batched calls
    return metrics


def _one_and_merged(root, *method) -> tuple:
    _eval(root / "one", *method)
    _eval(root / "s0", *method, "--shard", "0/2")
    _eval(root / "s1", *method, "--shard", "1/2")
    assert main(["eval", "merge", str(root / "s1"), str(root / "s0"), "--out", str(root / "merged")]) == 0
    return root / "one", root / "merged"


@pytest.fixture(scope="module")
def oracle_shards(tmp_path_factory):
    return _one_and_merged(tmp_path_factory.mktemp("oracle"), "--baseline", "oracle")


@pytest.mark.parametrize("baseline", ["oracle", "heuristic"])
def test_two_shards_merged_equal_one_run(baseline, oracle_shards, tmp_path_factory):
    one, merged = (
        oracle_shards
        if baseline == "oracle"
        else _one_and_merged(tmp_path_factory.mktemp(baseline), "--baseline", baseline)
    )
    shard0 = [row["key"] for row in _rows(one.parent / "s0")]
    shard1 = [row["key"] for row in _rows(one.parent / "s1")]
    keys = [row["key"] for row in _rows(one)]
    assert len(keys) == 3 and shard0 == [keys[0], keys[2]] and shard1 == [keys[1]]  # episode k -> shard k % 2
    assert _metrics(merged) == _metrics(one)
    assert _rows(merged) == _rows(one)  # the same rows, in the split's order
    # no latencies for a baseline: the report is the single run's, byte for byte
    assert (merged / "report.md").read_text() == (one / "report.md").read_text()
    assert (
        json.loads((merged / "config.json").read_text())["resolved"]
        == json.loads((one / "config.json").read_text())["resolved"]
    )
    assert json.loads((one.parent / "s1" / "config.json").read_text())["resolved"]["shard"] == [1, 2]
    if baseline == "heuristic":  # its failures have cards; the merged gallery finds them
        assert sorted(p.name for p in (merged / "cards").iterdir()) == sorted(
            p.name for p in (one / "cards").iterdir()
        )
        assert (merged / "failure_gallery.png").exists()


def test_replay_shards_merged_equal_one_run(tmp_path):
    """The pipeline on label answers (replay backend): shards and merge keep every stage's outcome."""
    from unilm_nav.eval.answers import write_answers
    from unilm_nav.eval.episodes import EpisodeSettings
    from unilm_nav.eval.splits import get_split, stratified_subset

    answers = write_answers(
        tmp_path / "answers.jsonl",
        stratified_subset(get_split("smoke"), int(EPISODES)),
        EpisodeSettings(image_scale=float(SCALE)),
    )
    one, merged = _one_and_merged(tmp_path, "--backend", "replay", "--answers", str(answers))
    assert _metrics(one)["method"] == "default/replay" and _metrics(one)["episodes"] == 3
    assert _metrics(merged) == _metrics(one)
    assert _rows(merged) == _rows(one)
    assert all(leg["raw"].get("affordance") for row in _rows(merged) for leg in row["legs"])


def test_merge_refuses_shards_that_are_not_one_run(oracle_shards, tmp_path, capsys):
    one, _ = oracle_shards
    s0, s1 = one.parent / "s0", one.parent / "s1"
    with pytest.raises(MergeError, match=r"shard 1/2 is missing \(given: 0/2\)"):
        merge_runs([s0], tmp_path / "m")
    # the console script: one line naming it, exit status 2
    assert main(["eval", "merge", str(s0), "--out", str(tmp_path / "m")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "shard 1/2 is missing" in err
    with pytest.raises(MergeError, match=r"shard 0/2 is given twice"):
        merge_runs([s0, s0, s1], tmp_path / "m")
    # shard 1/2 of another split
    _eval(tmp_path / "val1", "--baseline", "oracle", "--split", "val", "--episodes", "2", "--shard", "1/2")
    with pytest.raises(
        MergeError,
        match=r"val1 is not a shard of the same run as .*s0: split is 'val' there and "
        r"'smoke' here",
    ):
        merge_runs([s0, tmp_path / "val1"], tmp_path / "m")
    # an unsharded run is shard 0/1: it is not half of a 2-way run
    with pytest.raises(MergeError, match=r"one is shard 0/1 but .*s0 is 0/2"):
        merge_runs([s0, one], tmp_path / "m")
    # a shard stopped before its last episode
    killed = tmp_path / "killed"
    shutil.copytree(s0, killed)
    lines = (killed / "predictions.jsonl").read_text().splitlines(keepends=True)
    (killed / "predictions.jsonl").write_text(lines[0])
    with pytest.raises(
        MergeError,
        match=r"killed \(shard 0/2\) is not finished: 1 of its 2 episodes have no "
        r"prediction \(first: smoke/",
    ):
        merge_runs([killed, s1], tmp_path / "m")
    # another method in the folder merged into
    with pytest.raises(MergeError, match=r"is one of the shards"):
        merge_runs([s0, s1], s0)
    assert not (tmp_path / "m").exists()  # nothing was written by a refused merge


def test_merge_refuses_an_out_folder_of_another_run(oracle_shards, tmp_path):
    from unilm_nav.eval.runner import RunFolderError

    one, _ = oracle_shards
    _eval(tmp_path / "random", "--baseline", "random", "--episodes", "1")
    with pytest.raises(RunFolderError, match="holds a run of 'random'"):
        merge_runs([one.parent / "s0", one.parent / "s1"], tmp_path / "random")


def test_shard_flag_is_refused_at_parse_time(capsys):
    for bad in ("2/2", "1", "a/b", "-1/3"):
        with pytest.raises(SystemExit) as exit_info:
            main(["eval", "--baseline", "oracle", "--shard", bad, "--out", "x"])
        assert exit_info.value.code == 2
        assert "--shard" in capsys.readouterr().err
