"""``python -m lab.default_model``'s command line: each option reaches ``RecipeConfig``."""

from __future__ import annotations


def test_build_default_options_reach_the_recipe_config_and_omitted_ones_keep_its_defaults():
    import pytest

    from lab.default_model import RecipeConfig, build_parser, recipe_config_from_args

    plain = recipe_config_from_args(build_parser().parse_args(["--work", "w"]))
    assert plain == RecipeConfig(work="w")
    # the shipped models' command, written out in full, is the default recipe
    shipped = recipe_config_from_args(
        build_parser().parse_args(
            [
                "--work",
                "w",
                "--vision-objective",
                "digits",
                "--vision-palette-scale",
                "1",
                "--vision-on-synthetic",
                "--vision-pretrain-steps",
                "600",
                "--synthetic-scene-nouns",
                "--base-stage-weight",
                "affordance=2",
                "--readout-steps",
                "600",
                "--tune-steps",
                "900",
                "--tune-stage-weight",
                "affordance=3",
                "--tune-stage-weight",
                "base_pose=2",
                "--tune-pointer-target",
                "region",
                "--tune-preset",
                "scratch-tiny",
                "--tune-base-pose-label",
                "nearest",
                "--drill-steps",
                "800",
                "--format-steps",
                "0",
            ]
        )
    )
    assert shipped == plain
    cfg = recipe_config_from_args(
        build_parser().parse_args(
            [  # every option away from its default
                "--work",
                "w",
                "--no-arm-check",
                "--vision-objective",
                "palette",
                "--vision-pretrain-steps",
                "200",
                "--no-synthetic-scene-nouns",
                "--base-stage-weight",
                "affordance=1",
                "--tune-stage-weight",
                "affordance=3",
                "--tune-stage-weight",
                "base_pose=0.5",
                "--tune-steps",
                "300",
                "--no-vision-on-synthetic",
                "--vision-palette-scale",
                "4",
                "--readout-steps",
                "0",
                "--tune-pointer-target",
                "pixel",
                "--tune-preset",
                "lora-default",
                "--tune-base-pose-label",
                "labelled",
                "--synthetic-pose-rule",
                "arm",
                "--drill-steps",
                "0",
                "--drill-layers",
                "2,3",
                "--drill-mix-weight",
                "affordance=0.5",
                "--format-steps",
                "600",
            ]
        )
    )
    assert (
        cfg.arm_check,
        cfg.vision_objective,
        cfg.vision_pretrain_steps,
        cfg.synthetic_scene_nouns,
        cfg.vision_on_synthetic,
        cfg.vision_palette_scale,
        cfg.readout_steps,
    ) == (False, "palette", 200, False, False, 4.0, 0)
    assert cfg.base_stage_weights == (("affordance", 1.0),)
    assert cfg.tune_stage_weights == (("affordance", 3.0), ("base_pose", 0.5)) and cfg.tune_steps == 300
    assert cfg.base_steps == RecipeConfig().base_steps and cfg.tune_pointer_target == "pixel"
    assert cfg.tune_preset == "lora-default" and cfg.tune_base_pose_label == "labelled"
    assert cfg.synthetic_pose_rule == "arm" and plain.synthetic_pose_rule == "front"
    assert cfg.drill_steps == 0 and plain.drill_steps == 800 and cfg.drill_sets == plain.drill_sets
    assert cfg.drill_layers == (2, 3) and cfg.drill_mix_weights == (("affordance", 0.5),)
    assert cfg.format_steps == 600 and plain.format_steps == 0
    assert (cfg.drill_layers, cfg.drill_mix_weights) != (plain.drill_layers, plain.drill_mix_weights)
    off = recipe_config_from_args(
        build_parser().parse_args(["--no-synthetic-scene-nouns", "--no-vision-on-synthetic"])
    )
    assert off.synthetic_scene_nouns is False and off.vision_on_synthetic is False
    with pytest.raises(SystemExit):  # a malformed weight is an argparse error naming the option
        build_parser().parse_args(["--tune-stage-weight", "affordance"])
