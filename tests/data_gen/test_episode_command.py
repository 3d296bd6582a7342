"""``unilm-nav episode``: its folder loads with ``load_episode``, and the pipeline run on it with the
replay backend answering the labels gets the labels back, from requests identical to the records."""

from __future__ import annotations

import json

import numpy as np
import pytest
from unilm_nav.engine.backends import BackendConfig, create_backend
from unilm_nav.engine.cli import main
from unilm_nav.engine.episode import load_episode
from unilm_nav.engine.pipeline import Pipeline

pytest.importorskip("mujoco")


@pytest.mark.parametrize("task,fmt", [("pick", "qwen3-vl"), ("place", "pixels")])
def test_episode_folder_runs_through_the_pipeline_as_labelled(tmp_path, task, fmt):
    from unilm_nav.data_gen.episode_command import EpisodeCommandConfig, run
    from unilm_nav.data_gen.supervision import episode_records

    out = tmp_path / "episode"
    assert (
        main(
            [
                "episode",
                "--seed",
                "0",
                "--robot",
                "stretch",
                "--task",
                task,
                "--out",
                str(out),
                "--image-scale",
                "0.25",
                "--format",
                fmt,
            ]
        )
        == 0
    )
    episode = load_episode(out, expected_views=5)
    labels = json.loads((out / "labels.json").read_text())
    assert episode.task.kind == task and labels["task"] == {
        k: getattr(episode.task, k) for k in labels["task"]
    }
    backend = create_backend("replay", BackendConfig(answers=str(out / "answers.jsonl")))
    result = Pipeline(backend).run(episode)
    assert result.ok, result.failure
    assert result.selected_view == labels["view"]["best_view"]
    assert result.affordance_pixel == pytest.approx(tuple(labels["affordance"]["pixel"]), abs=1e-9)
    assert result.target_base == pytest.approx(tuple(labels["target_base"]), abs=1e-9)
    assert result.local_pose == pytest.approx(tuple(labels["base_pose"]["pose_local"]), abs=2e-3)
    assert result.world_pose[:2] == pytest.approx(tuple(labels["base_pose"]["pose_world"][:2]), abs=2e-3)

    # The supervision records are exactly what the pipeline sent, images and text.
    labelled = run(
        EpisodeCommandConfig(
            out=str(tmp_path / "again"),
            seed=0,
            task=task,
            image_scale=0.25,
            point_format=fmt,
            index=labels["scene"]["index"],
        )
    )
    records = episode_records(labelled)
    assert [c.stage for c in backend.calls] == [r.stage for r in records]
    for call, record in zip(backend.calls, records):
        assert call.text == record.prompt, record.stage
        assert len(call.images) == len(record.images)
        assert all(np.array_equal(a, b) for a, b in zip(call.images, record.images)), record.stage


def test_no_labelable_index_is_a_clean_error(tmp_path, capsys, monkeypatch):
    from unilm_nav.data_gen import episode_command
    from unilm_nav.data_gen.labels import LabelError

    def reject(cfg, index):
        yield "pick", LabelError("no_target", "none here")

    monkeypatch.setattr("unilm_nav.data_gen.scene_job.labelled_episodes", reject)
    assert main(["episode", "--out", str(tmp_path / "x"), "--index", "3", "--image-scale", "0.25"]) == 2
    assert "no_target" in capsys.readouterr().out
    assert episode_command.EpisodeCommandConfig(out="x").max_search == 50
