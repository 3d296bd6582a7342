"""The realistic tier: random weights shaped like Qwen3-VL Instruct, Qwen3-VL Thinking and Qwen2.5-VL,
with their real tokenizer (151,643 BPE + 26 added tokens), chat templates, preprocessors and
generation configs (tests/data/real_checkpoint_files, SOURCES.md there), through the real engine."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
from unilm_nav.checkpoints.resolve import CheckpointError, resolve_checkpoint
from unilm_nav.engine.backends import BackendConfig, create_backend
from unilm_nav.engine.formats import format_names, get_format
from unilm_nav.engine.formats.types import ImageGeometry, PixelPoint
from unilm_nav.engine.types import ImageSize, Request, SamplingParams

REGISTRY_NAME = {
    "Qwen3-VL-4B-Instruct": "qwen3-vl-4b-instruct",
    "Qwen3-VL-4B-Thinking": "qwen3-vl-4b-thinking",
    "Qwen2.5-VL-7B-Instruct": "qwen2.5-vl-7b-instruct",
}
PATCH = {"Qwen3-VL-4B-Instruct": 16, "Qwen3-VL-4B-Thinking": 16, "Qwen2.5-VL-7B-Instruct": 14}
REAL_ANSWERS = Path(__file__).resolve().parents[1] / "data" / "grounding" / "real_outputs.jsonl"


def _images(n: int, seed: int, size=(240, 320)) -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(seed)
    return tuple(rng.integers(0, 256, (size[0], size[1], 3), dtype=np.uint8) for _ in range(n))


@pytest.fixture(scope="module")
def backends(realistic_checkpoints):
    return {
        name: create_backend("transformers", BackendConfig(model=path, device="cpu", max_batch_size=8))
        for name, path in realistic_checkpoints.items()
    }


# -- what a directory is ---------------------------------------------------------------------------
@pytest.mark.parametrize("name", list(REGISTRY_NAME))
def test_directory_and_registry_name_give_the_same_entry_budget_and_sampling(
    name, realistic_checkpoints, tmp_path, monkeypatch
):
    """Before: a directory got no registry entry, and the processor's 16,777,216 px budget."""
    shutil.copytree(realistic_checkpoints[name], tmp_path / name)
    monkeypatch.setenv("UNILM_NAV_MODEL_DIR", str(tmp_path))
    by_name = resolve_checkpoint(REGISTRY_NAME[name])
    by_dir = resolve_checkpoint(str(tmp_path / name))
    assert by_name.entry is not None and by_dir.entry == by_name.entry
    assert by_dir.recognised_by == f"directory name {name!r}"
    for field in ("grammar", "thinking", "min_pixels", "max_pixels", "generation_suffix"):
        assert getattr(by_dir, field) == getattr(by_name, field), field
    assert (by_dir.min_pixels, by_dir.max_pixels) == (by_name.entry.min_pixels, by_name.entry.max_pixels)
    named = create_backend("transformers", BackendConfig(model=REGISTRY_NAME[name], device="cpu"))
    direct = create_backend("transformers", BackendConfig(model=str(tmp_path / name), device="cpu"))
    assert named.budget == direct.budget
    request = Request(
        text="Point to the cup.", images=_images(1, 0), sampling=SamplingParams(max_new_tokens=4)
    )
    assert named.generate_one(request).sampling == direct.generate_one(request).sampling


@pytest.mark.parametrize("name", list(REGISTRY_NAME))
def test_an_unnamed_directory_gets_its_familys_budget(name, realistic_checkpoints, tmp_path):
    shutil.copytree(realistic_checkpoints[name], tmp_path / "my-finetune")
    resolved = resolve_checkpoint(str(tmp_path / "my-finetune"))
    entry = resolve_checkpoint(str(realistic_checkpoints[name])).entry
    assert resolved.entry is None and resolved.recognised_by == "architecture default"
    assert (resolved.min_pixels, resolved.max_pixels) == (entry.min_pixels, entry.max_pixels)
    assert resolved.thinking == ("Thinking" in name)  # read from the real chat template


