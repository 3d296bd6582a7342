"""Which preset a model gets when ``tune`` is given no ``--preset``: by what the model is, and its size.

Why: one default for every model (``lora-qwen3vl-4b`` used to be it) gave the tiny models a 4B
recipe (bf16, batch 4 x 4, lr 1e-4: a tiny random model barely moves) and a 2B or 8B model the 4B's
batch. The size comes from the checkpoint's ``config.json`` (widths, depths, vocabulary), never from
its weights or its name, so a shrunk copy of a real checkpoint (``make-tiny --like``) is tiny and a
re-saved 8B is 8B. The rules, in order (the first that applies wins):

1. the embedded models, or a model whose ``unilm_nav.json`` names a ``pointer_head`` (one made by
   their recipe, ``lab/default_model.py``): ``lora-default``, the adapter step of that recipe (its
   pointer-attention loss stays in ``lab/``: ``unilm-nav tune`` trains the answers only);
2. under ``TINY_BELOW_B`` billion parameters: ``lora-tiny``;
3. RoboBrain 2.5 (recognised as ``checkpoints.resolve`` does: ``unilm_nav.json``, folder name,
   ``_name_or_path``): ``lora-robobrain25-4b`` or ``-8b``, whichever size is nearer;
4. otherwise the Qwen3-VL preset of the nearest size (2B, 4B, 8B; larger models get the 8B one).

Cheap: reads two JSON files; no torch, no weights.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

TINY_BELOW_B = 0.5  # billions of parameters: below this a model is a test or demo model
SIZED_PRESETS = {  # family -> (billions of parameters the preset was made for, preset name)
    "qwen3-vl": ((2.1, "lora-qwen3vl-2b"), (4.4, "lora-qwen3vl-4b"), (8.8, "lora-qwen3vl-8b")),
    "robobrain2.5": ((4.4, "lora-robobrain25-4b"), (8.8, "lora-robobrain25-8b")),
}


@dataclass(frozen=True)
class PresetChoice:
    """The preset chosen for a model, and the one line that says why (``tune`` prints it)."""

    preset: str
    params_b: float
    reason: str


def _linear(inputs: int, outputs: int, bias: bool = True) -> int:
    return inputs * outputs + (outputs if bias else 0)


def _text_parameters(text: dict) -> int:
    hidden, layers = int(text["hidden_size"]), int(text["num_hidden_layers"])
    heads = int(text["num_attention_heads"])
    kv_heads = int(text.get("num_key_value_heads") or heads)
    head_dim = int(text.get("head_dim") or hidden // heads)
    bias = bool(text.get("attention_bias", False))
    attention = (
        _linear(hidden, heads * head_dim, bias)
        + 2 * _linear(hidden, kv_heads * head_dim, bias)
        + _linear(heads * head_dim, hidden, False)
    )
    mlp = 3 * hidden * int(text["intermediate_size"])  # gate, up, down
    embeddings = int(text["vocab_size"]) * hidden
    return embeddings + layers * (attention + mlp + 2 * hidden) + hidden


def _vision_parameters(vision: dict, arch: str) -> int:
    hidden, depth = int(vision["hidden_size"]), int(vision["depth"])
    inter = int(vision["intermediate_size"])
    patch = int(vision.get("patch_size", 14)) ** 2 * int(vision.get("temporal_patch_size", 2))
    channels = int(vision.get("in_channels", vision.get("in_chans", 3)))
    merged = hidden * int(vision.get("spatial_merge_size", 2)) ** 2
    out = int(vision.get("out_hidden_size", hidden))
    gated = arch == "qwen2_5_vl"  # Qwen2.5-VL's vision MLP is gated (gate, up, down); Qwen3-VL's is not
    mlp = (3 if gated else 2) * hidden * inter
    block = _linear(hidden, 3 * hidden) + _linear(hidden, hidden) + mlp + 4 * hidden
    merger = _linear(merged, merged) + _linear(merged, out) + 2 * merged
    mergers = 1 + len(vision.get("deepstack_visual_indexes") or ())
    positions = int(vision.get("num_position_embeddings", 0)) * hidden
    return channels * patch * hidden + positions + depth * block + mergers * merger


def config_parameters(config: dict) -> int:
    """The parameter count of a Qwen3-VL or Qwen2.5-VL ``config.json``, in closed form from its sizes.

    Close to the exact count (a few norms and biases aside) and enough to tell 2B from 4B from 8B;
    ``finetune.memory_estimate.parameter_counts`` builds the model on the meta device for the exact
    figure when memory is at stake. Tied embeddings count once."""
    text = config.get("text_config", config)  # Qwen2.5-VL keeps the text sizes at the top level
    tied = bool(text.get("tie_word_embeddings", config.get("tie_word_embeddings", False)))
    head = 0 if tied else int(text["vocab_size"]) * int(text["hidden_size"])
    vision = config.get("vision_config") or {}
    visual = _vision_parameters(vision, config.get("model_type", "")) if "depth" in vision else 0
    return _text_parameters(text) + head + visual


def _nearest(family: str, params_b: float) -> tuple[float, str]:
    """The family's preset made for the size nearest ``params_b`` (in log size: 6B is nearer 4B than 8B)."""
    return min(SIZED_PRESETS[family], key=lambda sized: abs(math.log(sized[0] / params_b)))


def choose_preset(model: str) -> PresetChoice:
    """The preset for ``model`` (a registry name, Hugging Face id or directory) by the module's rules.

    Raises ``CheckpointError`` (one line, exit 2) when the model is not on disk, as ``tune`` would."""
    from unilm_nav.checkpoints.resolve import CheckpointError, _read_json, locate, recognise_directory

    path, entry = locate(model)
    config = _read_json(path / "config.json")
    metadata_file = path / "unilm_nav.json"
    metadata = json.loads(metadata_file.read_text()) if metadata_file.exists() else {}
    metadata = metadata if isinstance(metadata, dict) else {}
    if entry is None:
        entry, _ = recognise_directory(path, config, metadata)
    try:
        params = config_parameters(config)
    except (KeyError, TypeError, ValueError) as error:
        raise CheckpointError(
            f"{path / 'config.json'}: cannot tell the model's size (no {error} where a Qwen-VL config "
            "has it); pass --preset"
        ) from None
    params_b = params / 1e9
    size = f"{params / 1e6:,.2f} M" if params_b < 1 else f"{params_b:.1f} B"
    name = entry.name if entry is not None else Path(path).name
    counted = f"{name}: about {size} parameters (config.json)"
    if entry is not None and entry.embedded:
        why = "an embedded model: lora-default, its recipe's adapter step"
        return PresetChoice("lora-default", params_b, f"{counted}, {why}")
    if "pointer_head" in metadata:
        why = "with a pointer head (unilm_nav.json): lora-default, the embedded recipe's adapter step"
        return PresetChoice("lora-default", params_b, f"{counted}, {why}")
    if params_b < TINY_BELOW_B:
        return PresetChoice("lora-tiny", params_b, f"{counted}, below {TINY_BELOW_B:g} B: a tiny model")
    family = "robobrain2.5" if entry is not None and entry.grammar == "robobrain2.5" else "qwen3-vl"
    made_for, preset = _nearest(family, params_b)
    kind = "RoboBrain 2.5" if family == "robobrain2.5" else "Qwen-VL"
    return PresetChoice(preset, params_b, f"{counted}: the {kind} preset made for {made_for:g} B")
