"""Build tiny, randomly initialised checkpoints of the real Qwen3-VL and Qwen2.5-VL architectures.

No weights can be downloaded on our machines, so tests and the first-run demo use checkpoints this
module writes: the real config and model classes (a few million parameters), the real processor
configs (patch 16 / merge 2 for Qwen3-VL, 14 / 2 for Qwen2.5-VL), a locally trained tokenizer with
the real special tokens, a Qwen-style chat template and a generation config whose end-of-sequence
ids stop generation after ``<|im_end|>``. The directory loads through exactly the code path of a
real checkpoint (``engine.backends.transformers_backend``).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

from .chat_template import qwen_chat_template
from .tiny_tokenizer import train_tiny_tokenizer

TINY_ARCHES = ("qwen3_vl", "qwen2_5_vl")
QWEN3_VL_MEAN_STD = ([0.5, 0.5, 0.5], [0.5, 0.5, 0.5])
CLIP_MEAN_STD = ([0.48145466, 0.4578275, 0.40821073], [0.26862954, 0.26130258, 0.27577711])


@dataclass(frozen=True)
class TinyConfig:
    """Sizes of a tiny checkpoint. Defaults give about 3 M parameters, fast on two CPU cores."""

    arch: str = "qwen3_vl"
    seed: int = 0
    thinking: bool = False
    text_hidden: int = 64
    text_layers: int = 2
    text_heads: int = 2  # head size 32: the smallest vLLM's CPU attention accepts
    text_kv_heads: int = 1
    text_intermediate: int = 128
    vision_hidden: int = 64
    vision_layers: int = 2
    vision_heads: int = 2
    vision_intermediate: int = 128
    vocab_size: int = 2048
    max_pixels: int = 640 * 480
    init_range: float = 0.5
    # "normal": the architecture's own init of the vision position table (std init_range);
    # "sincos": a 2-D sine-cosine table at unit scale (Qwen3-VL only; see vision_sincos_table).
    vision_pos_init: str = "normal"

    def __post_init__(self) -> None:
        if self.arch not in TINY_ARCHES:
            raise ValueError(f"TinyConfig.arch must be one of {TINY_ARCHES}, got {self.arch!r}")
        if self.vision_pos_init not in ("normal", "sincos"):
            raise ValueError(
                f"TinyConfig.vision_pos_init must be 'normal' or 'sincos', got {self.vision_pos_init!r}"
            )
        if self.vision_pos_init == "sincos" and self.arch != "qwen3_vl":
            raise ValueError(
                "TinyConfig.vision_pos_init='sincos' needs arch 'qwen3_vl' (a learned position table)"
            )


# The embedded default models' shape (checkpoints/unilm-nav-tiny*, built by lab/default_model.py):
# Text 4 x 128 (head size 32), vision 4 x 128, patch 16 / merge 2; about 3 M parameters.
EMBEDDED_TINY_CONFIG = TinyConfig(
    text_hidden=128,
    text_layers=4,
    text_heads=4,
    text_kv_heads=2,
    text_intermediate=512,
    vision_hidden=128,
    vision_layers=4,
    vision_heads=4,
    vision_intermediate=512,
    init_range=0.02,
    max_pixels=224 * 320,
    vision_pos_init="sincos",
)


def vision_sincos_table(num_positions: int, hidden: int, scale: float = 1.0):
    """A Qwen3-VL vision ``pos_embed`` table (``num_positions`` = side x side cells, ``hidden`` wide)
    holding 2-D sine-cosine codes of the cell's column and row, ``scale`` times unit amplitude.

    Why: at the usual init (std 0.02) the table is far weaker than the patch embeddings, and a probe
    of a from-scratch model found no linear trace of a patch's position in its tokens; with this
    table it was there (lab/LOG.md, "Does the model use its image?")."""
    import math

    import torch

    side = math.isqrt(num_positions)
    if side * side != num_positions or hidden % 4:
        raise ValueError(f"need a square position table and hidden % 4 == 0, got {num_positions} x {hidden}")
    rows, cols = torch.meshgrid(
        torch.arange(side, dtype=torch.float32), torch.arange(side, dtype=torch.float32), indexing="ij"
    )
    quarter = hidden // 4
    frequency = math.pi / side ** (torch.arange(quarter, dtype=torch.float32) / quarter)
    parts = [
        torch.sin(cols[..., None] * frequency),
        torch.cos(cols[..., None] * frequency),
        torch.sin(rows[..., None] * frequency),
        torch.cos(rows[..., None] * frequency),
    ]
    return torch.cat(parts, -1).reshape(num_positions, hidden) * scale


def _rope(head_dim: int, theta: float) -> dict:
    """Multimodal RoPE split over (t, h, w) summing to head_dim / 2, as the real configs do."""
    half = head_dim // 2
    section = [half - 2 * (half // 3), half // 3, half // 3]
    return {"rope_type": "default", "rope_theta": theta, "mrope_section": section, "mrope_interleaved": True}


def _model_config(cfg: TinyConfig, token_ids: dict[str, int], vocab_size: int):
    head_dim = cfg.text_hidden // cfg.text_heads
    text = dict(
        vocab_size=vocab_size,
        hidden_size=cfg.text_hidden,
        intermediate_size=cfg.text_intermediate,
        num_hidden_layers=cfg.text_layers,
        num_attention_heads=cfg.text_heads,
        num_key_value_heads=cfg.text_kv_heads,
        max_position_embeddings=8192,
        rms_norm_eps=1e-6,
        # A wider init than the real 0.02 so a random tiny model's greedy output depends on its
        # input (at 0.02 it repeats one token), which makes engine parity tests meaningful.
        initializer_range=cfg.init_range,
        bos_token_id=None,
        eos_token_id=token_ids["<|im_end|>"],
        pad_token_id=token_ids["<|endoftext|>"],
    )
    ids = dict(
        image_token_id=token_ids["<|image_pad|>"],
        video_token_id=token_ids["<|video_pad|>"],
        vision_start_token_id=token_ids["<|vision_start|>"],
        vision_end_token_id=token_ids["<|vision_end|>"],
    )
    if cfg.arch == "qwen3_vl":
        from transformers import Qwen3VLConfig

        text.update(head_dim=head_dim, rope_parameters=_rope(head_dim, 5_000_000.0), tie_word_embeddings=True)
        vision = dict(
            depth=cfg.vision_layers,
            hidden_size=cfg.vision_hidden,
            intermediate_size=cfg.vision_intermediate,
            num_heads=cfg.vision_heads,
            patch_size=16,
            spatial_merge_size=2,
            temporal_patch_size=2,
            out_hidden_size=cfg.text_hidden,
            num_position_embeddings=576,
            deepstack_visual_indexes=[cfg.vision_layers - 1],
        )
        return Qwen3VLConfig(text_config=text, vision_config=vision, tie_word_embeddings=True, **ids)
    from transformers import Qwen2_5_VLConfig

    rope = _rope(head_dim, 1_000_000.0)
    rope.pop("mrope_interleaved")
    rope["type"] = "mrope"
    text.update(rope_parameters=rope, tie_word_embeddings=True)
    vision = dict(
        depth=cfg.vision_layers,
        hidden_size=cfg.vision_hidden,
        intermediate_size=cfg.vision_intermediate,
        num_heads=cfg.vision_heads,
        patch_size=14,
        spatial_merge_size=2,
        temporal_patch_size=2,
        window_size=112,
        out_hidden_size=cfg.text_hidden,
        fullatt_block_indexes=[cfg.vision_layers - 1],
    )
    return Qwen2_5_VLConfig(text_config=text, vision_config=vision, tie_word_embeddings=True, **ids)


def _processor(cfg: TinyConfig, tokenizer):
    from transformers import Qwen2VLImageProcessor

    template = qwen_chat_template(cfg.thinking)
    if cfg.arch == "qwen3_vl":
        from transformers import Qwen3VLProcessor, Qwen3VLVideoProcessor

        mean, std = QWEN3_VL_MEAN_STD
        size = {"shortest_edge": 32 * 32 * 4, "longest_edge": cfg.max_pixels}
        image = Qwen2VLImageProcessor(
            patch_size=16, merge_size=2, temporal_patch_size=2, image_mean=mean, image_std=std, size=size
        )
        video = Qwen3VLVideoProcessor(patch_size=16, merge_size=2, temporal_patch_size=2, size=size)
        return Qwen3VLProcessor(
            image_processor=image, tokenizer=tokenizer, video_processor=video, chat_template=template
        )
    from transformers import Qwen2_5_VLProcessor, Qwen2VLVideoProcessor

    mean, std = CLIP_MEAN_STD
    size = {"shortest_edge": 28 * 28 * 4, "longest_edge": cfg.max_pixels}
    image = Qwen2VLImageProcessor(
        patch_size=14, merge_size=2, temporal_patch_size=2, image_mean=mean, image_std=std, size=size
    )
    video = Qwen2VLVideoProcessor(patch_size=14, merge_size=2, temporal_patch_size=2, size=size)
    return Qwen2_5_VLProcessor(
        image_processor=image, tokenizer=tokenizer, video_processor=video, chat_template=template
    )


def make_tiny_checkpoint(out_dir: str | Path, cfg: TinyConfig = TinyConfig()) -> Path:
    """Write a complete checkpoint directory (safetensors, config, processor, tokenizer) to ``out_dir``."""
    import torch
    from transformers import (
        GenerationConfig,
        Qwen2_5_VLForConditionalGeneration,
        Qwen3VLForConditionalGeneration,
    )

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    tokenizer = train_tiny_tokenizer(cfg.vocab_size)
    from .tiny_tokenizer import ADDED_TOKENS, SPECIAL_TOKENS

    token_ids = {t: tokenizer.convert_tokens_to_ids(t) for t in SPECIAL_TOKENS + ADDED_TOKENS}
    vocab_size = ((len(tokenizer) + 63) // 64) * 64
    model_config = _model_config(cfg, token_ids, vocab_size)
    torch.manual_seed(cfg.seed)
    model_class = (
        Qwen3VLForConditionalGeneration if cfg.arch == "qwen3_vl" else Qwen2_5_VLForConditionalGeneration
    )
    model = model_class(model_config).eval()
    if cfg.vision_pos_init == "sincos":
        table = model.model.visual.pos_embed.weight
        with torch.no_grad():
            table.copy_(vision_sincos_table(table.shape[0], table.shape[1]))
    eos = [token_ids["<|im_end|>"], token_ids["<|endoftext|>"]]
    model.generation_config = GenerationConfig(
        eos_token_id=eos, pad_token_id=token_ids["<|endoftext|>"], do_sample=False, max_new_tokens=128
    )
    model.save_pretrained(out, safe_serialization=True)
    _processor(cfg, tokenizer).save_pretrained(out)
    # The budget the processor was built with, stated: without it the engine would give this
    # directory the family's registry budget (65,536-1,310,720 px for Qwen3-VL), far above a tiny model's.
    min_pixels = (32 * 32 if cfg.arch == "qwen3_vl" else 28 * 28) * 4
    metadata = {
        "grammar": "qwen3-vl" if cfg.arch == "qwen3_vl" else "qwen2.5-vl",
        "thinking": cfg.thinking,
        "min_pixels": min_pixels,
        "max_pixels": cfg.max_pixels,
        "tiny_config": asdict(cfg),
    }
    (out / "unilm_nav.json").write_text(json.dumps(metadata, indent=2) + "\n")
    return out