def test_robobrain_directories_find_their_entry_by_folder_cache_and_metadata(realistic_checkpoints, tmp_path):
    """Before: a RoboBrain 2.5 folder was prompted and constrained as Qwen3-VL JSON, 2.0 as Qwen2.5-VL."""
    qwen3, qwen25 = (
        realistic_checkpoints["Qwen3-VL-4B-Instruct"],
        realistic_checkpoints["Qwen2.5-VL-7B-Instruct"],
    )
    shutil.copytree(qwen3, tmp_path / "RoboBrain2.5-8B-NV")
    rb25 = resolve_checkpoint(str(tmp_path / "RoboBrain2.5-8B-NV"))
    assert (rb25.entry.hf_id, rb25.grammar, rb25.generation_suffix) == (
        "BAAI/RoboBrain2.5-8B-NV",
        "robobrain2.5",
        "",
    )
    snapshot = tmp_path / "hub" / "models--BAAI--RoboBrain2.0-7B" / "snapshots" / "0123abcd"
    shutil.copytree(qwen25, snapshot)
    rb20 = resolve_checkpoint(str(snapshot))
    assert (rb20.entry.name, rb20.grammar, rb20.generation_suffix) == (
        "robobrain2.0-7b",
        "robobrain2.0",
        "<think></think><answer>",
    )
    assert rb20.recognised_by == "directory name 'RoboBrain2.0-7B'"
    tagged = tmp_path / "my-robobrain-tune"
    shutil.copytree(qwen3, tagged)
    (tagged / "unilm_nav.json").write_text(json.dumps({"registry_name": "robobrain2.5-8b-mt"}))
    assert resolve_checkpoint(str(tagged)).grammar == "robobrain2.5"
    (tagged / "unilm_nav.json").write_text(json.dumps({"registry_name": "robobrain2.5-8b"}))
    with pytest.raises(
        CheckpointError, match=r"unilm_nav.json: registry_name 'robobrain2.5-8b' .*did you mean"
    ):
        resolve_checkpoint(str(tagged))
    origin = tmp_path / "exported"
    shutil.copytree(qwen3, origin)
    config = json.loads((origin / "config.json").read_text())
    (origin / "config.json").write_text(json.dumps({**config, "_name_or_path": "BAAI/RoboBrain2.5-4B"}))
    assert resolve_checkpoint(str(origin)).entry.name == "robobrain2.5-4b"
    shutil.copytree(
        qwen25, tmp_path / "Qwen3-VL-2B-Instruct"
    )  # a name that contradicts config.json's model_type
    assert resolve_checkpoint(str(tmp_path / "Qwen3-VL-2B-Instruct")).entry is None


def test_robobrain_2_0_prompt_ends_as_its_official_inference(realistic_checkpoints, tmp_path):
    """FlagOpen/RoboBrain2.0 inference.py, thinking off: ``text = f"{text}<think></think><answer>"``."""
    folder = tmp_path / "RoboBrain2.0-7B"
    shutil.copytree(realistic_checkpoints["Qwen2.5-VL-7B-Instruct"], folder)
    backend = create_backend("transformers", BackendConfig(model=str(folder), device="cpu"))
    request = Request(text="Point to the cup.", images=_images(1, 1))
    official = (
        backend.processor.apply_chat_template(
            [
                {
                    "role": "user",
                    "content": [
                        {"type": "image", "image": "file:///x.png"},
                        {"type": "text", "text": "Point to the cup."},
                    ],
                }
            ],
            tokenize=False,
            add_generation_prompt=True,
        )
        + "<think></think><answer>"
    )
    assert backend.encode(request).prompt == official
    generation = backend.generate_one(
        request.__class__(
            text=request.text,
            images=request.images,
            grammar=get_format("robobrain2.0").grammar(),
            sampling=SamplingParams(max_new_tokens=16),
        )
    )
    assert re.fullmatch(r"\[\(\d{1,4}, \d{1,4}\)(, \(\d{1,4}, \d{1,4}\)){0,9}\]", generation.text), (
        generation.text
    )


