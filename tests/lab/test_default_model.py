"""The embedded default models: shipped inside the package, loaded through the real engine path."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from unilm_nav.checkpoints.registry import EMBEDDED_ROOT, MODELS
from unilm_nav.checkpoints.resolve import resolve_checkpoint

from lab.default_model import BASE_NAME, DEFAULT_NAME, DEFAULT_TINY_CONFIG

MAX_BYTES = 60 * 1024 * 1024


@pytest.mark.parametrize("name", [DEFAULT_NAME, BASE_NAME])
def test_embedded_model_resolves_by_name_and_is_small(name):
    checkpoint = resolve_checkpoint(name)
    assert checkpoint.path == EMBEDDED_ROOT / name and checkpoint.entry is MODELS[name]
    assert checkpoint.arch == "qwen3_vl" and checkpoint.grammar == "qwen3-vl" and not checkpoint.thinking
    size = sum(f.stat().st_size for f in checkpoint.path.glob("*.safetensors"))
    assert 0 < size <= MAX_BYTES
    metadata = json.loads((checkpoint.path / "unilm_nav.json").read_text())
    assert metadata["registry_name"] == name
    card = (checkpoint.path / "README.md").read_text()
    assert "python -m lab.default_model" in card, "the model card gives the recipe command"
    config = json.loads((checkpoint.path / "config.json").read_text())
    assert config["text_config"]["hidden_size"] == DEFAULT_TINY_CONFIG.text_hidden
    assert config["vision_config"]["depth"] == DEFAULT_TINY_CONFIG.vision_layers


def test_default_model_answers_every_stage_through_the_pipelines_grammar_and_stops():
    """With the pipeline's constrained decoding (its default), the trained model's greedy answers
    to the three stage prompts parse and it ends each answer itself (end-of-sequence, not the token
    budget); without the grammar it still writes the base-pose answer (the drill's format). The
    model card says why the other two stages need the grammar: 800 drill steps on base-pose
    records alone made it write base-pose JSON everywhere when left unconstrained."""
    from unilm_nav.engine import prompts
    from unilm_nav.engine.backends import BackendConfig, create_backend
    from unilm_nav.engine.formats import get_format
    from unilm_nav.engine.formats.types import ImageGeometry
    from unilm_nav.engine.robots import get_robot
    from unilm_nav.engine.synthetic_episode import make_episode
    from unilm_nav.engine.types import Request

    episode = make_episode("stretch", "pick")
    rgb, robot = episode.observations[0].rgb, get_robot("stretch")
    point, view, pose = get_format("qwen3-vl"), get_format("view-id"), get_format("base-pose")
    pose_prompt = prompts.base_pose_prompt(episode.task, robot, (1.2, -0.3, 0.8), pose)
    requests = [
        Request(
            prompts.view_selection_prompt(episode.task, 5, view),
            tuple(o.rgb for o in episode.observations),
            stage="view_selection",
            grammar=view.grammar(num_views=5),
        ),
        Request(
            prompts.affordance_prompt(episode.task, point),
            (rgb,),
            stage="affordance",
            grammar=point.grammar(),
        ),
        Request(pose_prompt, (rgb,), stage="base_pose", grammar=pose.grammar()),
        Request(pose_prompt, (rgb,), stage="base_pose"),
    ]
    backend = create_backend("transformers", BackendConfig(model=DEFAULT_NAME))
    try:
        answers = backend.generate(requests)
    finally:
        backend.close()
    height, width = rgb.shape[:2]
    for request, answer in zip(requests, answers):
        assert answer.finish_reason == "stop", f"{request.stage} ran to its token budget: {answer.text!r}"
    # parse raises FormatParseError (with the text) on anything malformed
    assert 0 <= view.parse(answers[0].text, num_views=5).view_id < 5
    assert point.parse(answers[1].text, ImageGeometry(width, height)).points
    assert pose.parse(answers[2].text).x is not None and pose.parse(answers[3].text).x is not None


@pytest.mark.slow
def test_recipe_runs_every_step_at_toy_size_and_resumes(tmp_path):
    """``build-default``'s code path end to end, tiny: data for both seeds, random init, vision
    pretraining, the one-square phase, the scratch-tiny base and the LoRA step with the vision tower
    frozen, the merge; a second run skips or resumes every step."""
    from lab.default_model import RecipeConfig, run

    cfg = RecipeConfig(
        work=str(tmp_path / "recipe"),
        base_scenes=6,
        tune_scenes=(("stretch", 6),),
        base_steps=2,
        tune_steps=2,
        vision_pretrain_steps=2,
        workers=1,
        image_scale=0.25,
        synthetic_sets=(("square", (96, 64), 1, 12, 2),),
        vision_objective="digits",
        base_stage_weights=(("affordance", 2.0),),
        tune_stage_weights=(("affordance", 3.0),),
        synthetic_scene_nouns=True,
        vision_on_synthetic=True,
        vision_palette_scale=1.0,
        readout_steps=2,
        readout_sets=(("one", (96, 64), 5, 6, 2),),
        tune_pointer_target="region",
        tune_preset="lora-default",
        drill_steps=0,
    )
    report = run(cfg)
    work = tmp_path / "recipe"
    # the one-square phase runs on the frozen pretrained tower, and the base starts from it
    readout_config = json.loads((work / "readout" / "config.json").read_text())
    assert readout_config["model"] == str(work / "vision") and readout_config["data_dir"] == str(
        work / "readout-squares"
    )
    assert json.loads((work / "base" / "config.json").read_text())["model"] == str(work / "readout" / "model")
    # the recipe's options reach the steps they configure
    vision_report = json.loads((tmp_path / "recipe" / "vision" / "vision_pretrain.json").read_text())
    assert vision_report["config"]["objective"] == "digits"
    assert vision_report["config"]["more_data"] == [str(tmp_path / "recipe" / "synthetic")]
    assert vision_report["config"]["palette_scale"] == 1.0
    base_config = json.loads((tmp_path / "recipe" / "base" / "config.json").read_text())
    assert base_config["data"]["stage_weights"] == [["affordance", 2.0]]
    tuned_config = json.loads((tmp_path / "recipe" / "tuned" / "config.json").read_text())
    assert tuned_config["data"]["stage_weights"] == [["affordance", 3.0]] and [
        (a["name"], a["target"]) for a in tuned_config["aux_losses"]
    ] == [("pointer", "region")]
    base_losses = json.loads((work / "base" / "config.json").read_text())["aux_losses"]
    assert [(a["name"], a["target"], a["weight"]) for a in base_losses] == [("pointer", "pixel", 1.0)]
    from unilm_nav.finetune.data import load_split
    from unilm_nav.finetune.synthetic import SHAPES

    prompts = [row["prompt"] for row in load_split(str(tmp_path / "recipe" / "synthetic"), "train")]
    # scene nouns: a SHAPES name ("the green box") comes up only where the draw happens to give it
    assert sum(any(f"the {name} " in prompt for name, _ in SHAPES) for prompt in prompts) < len(prompts) / 2
    squares = load_split(str(work / "readout-squares"), "train")
    assert len(squares) == 6 and {row["stage"] for row in squares} == {"affordance"}
    from safetensors.torch import load_file

    init, pretrained = (
        load_file(str(tmp_path / "recipe" / d / "model.safetensors")) for d in ("init", "vision")
    )
    base = load_file(str(Path(report["base"]) / "model.safetensors"))
    merged_weights = load_file(str(tmp_path / "recipe" / "merged" / "model.safetensors"))
    vision = [k for k in init if ".visual." in f".{k}"]
    assert vision and any(not (init[k] == pretrained[k]).all() for k in vision), (
        "vision pretraining moved nothing"
    )
    for k in vision:  # frozen in both tuning steps: base and default keep the pretrained vision tower
        assert (base[k] == pretrained[k]).all() and (merged_weights[k] == pretrained[k]).all(), k
    assert any(not (base[k] == pretrained[k]).all() for k in base if k not in vision)
    merged = tmp_path / "recipe" / "merged"
    assert (merged / "model.safetensors").exists() and (tmp_path / "recipe" / "recipe.json").exists()
    checkpoint = resolve_checkpoint(str(merged))
    assert checkpoint.arch == "qwen3_vl"
    config = json.loads((merged / "config.json").read_text())
    assert config["text_config"]["hidden_size"] == DEFAULT_TINY_CONFIG.text_hidden
    again = run(cfg)
    assert again["merged"] == report["merged"]
    assert again["timings_s"]["data_base_stretch"] < report["timings_s"]["data_base_stretch"]
    # the skipped steps keep the first run's times: recipe.json still says how long the build took
    assert again["first_run_timings_s"] == report["timings_s"] == report["first_run_timings_s"]
    assert json.loads((work / "recipe.json").read_text())["first_run_timings_s"] == report["timings_s"]
    other = run(RecipeConfig(**{**cfg.__dict__, "tune_steps": 3}))  # another recipe: its own times only
    assert other["first_run_timings_s"] == other["timings_s"]


@pytest.mark.slow
def test_recipe_with_a_full_last_mile_step_ships_its_model_unmerged(tmp_path):
    """``tune_preset="scratch-tiny"``: the last-mile step tunes the language model in full (vision
    still frozen) and its export is the tuned model, with no merge; an unknown preset is refused
    before any training, and so are an unknown base-pose label policy and synthetic pose rule; the
    step's data config carries the policy it was given, the base's synthetic poses the rule."""
    from safetensors.torch import load_file
    from unilm_nav.engine.geometry import world_to_base
    from unilm_nav.engine.geometry.frames import base_pose_to_matrix
    from unilm_nav.engine.robots import get_robot
    from unilm_nav.finetune.data import load_split

    from lab.default_model import RecipeConfig, run

    cfg = RecipeConfig(
        work=str(tmp_path / "full"),
        base_scenes=4,
        tune_scenes=(("stretch", 4),),
        base_steps=1,
        tune_steps=3,
        vision_pretrain_steps=1,
        workers=1,
        image_scale=0.25,
        synthetic_sets=(("square", (96, 64), 1, 8, 2),),
        tune_preset="scratch-tiny",
        tune_base_pose_label="nearest",
        synthetic_pose_rule="arm",
        readout_steps=0,
        drill_steps=0,
    )
    report = run(cfg)
    work = tmp_path / "full"
    poses = [
        json.loads(r["label"])
        for r in load_split(str(work / "synthetic"), "train")
        if r["stage"] == "base_pose"
    ]
    stretch = get_robot("stretch")
    for (
        label
    ) in poses:  # the base's pose answers stand where data_gen's labels do: 75 % reach from the shoulder
        in_base = world_to_base(base_pose_to_matrix(*label["pose"]), np.asarray(label["target_base"]))
        assert stretch.reach_of(in_base) == pytest.approx(0.75 * stretch.arm.max_reach, abs=0.005)
    assert poses
    assert report["merged"] == str(work / "tuned" / "model") and not (work / "merged").exists()
    tuned = json.loads((work / "tuned" / "config.json").read_text())
    assert tuned["adapter"]["method"] == "full" and tuned["model"] == report["base"]
    assert tuned["data"]["base_pose_label"] == "nearest"
    base, final = (load_file(str(Path(d) / "model.safetensors")) for d in (report["base"], report["merged"]))
    vision = [k for k in base if ".visual." in f".{k}"]
    assert vision and all((base[k] == final[k]).all() for k in vision)
    assert any(not (base[k] == final[k]).all() for k in base if k not in vision)
    assert resolve_checkpoint(report["merged"]).arch == "qwen3_vl"
    with pytest.raises(ValueError, match="tune_preset"):
        run(RecipeConfig(**{**cfg.__dict__, "tune_preset": "full-tiny", "work": str(tmp_path / "bad")}))
    with pytest.raises(ValueError, match="tune_base_pose_label"):
        run(
            RecipeConfig(**{**cfg.__dict__, "tune_base_pose_label": "closest", "work": str(tmp_path / "bad")})
        )
    with pytest.raises(ValueError, match="synthetic_pose_rule"):
        run(RecipeConfig(**{**cfg.__dict__, "synthetic_pose_rule": "side", "work": str(tmp_path / "bad")}))
    with pytest.raises(ValueError, match="unknown robot 'spot'"):
        run(
            RecipeConfig(
                **{
                    **cfg.__dict__,
                    "drill_steps": 2,
                    "drill_sets": (("spot", 3, 4, 2),),
                    "work": str(tmp_path / "bad"),
                }
            )
        )
    with pytest.raises(ValueError, match="drill_steps"):
        run(RecipeConfig(**{**cfg.__dict__, "drill_steps": -1, "work": str(tmp_path / "bad")}))
    assert not (tmp_path / "bad").exists() or not any((tmp_path / "bad").iterdir())  # refused before any step


@pytest.mark.slow
def test_recipe_pose_drill_continues_the_tuned_model_on_arm_rule_records(tmp_path):
    """``drill_steps``: after the last-mile step, the tuned model trains on, in full, on synthetic
    arm-rule base-pose records alone, without the pointer loss; its export is the default model,
    keeps the tuned model's pointer head and vision tower; a re-run skips the drill."""
    from safetensors.torch import load_file
    from unilm_nav.engine.backends.pointer_readout import pointer_head_in
    from unilm_nav.engine.geometry import world_to_base
    from unilm_nav.engine.geometry.frames import base_pose_to_matrix
    from unilm_nav.engine.robots import get_robot
    from unilm_nav.finetune.data import load_split

    from lab.default_model import RecipeConfig, run

    cfg = RecipeConfig(
        work=str(tmp_path / "drill"),
        base_scenes=4,
        tune_scenes=(("stretch", 4),),
        base_steps=1,
        tune_steps=1,
        vision_pretrain_steps=1,
        workers=1,
        image_scale=0.25,
        readout_steps=0,
        synthetic_sets=(("square", (96, 64), 1, 8, 2),),
        drill_steps=2,
        drill_sets=(("b2z1", 3, 6, 2),),
    )
    report = run(cfg)
    work = tmp_path / "drill"
    assert report["merged"] == str(work / "drilled" / "model") and report["drilled_from"] == str(
        work / "tuned" / "model"
    )
    drilled = json.loads((work / "drilled" / "config.json").read_text())
    assert drilled["model"] == str(work / "tuned" / "model") and drilled["data_dir"] == str(work / "drill")
    assert drilled["loop"]["max_steps"] == 2 and drilled["adapter"]["method"] == "full"
    assert drilled["aux_losses"] == [], "the drill runs without the pointer loss"
    assert pointer_head_in(report["merged"]) == pointer_head_in(report["drilled_from"]) is not None
    drill = load_split(str(work / "drill"), "train")
    assert (
        len(drill) == 6
        and {row["stage"] for row in drill} == {"base_pose"}
        and {row["robot"] for row in drill} == {"b2z1"}
    )
    b2z1 = get_robot("b2z1")
    for row in drill:  # arm-rule answers: the target at 75 % reach from the shoulder
        label = json.loads(row["label"])
        in_base = world_to_base(base_pose_to_matrix(*label["pose"]), np.asarray(label["target_base"]))
        assert b2z1.reach_of(in_base) == pytest.approx(0.75 * b2z1.arm.max_reach, abs=0.005)
    tuned, final = (
        load_file(str(Path(d) / "model.safetensors")) for d in (report["drilled_from"], report["merged"])
    )
    vision = [k for k in tuned if ".visual." in f".{k}"]
    assert vision and all((tuned[k] == final[k]).all() for k in vision)
    assert any(not (tuned[k] == final[k]).all() for k in tuned if k not in vision)
    again = run(cfg)
    assert again["merged"] == report["merged"] and again["timings_s"]["train_drill"] < 1.0


@pytest.mark.slow
def test_recipe_drill_and_format_step_on_the_top_layer_with_last_mile_records_mixed_in(tmp_path):
    """``drill_layers`` / ``drill_mix_weights`` and the format step (``format_*``): both train the
    last text layer alone, so every lower layer (where the pointer head reads) and the embeddings
    stay step 7's bit for bit, on the drill's records and the last-mile data linked beside them,
    weighted per stage; the format step's export is then the default. Bad values are refused before
    any step."""
    from safetensors.torch import load_file
    from unilm_nav.finetune.data import load_split

    from lab.default_model import RecipeConfig, run

    cfg = RecipeConfig(
        work=str(tmp_path / "top"),
        base_scenes=4,
        tune_scenes=(("stretch", 4),),
        base_steps=1,
        tune_steps=1,
        vision_pretrain_steps=1,
        workers=1,
        image_scale=0.25,
        readout_steps=0,
        synthetic_sets=(("square", (96, 64), 1, 8, 2),),
        drill_steps=2,
        drill_sets=(("stretch", 3, 6, 2),),
        drill_layers=(-1,),
        drill_mix_weights=(("view_selection", 1.0), ("affordance", 0.0)),
        format_steps=3,
        format_weights=(("affordance", 1.0), ("base_pose", 0.5)),
    )
    for bad, match in (
        ({"drill_layers": (7,)}, "layer 7 does not exist"),
        ({"format_layers": (-5,)}, "layer -5 does not exist"),
        ({"drill_mix_weights": (("pose", 1.0),)}, "unknown stage 'pose'"),
        ({"format_weights": (("affordance", -1.0),)}, "must be >= 0"),
        ({"format_steps": -1}, "format_steps"),
    ):
        with pytest.raises(ValueError, match=match):
            run(RecipeConfig(**{**cfg.__dict__, **bad, "work": str(tmp_path / "bad")}))
    assert not (tmp_path / "bad").exists()
    report = run(cfg)
    work = tmp_path / "top"
    assert report["drilled_from"] == str(work / "tuned" / "model")
    assert report["formatted_from"] == str(work / "drilled" / "model") and report["merged"] == str(
        work / "formatted" / "model"
    )
    drilled = json.loads((work / "drilled" / "config.json").read_text())
    assert drilled["data_dir"] == str(work / "drill-mix") and drilled["adapter"]["language_layers"] == [-1]
    assert drilled["data"]["stage_weights"] == [["view_selection", 1.0], ["affordance", 0.0]]
    formatted = json.loads((work / "formatted" / "config.json").read_text())
    assert formatted["model"] == str(work / "drilled" / "model") and formatted["data_dir"] == str(
        work / "drill-mix"
    )
    assert formatted["adapter"]["language_layers"] == [-1] and formatted["loop"]["max_steps"] == 3
    assert formatted["data"]["stage_weights"] == [["affordance", 1.0], ["base_pose", 0.5]]
    assert formatted["data"]["base_pose_label"] == cfg.tune_base_pose_label and formatted["aux_losses"] == []
    mixed = load_split(str(work / "drill-mix"), "train")
    last_mile = load_split(str(work / "data"), "train")
    assert {row["stage"] for row in mixed} == {"base_pose", "view_selection", "affordance"}
    assert len(mixed) == 6 + len(last_mile)
    tuned, drill, final = (
        load_file(str(Path(d) / "model.safetensors"))
        for d in (report["drilled_from"], report["formatted_from"], report["merged"])
    )
    top = max(int(k.split("layers.")[1].split(".")[0]) for k in tuned if "language_model.layers." in k)
    for before, after in ((tuned, drill), (drill, final)):
        changed = {k for k in before if not (before[k] == after[k]).all()}
        assert changed and all(
            f"language_model.layers.{top}." in k or k.endswith("language_model.norm.weight") for k in changed
        ), sorted(changed)


def test_install_writes_the_recommended_demo_settings_and_a_reinstall_without_drops_them(
    tmp_path, tiny_qwen3_vl
):
    from unilm_nav.engine.recommended import recommended_settings

    from lab.default_model import RecipeConfig, install, run

    target = tmp_path / "installed"
    install(Path(tiny_qwen3_vl), target, "mine", RecipeConfig().recommended())
    assert recommended_settings(target).preset == RecipeConfig().demo_preset == "zoom_snap_repair"
    assert json.loads((target / "unilm_nav.json").read_text())["registry_name"] == "mine"
    install(Path(tiny_qwen3_vl), target, "mine", RecipeConfig(demo_preset=None).recommended())
    assert recommended_settings(target).preset is None
    with pytest.raises(KeyError, match="affordance_zoom_pick"):  # refused before any step: nothing written
        run(RecipeConfig(work=str(tmp_path / "work"), demo_preset="affordance_zoom_pik"))
    assert not (tmp_path / "work").exists()
