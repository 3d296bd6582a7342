"""``unilm-nav demo`` end to end: a real tiny checkpoint through ``run`` and through the console
script's ``main``, the oracle on a two-leg episode, and the error a bad episode index gives."""

from __future__ import annotations

import json

import numpy as np
import pytest
from unilm_nav.eval.demo import DEFAULT_MODEL, DemoConfig, DemoError, run

SCALE = 0.5  # half-resolution robot camera, as the other benchmark tests: the same cells label
STAGES = ("view_selection", "affordance", "base_pose")


@pytest.fixture(scope="module")
def tiny_demo(tiny_qwen3_vl, tmp_path_factory):
    """One demo run of the tiny checkpoint on smoke episode 0 (Stretch pick), shared by the tests."""
    return run(
        DemoConfig(model=tiny_qwen3_vl, out=str(tmp_path_factory.mktemp("demo") / "tiny"), image_scale=SCALE)
    )


def _check_consistent(record: dict) -> None:
    """What holds for any demo record, successful or not."""
    assert isinstance(record["success"], bool)
    assert (record["failure_reason"] is None) == record["success"]
    assert (record["failed_stage"] is None) == record["success"]
    assert record["legs"] and len(record["legs"]) == (2 if record["kind"] == "pick_and_place" else 1)
    for leg in record["legs"]:
        assert isinstance(leg["success"], bool)
        assert (leg["failure_reason"] is None) == leg["success"]
        view = leg["selected_view"]
        assert view is None or 0 <= view < leg["num_views"]
        assert leg["pixel"] is None or len(leg["pixel"]) == 2
        for name in ("target_world", "pose_world"):
            assert leg[name] is None or len(leg[name]) == 3
        assert set(leg["diagnostics"]) >= {"view_correct", "affordance_hit", "pose_feasible"}
    assert record["success"] == all(leg["success"] for leg in record["legs"])


def test_tiny_checkpoint_demo_writes_consistent_result_json(tiny_demo, tiny_qwen3_vl):
    record = json.loads(tiny_demo.result_json.read_text())
    assert record == json.loads(json.dumps(tiny_demo.record))
    assert record["episode"] == "smoke/0" and record["key"].startswith("smoke/stretch/pick/")
    assert record["task"]["kind"] == "pick" and record["task"]["object"]
    assert record["model"]["model"] == tiny_qwen3_vl and record["model"]["path"] == tiny_qwen3_vl
    assert record["model"]["preset"] == "default" and record["model"]["baseline"] is None
    _check_consistent(record)
    leg = record["legs"][0]
    assert leg["selected_view"] is not None  # constrained decoding: the random model still names a view
    assert set(leg["stage_latency_s"]) >= set(STAGES) and set(leg["raw"]) >= set(STAGES)
    assert set(record["seconds"]) >= {"load_method", "regenerate", "method", "execute_and_score", "total"}
    if not record["success"]:
        assert (
            leg["failed_stage"] == record["failed_stage"]
            and leg["failure_reason"] == record["failure_reason"]
        )
    assert not list(tiny_demo.result_json.parent.glob("*.tmp"))  # written atomically: no temporary left


def test_tiny_checkpoint_demo_writes_a_picture(tiny_demo):
    from PIL import Image

    with Image.open(tiny_demo.result_png) as image:
        image.verify()
    with Image.open(tiny_demo.result_png) as image:
        width, height = image.size
        assert image.format == "PNG"
        assert 600 <= width <= 3000 and 400 <= height <= 3000
        pixels = np.asarray(image.convert("RGB").resize((64, 64))).reshape(-1, 3)
        assert len(np.unique(pixels, axis=0)) > 50  # views drawn, not a blank page


def test_summary_is_one_line_naming_outcome_and_files(tiny_demo):
    line = tiny_demo.summary
    assert "\n" not in line and line.startswith("demo smoke/0 stretch pick: ")
    assert ("SUCCESS" in line) == tiny_demo.success
    assert tiny_demo.success or f"FAILED at {tiny_demo.record['failed_stage']}: " in line
    assert line.endswith(f"{tiny_demo.result_json.parent}/result.json, result.png")