def test_legacy_qwen2_5_vl_image_processor_gets_one_line_saying_what_to_change(
    realistic_checkpoints, tmp_path
):
    folder = tmp_path / "old-finetune"
    shutil.copytree(realistic_checkpoints["Qwen2.5-VL-7B-Instruct"], folder)
    legacy = Path(__file__).resolve().parents[1] / "data" / "real_checkpoint_files" / "qwen2_5_vl_7b_instruct"
    shutil.copyfile(
        legacy / "preprocessor_config.legacy_Qwen2_5_VLImageProcessor.json",
        folder / "preprocessor_config.json",
    )
    with pytest.raises(
        CheckpointError,
        match=r"preprocessor_config.json: image_processor_type 'Qwen2_5_VLImageProcessor' "
        r"no longer exists in transformers; change it to 'Qwen2VLImageProcessor'",
    ):
        create_backend("transformers", BackendConfig(model=str(folder), device="cpu"))


# -- prompt and model inputs equal the official flow -------------------------------------------------
@pytest.mark.parametrize("system", [None, "You are a mobile manipulator's navigation module."])
@pytest.mark.parametrize("name", list(REGISTRY_NAME))
def test_prompt_and_model_inputs_equal_the_official_processor_flow(name, system, backends):
    import torch
    from PIL import Image
    from qwen_vl_utils import process_vision_info

    backend = backends[name]
    images = tuple(
        _images(1, seed, size)[0]
        for seed, size in enumerate([(480, 640), (240, 320), (333, 517), (480, 640), (97, 1001)])
    )
    request = Request(text="Which view shows the red mug best?", images=images, system=system)
    content = [
        {
            "type": "image",
            "image": Image.fromarray(i),
            "min_pixels": backend.budget.min_pixels,
            "max_pixels": backend.budget.max_pixels,
        }
        for i in images
    ]
    messages = ([{"role": "system", "content": system}] if system else []) + [
        {"role": "user", "content": content + [{"type": "text", "text": request.text}]}
    ]
    official_text = backend.processor.apply_chat_template(
        messages, tokenize=False, add_generation_prompt=True
    )
    encoded = backend.encode(request)
    assert encoded.prompt == official_text
    official_images, _ = process_vision_info(messages, image_patch_size=PATCH[name])
    official = backend.processor(
        text=[official_text], images=official_images, return_tensors="pt", do_resize=False
    )
    ours = backend.model_inputs([encoded.prompt], [encoded.images])
    for key in ("input_ids", "pixel_values", "image_grid_thw"):
        assert torch.equal(ours[key], official[key]), key
    assert backend.stop_token_ids == [151645, 151643]


def test_effective_sampling_ignores_the_checkpoints_generation_config(backends):
    """Before: Qwen2.5-VL's generation_config.json put repetition_penalty 1.05 into "greedy" decoding."""
    backend = backends["Qwen2.5-VL-7B-Instruct"]
    assert backend.checkpoint_generation_config["repetition_penalty"] == 1.05
    request = Request(text="Describe.", images=_images(1, 2), sampling=SamplingParams(max_new_tokens=6))
    generation = backend.generate_one(request)
    assert generation.sampling == {
        "do_sample": False,
        "temperature": 0.0,
        "top_p": 1.0,
        "top_k": 0,
        "repetition_penalty": 1.0,
        "max_new_tokens": 6,
        "seed": None,
    }
    import torch

    inputs = backend.model_inputs([backend.encode(request).prompt], [backend.encode(request).images])
    with torch.no_grad():
        plain = backend.model.generate(
            **inputs,
            max_new_tokens=6,
            do_sample=False,
            repetition_penalty=1.0,
            eos_token_id=backend.stop_token_ids,
            pad_token_id=backend.pad_token_id,
        )
    assert (
        list(generation.token_ids)
        == plain[0, inputs["input_ids"].shape[1] :].tolist()[: len(generation.token_ids)]
    )


