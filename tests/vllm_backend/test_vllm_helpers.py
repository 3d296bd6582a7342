"""The vLLM backend's pure parts, which need no vLLM: adapter checks, options, grammars, lazy import,
and the claim that the Qwen-VL processor leaves the engine's resized images alone. These run in the
main test suite too, so a broken helper shows up without the vLLM environment."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from unilm_nav.engine.backends import BackendConfig, BackendError
from unilm_nav.engine.backends.vllm_compat import vllm_installed
from unilm_nav.engine.backends.vllm_lora import check_servable, inspect_adapter, lora_rank_slot
from unilm_nav.engine.backends.vllm_options import backend_options, check_llm_kwargs

LANG_KEY = "base_model.model.model.language_model.layers.0.self_attn.q_proj.lora_{}.weight"
VISION_KEY = "base_model.model.model.visual.blocks.0.attn.qkv.lora_{}.weight"


def _adapter(tmp_path, keys, rank=8, name="adapter"):
    from safetensors.numpy import save_file

    path = tmp_path / name
    path.mkdir()
    (path / "adapter_config.json").write_text(json.dumps({"peft_type": "LORA", "r": rank, "lora_alpha": 16}))
    save_file(
        {k: np.zeros((rank, 4), dtype=np.float32) for k in keys}, str(path / "adapter_model.safetensors")
    )
    return path


def test_language_only_adapter_is_servable(tmp_path):
    info = inspect_adapter(_adapter(tmp_path, [LANG_KEY.format("A"), LANG_KEY.format("B")]))
    assert info.rank == 8 and not info.touches_vision and len(info.lora_keys) == 2
    check_servable(info, vision_lora_supported=False)


def test_vision_adapter_needs_tower_lora_support(tmp_path):
    info = inspect_adapter(
        _adapter(tmp_path, [LANG_KEY.format("A"), VISION_KEY.format("A"), VISION_KEY.format("B")])
    )
    assert info.vision_keys == (VISION_KEY.format("A"), VISION_KEY.format("B"))
    with pytest.raises(BackendError, match="tune merge"):
        check_servable(info, vision_lora_supported=False)
    check_servable(info, vision_lora_supported=True)


def test_fully_trained_modules_are_refused(tmp_path):
    keys = [LANG_KEY.format("A"), "base_model.model.lm_head.weight"]
    with pytest.raises(BackendError, match="modules_to_save"):
        check_servable(inspect_adapter(_adapter(tmp_path, keys)), vision_lora_supported=True)


def test_adapter_errors_name_the_file(tmp_path):
    with pytest.raises(BackendError, match="adapter_config.json"):
        inspect_adapter(tmp_path)
    path = _adapter(tmp_path, [LANG_KEY.format("A")], name="bad_rank")
    (path / "adapter_config.json").write_text(json.dumps({"r": 0}))
    with pytest.raises(BackendError, match="field r"):
        inspect_adapter(path)


@pytest.mark.parametrize("rank, slot", [(1, 1), (4, 8), (8, 8), (9, 16), (300, 320)])
def test_lora_rank_slot(rank, slot):
    assert lora_rank_slot(rank, (1, 8, 16, 32, 64, 128, 256, 320, 512)) == slot


def test_lora_rank_beyond_vllm_is_refused():
    with pytest.raises(BackendError, match="exceeds"):
        lora_rank_slot(600, (8, 16, 512))


def test_extra_splits_into_own_options_and_llm_kwargs():
    own, llm = backend_options(BackendConfig(extra=(("max_images", 3), ("tensor_parallel_size", 2))))
    assert own == {"max_images": 3, "weights_check": "full"} and llm == {"tensor_parallel_size": 2}
    with pytest.raises(BackendError, match="sets dtype itself"):
        backend_options(BackendConfig(extra=(("dtype", "half"),)))
    assert (
        backend_options(BackendConfig(extra=(("weights_check", "headers"),)))[0]["weights_check"] == "headers"
    )
    with pytest.raises(BackendError, match=r"weights_check.*'full', 'headers'"):
        backend_options(BackendConfig(extra=(("weights_check", "none"),)))


def test_unknown_llm_kwarg_suggests_the_closest():
    with pytest.raises(BackendError, match="did you mean 'tensor_parallel_size'"):
        check_llm_kwargs({"tensor_paralel_size": 2}, frozenset({"tensor_parallel_size", "max_model_len"}))


def test_engine_grammars_become_ebnf_with_the_transformers_separators():
    """The EBNF sent to vLLM accepts the formats' canonical answers and not vLLM's compact JSON."""
    import xgrammar as xgr
    from unilm_nav.engine.backends.vllm_constraints import grammar_to_ebnf
    from unilm_nav.engine.formats.registry import get_format

    def accepts(ebnf: str, text: str) -> bool:
        info = xgr.TokenizerInfo([chr(c) for c in range(32, 127)])  # one character per token
        matcher = xgr.GrammarMatcher(xgr.GrammarCompiler(info).compile_grammar(ebnf))
        return matcher.accept_string(text) and matcher.is_completed()

    view = grammar_to_ebnf(get_format("view-id").grammar(num_views=5))
    assert accepts(view, '{"ID": 3}') and not accepts(view, '{"ID":3}') and not accepts(view, '{"ID": 7}')
    pose = grammar_to_ebnf(get_format("base-pose").grammar())
    text = get_format("base-pose").format_answer(
        get_format("base-pose").parse(
            '{"x": 0.5, "y": -0.25, "theta": 1.5, "arm_reach": 0.4, "arm_lift": 0.8}'
        )
    )
    assert accepts(pose, text)
    with pytest.raises(BackendError, match="cannot compile regex"):
        from unilm_nav.engine.types import Grammar

        grammar_to_ebnf(Grammar("regex", "(unclosed"))


def test_importing_the_backend_module_does_not_import_vllm():
    code = (
        "import sys, unilm_nav.engine, unilm_nav.engine.backends.vllm_backend; print('vllm' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


@pytest.mark.skipif(vllm_installed(), reason="vLLM is installed here")
def test_missing_vllm_says_how_to_install(tiny_qwen3_vl):
    from unilm_nav.engine.backends import create_backend

    with pytest.raises(BackendError, match="setup_vllm_cpu.sh"):
        create_backend("vllm", BackendConfig(model=tiny_qwen3_vl))


@pytest.mark.parametrize(
    "arch, size", [("qwen3_vl", (131, 97)), ("qwen2_5_vl", (640, 480)), ("qwen3_vl", (1280, 720))]
)
def test_processor_keeps_engine_resized_pixels(arch, size):
    """vLLM calls the HF processor with our budget as ``size`` (resizing on); on images the engine
    already resized, that must give exactly the pixels and grid of ``do_resize=False``."""
    from transformers import Qwen2VLImageProcessor
    from unilm_nav.engine.images import PixelBudget, prepare_image

    patch = 16 if arch == "qwen3_vl" else 14
    budget = PixelBudget(4 * (2 * patch) ** 2, 640 * 480)
    processor = Qwen2VLImageProcessor(patch_size=patch, merge_size=2, temporal_patch_size=2)
    rng = np.random.default_rng(0)
    image = prepare_image(rng.integers(0, 256, (size[1], size[0], 3), dtype=np.uint8), arch, budget).image
    as_vllm = processor(
        images=[image],
        size={"shortest_edge": budget.min_pixels, "longest_edge": budget.max_pixels},
        return_tensors="np",
    )
    as_transformers = processor(images=[image], do_resize=False, return_tensors="np")
    assert (as_vllm["image_grid_thw"] == as_transformers["image_grid_thw"]).all()
    assert np.array_equal(as_vllm["pixel_values"], as_transformers["pixel_values"])