def test_cli_demo_prints_one_line_and_matches_run(tiny_demo, tiny_qwen3_vl, tmp_path, capsys):
    from unilm_nav.engine.cli import main

    out = tmp_path / "cli"
    assert main(["demo", "--model", tiny_qwen3_vl, "--image-scale", str(SCALE), "--out", str(out)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 1 and lines[0].endswith(f"{out}/result.json, result.png")
    record = json.loads((out / "result.json").read_text())
    assert (out / "result.png").exists()
    chosen = ("selected_view", "pixel", "target_world", "pose_world", "success", "failure_reason")
    assert [{k: leg[k] for k in chosen} for leg in record["legs"]] == [
        {k: leg[k] for k in chosen} for leg in tiny_demo.record["legs"]
    ]  # greedy decoding: the same run


def test_oracle_succeeds_on_a_pick_and_place_episode(tmp_path):
    result = run(DemoConfig(baseline="oracle", episode=3, out=str(tmp_path / "oracle"), image_scale=SCALE))
    record = json.loads(result.result_json.read_text())
    assert record["kind"] == "pick_and_place" and record["model"]["method"] == "oracle"
    assert record["success"] is True and record["failed_stage"] is None and record["failure_reason"] is None
    _check_consistent(record)
    assert [leg["kind"] for leg in record["legs"]] == ["pick", "place"]
    assert all(
        leg["diagnostics"]["view_correct"] and leg["diagnostics"]["affordance_hit"] for leg in record["legs"]
    )
    assert "SUCCESS (pick: view " in result.summary and "; place: view " in result.summary
    assert result.result_png.exists()


@pytest.mark.parametrize("episode", [8, -1])
def test_bad_episode_index_names_the_split_and_its_size(episode):
    with pytest.raises(DemoError, match=r"--episode .* split 'smoke' has 8 episodes \(indices 0\.\.7\)"):
        DemoConfig(episode=episode)


def test_cli_bad_episode_and_split_exit_with_the_message(tmp_path, capsys):
    from unilm_nav.engine.cli import main

    for argv, message in [
        (["--split", "val", "--episode", "64"], "split 'val' has 64 episodes"),
        (["--split", "smok"], "unknown benchmark split 'smok'; did you mean 'smoke'"),
        (["--model", "x"], "not both"),
    ]:
        assert main(["demo", "--baseline", "oracle", *argv, "--out", str(tmp_path)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("unilm-nav demo: ") and message in err[0], err
    assert not list(tmp_path.iterdir())  # nothing ran


def test_demo_runs_the_embedded_default_model(tmp_path, capsys):
    """The README's first command: no --model, so the embedded checkpoint inside the package."""
    from unilm_nav.checkpoints.registry import EMBEDDED_ROOT

    result = run(DemoConfig(out=str(tmp_path / "default"), image_scale=SCALE))
    progress = capsys.readouterr().err  # a line per phase and per pipeline stage as it starts
    assert "regenerating episode smoke/0" in progress and "stage view_selection" in progress
    assert progress.index("stage affordance_zoom") < progress.index("stage pose_repair")
    assert result.record["model"]["model"] == DEFAULT_MODEL
    assert result.record["model"]["method"].endswith("+pointer")  # its head is read by default
    # its measured best preset, recommended in its unilm_nav.json, and the record says where it came from
    assert result.record["model"]["preset"] == "zoom_snap_repair"
    assert result.record["model"]["recommended_by"] == str(EMBEDDED_ROOT / DEFAULT_MODEL / "unilm_nav.json")
    assert DemoConfig(use_recommended=False).method_config().preset == "default"
    assert str(result.record["model"]["path"]).startswith(str(EMBEDDED_ROOT))
    _check_consistent(result.record)
    assert result.result_png.exists()


def test_cli_demo_pointer_backend_reaches_the_method_and_a_model_without_a_head_exits_with_the_message(
    tmp_path, tiny_qwen3_vl, capsys
):
    from unilm_nav.engine.cli import main

    assert DemoConfig(backend="transformers-pointer").method_config().backend == "transformers-pointer"
    assert (
        main(
            [
                "demo",
                "--model",
                tiny_qwen3_vl,
                "--backend",
                "transformers-pointer",
                "--image-scale",
                str(SCALE),
                "--out",
                str(tmp_path / "d"),
            ]
        )
        == 2
    )
    assert "pointer head" in capsys.readouterr().err


def test_demo_takes_the_backend_the_checkpoint_recommends_as_it_takes_the_preset(tiny_qwen3_vl):
    from unilm_nav.engine.cli import build_parser

    recommended = DemoConfig().method_config()  # the embedded default recommends reading its pointer head
    assert recommended.backend == "transformers-pointer" and recommended.name.endswith("+pointer")
    assert DemoConfig(model=tiny_qwen3_vl).method_config().backend == "transformers"  # recommends nothing
    assert DemoConfig(use_recommended=False).method_config().backend == "transformers"
    assert DemoConfig(backend="transformers").method_config().backend == "transformers"
    assert DemoConfig(baseline="oracle").method_config().baseline == "oracle"
    parse = build_parser().parse_args
    assert parse(["demo"]).backend is None
    assert parse(["demo", "--backend", "transformers"]).backend == "transformers"


def test_demo_names_a_checkpoint_whose_metadata_is_not_json(tmp_path, tiny_qwen3_vl):
    import shutil

    broken = tmp_path / "broken"
    shutil.copytree(tiny_qwen3_vl, broken)
    (broken / "unilm_nav.json").write_text("{not json")
    with pytest.raises(DemoError, match="unilm_nav.json is not valid JSON"):
        DemoConfig(model=str(broken))


def test_stage_models_need_a_model_and_name_the_flag():
    with pytest.raises(DemoError, match="--stage-model"):
        DemoConfig(baseline="oracle", stage_models=(("affordance", DEFAULT_MODEL),))