# -- grammars at the 151k vocabulary -------------------------------------------------------------------
def _accepts(backend, grammar, text: str) -> bool:
    import xgrammar as xgr

    matcher = xgr.GrammarMatcher(backend.grammar_compiler.compile(grammar))
    tokens = backend.tokenizer.encode(text, add_special_tokens=False)
    return all(matcher.accept_token(t) for t in tokens) and matcher.accept_token(backend.stop_token_ids[0])


def _fits_json_schema(value) -> bool:
    return (
        isinstance(value, list)
        and len(value) == 1
        and isinstance(value[0], dict)
        and set(value[0]) == {"point_2d", "label"}
        and isinstance(value[0]["label"], str)
        and re.fullmatch(r"[A-Za-z0-9 ,.'/_()+&:-]{0,32}", value[0]["label"]) is not None
        and len(value[0]["point_2d"]) == 2
        and all(isinstance(c, int) and c >= 0 for c in value[0]["point_2d"])
    )


def _real_answers_fitting(format_name: str) -> list[str]:
    """The real answers of ``format_name`` whose content is one point in its grammar's shape, written
    compactly as a constrained decode would (same key order as the model wrote them)."""
    fitting = []
    for line in REAL_ANSWERS.read_text().splitlines():
        row = json.loads(line)
        if row["format"] != format_name:
            continue
        answer = re.sub(r"^```(json)?|```$", "", row["raw"].strip()).strip()
        if format_name in ("robobrain2.0", "robobrain2.5"):
            compact = re.sub(r"\s+", " ", answer).replace("( ", "(").replace(" )", ")")
            one = r"\(\d{1,3}, \d{1,3}\)" if format_name == "robobrain2.5" else r"\(\d{1,4}, \d{1,4}\)"
            most = get_format(format_name).max_points
            if re.fullmatch(rf"\[{one}(, {one}){{0,{most - 1}}}\]", compact):
                fitting.append(compact)
            continue
        try:
            value = json.loads(answer)
        except json.JSONDecodeError:
            continue
        if _fits_json_schema(value) and all(c <= 1000 for c in value[0]["point_2d"]):
            fitting.append(json.dumps(value))
    return fitting


@pytest.mark.parametrize(
    "format_name",
    ["qwen3-vl", "qwen2.5-vl", "robobrain2.0", "robobrain2.5", "normalized", "view-id", "base-pose"],
)
def test_every_formats_grammar_accepts_its_canonical_answer_at_the_real_vocabulary(format_name, backends):
    """Before: the JSON schema was compiled with sorted keys, so ``[{"point_2d": ..., "label": ""}]``,
    Qwen3-VL's own answer (and the order our models were trained on), was refused at ``point``."""
    assert set(format_names()) >= {format_name}
    backend = backends["Qwen3-VL-4B-Instruct"]
    fmt = get_format(format_name)
    geometry = ImageGeometry(640, 480, 644, 476)
    if fmt.kind == "grounding":
        canonical = fmt.format_answer(PixelPoint(320.0, 240.0), geometry)
    elif fmt.kind == "view-id":
        from unilm_nav.engine.formats.types import ViewChoice

        canonical = fmt.format_answer(ViewChoice(3), None)
    else:
        from unilm_nav.engine.formats.types import BasePoseAnswer

        canonical = fmt.format_answer(
            BasePoseAnswer(x=0.42, y=-0.3, theta=1.2, arm_reach=0.5, arm_lift=0.8), None
        )
    grammar = fmt.grammar(num_views=5) if fmt.kind == "view-id" else fmt.grammar()
    assert _accepts(backend, grammar, canonical), canonical
    if format_name == "qwen3-vl":
        assert _accepts(backend, grammar, '[{"point_2d": [500, 500], "label": ""}]')
    for answer in _real_answers_fitting(format_name):
        assert _accepts(backend, grammar, answer), answer


def test_real_answers_that_fit_the_schemas_exist():
    """The test above must have real answers to try for the Qwen and RoboBrain grammars."""
    assert len(_real_answers_fitting("qwen3-vl")) >= 2
    assert (
        len(_real_answers_fitting("robobrain2.0")) >= 3
    )  # its pointing lists (the 2.5 ones are 9-point traces)


@pytest.mark.parametrize("name", list(REGISTRY_NAME))
def test_constrained_answers_at_the_real_vocabulary_parse(name, backends):
    backend = backends[name]
    fmt = get_format(backend.coordinate_format)
    image_geometry = ImageGeometry.from_sizes(ImageSize(320, 240), backend.resized_size(320, 240))
    requests = [
        Request(
            text="Point to the cup.",
            images=_images(1, seed),
            grammar=fmt.grammar(geometry=image_geometry),
            sampling=SamplingParams(max_new_tokens=40, thinking_budget=8),
        )
        for seed in range(3)
    ]
    for generation in backend.generate(requests):
        geometry = ImageGeometry.from_sizes(generation.original_sizes[0], generation.resized_sizes[0])
        answer = fmt.parse(generation.text, geometry)
        assert answer.points, generation.text
        if fmt.name == "qwen3-vl" and "</think>" not in generation.text:
            assert generation.text.startswith('[{"point_2d": ['), generation.text


# -- the pipeline end to end on a generated MuJoCo episode -------------------------------------------------
@pytest.mark.parametrize("name", ["Qwen3-VL-4B-Instruct", "Qwen2.5-VL-7B-Instruct"])
def test_constrained_pipeline_on_a_generated_episode_parses_every_stage(name, backends):
    from unilm_nav.engine.pipeline import Pipeline
    from unilm_nav.engine.pipeline_config import PipelineConfig
    from unilm_nav.eval.episodes import EpisodeSettings, regenerate
    from unilm_nav.eval.splits import get_split

    spec = next(s for s in get_split("smoke") if s.robot == "stretch" and s.kind == "pick")
    episode = regenerate(spec, EpisodeSettings(image_scale=0.5)).legs[0].episode
    result = Pipeline(backends[name], PipelineConfig()).run(episode)
    model_stages = [s for s in result.stages if s.raw_texts]
    assert {s.name for s in model_stages} >= {"view_selection", "affordance", "base_pose"}
    for stage in model_stages:
        assert stage.status == "ok" and stage.retries == 0, (stage.name, stage.raw_texts, stage.error)
        assert stage.sampling["do_sample"] is False and stage.sampling["repetition_penalty"] == 1.0
    assert result.ok, result.failure
    saved = json.loads(json.dumps(result.to_dict()))
    assert saved["stages"][0]["sampling"]["max_new_tokens"] == model_stages[0].sampling["max_new_tokens"]


# -- the user's commands -----------------------------------------------------------------------------------
def test_make_tiny_like_and_show_on_the_command_line(real_files, tmp_path, capsys):
    from unilm_nav.engine.cli import main

    source = real_files("Qwen2.5-VL-7B-Instruct")
    out = tmp_path / "RoboBrain2.0-7B"
    assert main(["checkpoints", "make-tiny", "--like", str(source), "--out", str(out), "--seed", "3"]) == 0
    for name in (
        "tokenizer.json",
        "chat_template.json",
        "preprocessor_config.json",
        "generation_config.json",
    ):
        assert (out / name).read_bytes() == (source / name).read_bytes(), name
    real, shrunk = (json.loads((d / "config.json").read_text()) for d in (source, out))
    assert set(shrunk) == set(real) and set(shrunk["vision_config"]) == set(real["vision_config"])
    for key in (
        "vocab_size",
        "image_token_id",
        "video_token_id",
        "vision_start_token_id",
        "rope_theta",
        "model_type",
    ):
        assert shrunk[key] == real[key], key
    assert (
        shrunk["hidden_size"] < real["hidden_size"] and sum(shrunk["rope_scaling"]["mrope_section"]) * 2 == 32
    )
    capsys.readouterr()
    assert main(["checkpoints", "show", str(out), "--json"]) == 0
    facts = json.loads(capsys.readouterr().out)
    assert (
        facts["registry_name"] == "robobrain2.0-7b"
        and facts["generation_suffix"] == "<think></think><answer>"
    )
    assert facts["ignored_generation_config"]["repetition_penalty"] == 1.05
    assert main(["checkpoints", "show", str(tmp_path / "missing")]) == 2
    assert "no such directory" in capsys.readouterr().err
    assert main(["checkpoints", "make-tiny", "--like", str(tmp_path), "--out", str(tmp_path / "x")]) == 2
    assert f"{tmp_path / 'config.json'} is missing" in capsys.readouterr().err


def test_grammar_tables_are_built_once_and_read_back_from_disk(realistic_checkpoints, tmp_path, monkeypatch):
    """``engine.grammar_cache``: the second process (here: cleared memory) reads xgrammar's JSON instead
    of rebuilding, gets masks that accept the same answers, and a torn file is rebuilt."""
    import xgrammar as xgr
    from transformers import AutoTokenizer
    from unilm_nav.engine import grammar_cache
    from unilm_nav.engine.grammar_ops import grammar_source

    monkeypatch.setenv("UNILM_NAV_CACHE_DIR", str(tmp_path))
    tokenizer = AutoTokenizer.from_pretrained(realistic_checkpoints["Qwen3-VL-4B-Instruct"])
    source = grammar_source(get_format("qwen3-vl").grammar())

    def fresh_compile():
        for memo in (grammar_cache._INFOS, grammar_cache._COMPILERS, grammar_cache._GRAMMARS):
            memo.clear()
        key, info = grammar_cache.tokenizer_info(tokenizer, 151936, [151645, 151643])
        return key, grammar_cache.compiled_grammar(key, info, "json_schema", source)

    key, first = fresh_compile()
    files = sorted((tmp_path / "xgrammar").iterdir())
    assert [f.name.split("-")[0] for f in files] == ["grammar", "tokenizer"] and key.startswith("disk-")
    stamps = [f.stat().st_mtime_ns for f in files]
    _, second = fresh_compile()
    assert [f.stat().st_mtime_ns for f in files] == stamps, "read back, not rebuilt"
    answer = tokenizer.encode('[{"point_2d": [12, 987], "label": "mug"}]', add_special_tokens=False)
    for grammar in (first, second):
        matcher = xgr.GrammarMatcher(grammar)
        assert all(matcher.accept_token(t) for t in answer) and matcher.accept_token(151645)
    files[0].write_text('{"torn": ')
    _, third = fresh_compile()
    matcher = xgr.GrammarMatcher(third)
    assert all(matcher.accept_token(t) for t in answer)
    assert files[0].read_text() != '{"torn": '


def test_batched_generation_computes_logits_only_for_the_last_position(backends):
    """At 151,936 tokens, logits over a K=5 prompt's ~1,900 positions would be ~1.1 GB per request in
    fp32; generate must ask the model for the last position only (``logits_to_keep``), prefill included."""
    backend = backends["Qwen3-VL-4B-Instruct"]
    seen = []
    handle = backend.model.get_output_embeddings().register_forward_pre_hook(
        lambda m, a: seen.append(a[0].shape)
    )
    try:
        requests = [
            Request(
                text="Which view?",
                images=_images(5, seed, (480, 640)),
                sampling=SamplingParams(max_new_tokens=3),
            )
            for seed in range(2)
        ]
        generations = backend.generate(requests)
    finally:
        handle.remove()
    assert min(g.prompt_tokens for g in generations) > 1000
    assert seen and all(shape[0] == 2 and shape[1] == 1 for shape in seen), seen
