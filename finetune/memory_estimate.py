"""How much memory a tuning run will need, said before anything is loaded onto the device.

Why: a run that does not fit is killed by the kernel (CPU) or dies of CUDA OOM minutes in, after the
model and data were loaded, with nothing telling the user which flag to change. ``train.run`` prints
this estimate in its first lines (``--dry-run`` prints it and stops) and refuses a run whose estimate
exceeds the memory the device reports free.

The estimate is a sum of parts, each counted rather than guessed where it can be:

- **weights** and **trainable state**: exact parameter counts of the checkpoint's architecture with
  the run's adapter applied (built on the meta device from ``config.json``: no weights read), times
  the bytes the loop keeps them in (frozen base in bf16 under LoRA + bf16, else fp32; every trained
  parameter fp32 with its gradient and AdamW's two moments: 16 bytes).
- **activations**: the bytes autograd saves for backward in one text decoder layer, *measured* by
  running one layer of the real width (LoRA applied as the run applies it, same precision and
  attention implementation) on CPU at two short lengths under ``torch.autograd.graph.saved_tensors_hooks``
  (``probe_layer``), so the per-token and, for eager attention, per-token-squared terms are the code's
  own; then times the trained depth, the batch and the longest padded sample. With gradient
  checkpointing, each layer keeps only its input and one layer is recomputed at a time. A trained
  vision tower adds one vision block's saved bytes per image, measured the same way.
- **inputs**: the batch's pixel values (fp32 patches).
- **logits**: the LM head's output where the loss needs it (only the supervised tokens, or every
  position with ``loop.loss_logits=all``), kept with its fp32 copy, log-softmax and gradients.
- **runtime**: what the process already holds (CPU: its resident memory now; CUDA: the context, which
  the free-memory figure already excludes).

What it does not see: allocator fragmentation, the optimizer's temporary buffers and, on CUDA, kernel
workspaces; docs/results.md ("The estimate against the measured peaks") compares it to measured peaks.
"""

from __future__ import annotations

import functools
import json
import math
from dataclasses import dataclass, field

from unilm_nav.errors import UserError

GB = 1e9
_TRAINED_BYTES = 16  # fp32 weight + fp32 gradient + AdamW exp_avg + exp_avg_sq


class MemoryBudgetError(UserError, RuntimeError):
    """The estimated peak exceeds the memory available; the message names the flags that would fit."""


@dataclass(frozen=True)
class StageTokens:
    """Tokens per sample of one stage: ``count`` samples, ``mean`` and ``max`` prompt + answer tokens,
    ``max_supervised`` the most labelled (answer) tokens of one sample."""

    stage: str
    count: int
    mean: float
    max: int
    max_supervised: int


@dataclass(frozen=True)
class LayerProbe:
    """Saved-for-backward bytes of one layer for one sample of ``T`` tokens (or one image of ``T``
    patches): ``fixed + per_token * T + per_token_squared * T**2``. ``fixed`` is what does not grow with
    the input (autocast's low-precision copies of fp32 weights); ``per_token_squared`` eager
    attention's ``T x T`` weights."""

    fixed: float
    per_token: float
    per_token_squared: float

    def bytes(self, tokens: int) -> float:
        return self.per_token * tokens + self.per_token_squared * tokens * tokens


@dataclass(frozen=True)
class MemoryEstimate:
    """Peak memory of one process, by part, in bytes, for ``batch_size`` samples of ``tokens`` tokens."""

    batch_size: int
    tokens: int
    supervised_tokens: int
    precision: str
    gradient_checkpointing: bool
    loss_logits: str
    parts: dict[str, float] = field(default_factory=dict)
    step_temporaries: float = (
        0.0  # the optimizer step's buffers: after backward, so they overlap nothing above
    )

    @property
    def total(self) -> float:
        after_backward = (
            self.parts.get("activations", 0) + self.parts.get("inputs", 0) + self.parts.get("logits", 0)
        )
        return sum(self.parts.values()) + max(0.0, self.step_temporaries - after_backward)

    def describe(self) -> str:
        parts = ", ".join(f"{name} {value / GB:.2f}" for name, value in self.parts.items())
        return (
            f"estimated peak {self.total / GB:.2f} GB for batch {self.batch_size} x {self.tokens} tokens "
            f"({self.supervised_tokens} supervised), {self.precision}, gradient checkpointing "
            f"{'on' if self.gradient_checkpointing else 'off'}, logits {self.loss_logits}: {parts} GB"
        )


def _keeps_random_state(function):
    """Run ``function`` without moving torch's random state. Why: building a model, even on the meta
    device, runs its initialisers, which draw from the global generator; the estimate runs after
    ``set_seed`` and before the adapter's own initialisation, which must not change because of it."""

    @functools.wraps(function)
    def wrapped(*args, **kwargs):
        import torch

        with torch.random.fork_rng(devices=[]):
            return function(*args, **kwargs)

    return wrapped


def stage_tokens(stages, lengths, supervised) -> list[StageTokens]:
    """Per-stage token statistics from a run's sample lengths (``BatchPlan.lengths``)."""
    out = []
    for stage in sorted(set(stages)):
        picked = [i for i, s in enumerate(stages) if s == stage]
        values = [int(lengths[i]) for i in picked]
        out.append(
            StageTokens(
                stage,
                len(values),
                sum(values) / len(values),
                max(values),
                max(int(supervised[i]) for i in picked),
            )
        )
    return out


def answer_tokens(answers, tokenizer) -> list[int]:
    """Labelled tokens per sample: the answer, its end-of-turn token and the newline after it."""
    return [len(ids) + 2 for ids in tokenizer(list(answers), add_special_tokens=False)["input_ids"]]


def _meta_model(
    config_dict: dict,
    arch_class,
    adapter,
    attention: str = "sdpa",
    text_layers: int | None = None,
    vision_layers: int | None = None,
):
    """The architecture (optionally with fewer layers) on the meta device, the run's adapter applied."""
    import copy

    import torch

    from .model import prepare_for_tuning

    values = copy.deepcopy(config_dict)
    if text_layers is not None:
        text = text_section(values)
        text["num_hidden_layers"] = text_layers
        if isinstance(text.get("layer_types"), list):  # one entry per layer, validated against the depth
            text["layer_types"] = text["layer_types"][:text_layers]
    if vision_layers is not None:
        vision = values["vision_config"]
        vision["depth"] = vision_layers
        if "deepstack_visual_indexes" in vision:
            vision["deepstack_visual_indexes"] = []
        if "fullatt_block_indexes" in vision:
            vision["fullatt_block_indexes"] = [0]
    config = arch_class.config_class.from_dict(values)
    with torch.device("meta"):
        model = arch_class._from_config(config, dtype=torch.float32, attn_implementation=attention)
    return prepare_for_tuning(model, _probe_adapter(adapter))


def text_section(config_dict: dict) -> dict:
    """The part of ``config.json`` with the language model's sizes: ``text_config`` (Qwen3-VL), or the
    top level (Qwen2.5-VL's flat config)."""
    return config_dict.get("text_config", config_dict)


def _probe_adapter(adapter):
    """The run's adapter without ``language_layers`` / ``freeze`` (a one-layer probe model has no layer 5)."""
    import dataclasses

    return dataclasses.replace(adapter, language_layers=None, freeze=None)


@_keeps_random_state
def parameter_counts(config_dict: dict, arch_class, adapter) -> tuple[int, int]:
    """``(total, trainable)`` parameters of the architecture with ``adapter`` applied (meta device)."""
    import copy

    import torch

    from .model import prepare_for_tuning, trainable_summary

    config = arch_class.config_class.from_dict(copy.deepcopy(config_dict))
    with torch.device("meta"):
        model = prepare_for_tuning(arch_class._from_config(config, dtype=torch.float32), adapter)
    summary = trainable_summary(model)  # tied weights counted once, as the training log counts them
    return summary.total, summary.trainable


def _saved_bytes(run, module) -> int:
    """Bytes of the distinct storages autograd saves while ``run()`` builds its graph, not counting
    ``module``'s own parameters and buffers (saved by reference: they cost nothing extra)."""
    import torch

    owned = {t.untyped_storage().data_ptr() for t in (*module.parameters(), *module.buffers())}
    storages: dict[int, int] = {}

    def pack(tensor):
        storage = tensor.untyped_storage()
        if storage.data_ptr() not in owned:
            storages[storage.data_ptr()] = storage.nbytes()
        return tensor

    with torch.autograd.graph.saved_tensors_hooks(pack, lambda tensor: tensor):
        output = run()
    del output
    return sum(storages.values())


def _materialised(module, dtype):
    """``module`` moved off the meta device onto CPU (uninitialised values: only shapes matter here),
    the frozen weights in ``dtype`` as the run loads them, trained ones in fp32."""
    import torch

    module = module.to_empty(device="cpu")
    for parameter in module.parameters():
        if not parameter.requires_grad:
            parameter.data = torch.zeros_like(parameter, dtype=dtype)
        else:
            parameter.data.zero_()
    for buffer in module.buffers():
        buffer.zero_()
    return module


@functools.lru_cache(maxsize=32)
def _cached(kind: str, config_json: str, arch_class, adapter, precision: str, attention: str):
    """Probes and counts are pure functions of their arguments and take seconds at real width: once."""
    config = json.loads(config_json)
    if kind == "layer":
        return probe_layer(config, arch_class, adapter, precision, attention)
    if kind == "vision":
        return probe_vision_block(config, arch_class, adapter, precision, attention)
    return parameter_counts(config, arch_class, adapter)


@_keeps_random_state
def probe_layer(
    config_dict: dict,
    arch_class,
    adapter,
    precision: str,
    attention: str,
    lengths: tuple[int, int, int] = (16, 32, 64),
) -> LayerProbe:
    """Measured saved bytes of one text decoder layer at the checkpoint's width (``LayerProbe``)."""
    import torch

    base_dtype = torch.bfloat16 if precision == "bf16" and adapter.method == "lora" else torch.float32
    model = _meta_model(config_dict, arch_class, adapter, attention, text_layers=1, vision_layers=1)
    language = (
        model.get_base_model().model.language_model
        if hasattr(model, "get_base_model")
        else model.model.language_model
    )
    layer = _materialised(language.layers[0], base_dtype)
    rotary = language.rotary_emb.to_empty(device="cpu")
    hidden = language.config.hidden_size
    measured = []
    for tokens in lengths:
        states = torch.zeros(1, tokens, hidden, requires_grad=True)
        positions = torch.arange(tokens).view(1, 1, -1).expand(3, 1, -1)

        def run(states=states, positions=positions):
            with torch.autocast("cpu", dtype=torch.bfloat16, enabled=precision == "bf16"):
                cos_sin = rotary(states, positions)
                return layer(
                    states,
                    position_embeddings=cos_sin,
                    attention_mask=None,
                    position_ids=positions[0],
                    output_attentions=attention == "eager",
                )

        with torch.enable_grad():
            measured.append(_saved_bytes(run, layer))
    return _fit(lengths, measured)


@_keeps_random_state
def probe_vision_block(
    config_dict: dict,
    arch_class,
    adapter,
    precision: str,
    attention: str,
    lengths: tuple[int, int, int] = (16, 32, 64),
) -> LayerProbe:
    """Measured saved bytes of one vision block for one image of ``P`` patches (``LayerProbe`` in
    patches: eager attention keeps a ``P x P`` map per image and head)."""
    import torch

    base_dtype = torch.bfloat16 if precision == "bf16" and adapter.method == "lora" else torch.float32
    model = _meta_model(config_dict, arch_class, adapter, attention, text_layers=1, vision_layers=1)
    visual = model.get_base_model().model.visual if hasattr(model, "get_base_model") else model.model.visual
    block = _materialised(visual.blocks[0], base_dtype)
    width = visual.config.hidden_size
    head_dim = width // visual.config.num_heads
    measured = []
    for patches in lengths:
        states = torch.zeros(patches, width, requires_grad=True)
        cos = sin = torch.zeros(patches, head_dim)

        def run(states=states, cos=cos, sin=sin, patches=patches):
            with torch.autocast("cpu", dtype=torch.bfloat16, enabled=precision == "bf16"):
                return block(
                    states,
                    cu_seqlens=torch.tensor([0, patches], dtype=torch.int32),
                    position_embeddings=(cos, sin),
                )

        with torch.enable_grad():
            measured.append(_saved_bytes(run, block))
    return _fit(lengths, measured)


def _fit(lengths: tuple[int, int, int], measured: list[int]) -> LayerProbe:
    """``bytes = c + p n + q n^2`` through the three measurements (``q`` is 0 up to rounding without
    eager attention, ``c`` without fp32 weights under bf16 autocast)."""
    (n1, n2, n3), (b1, b2, b3) = lengths, measured
    slope12, slope23 = (b2 - b1) / (n2 - n1), (b3 - b2) / (n3 - n2)
    squared = max(0.0, (slope23 - slope12) / (n3 - n1))
    per_token = slope12 - squared * (n1 + n2)
    return LayerProbe(
        fixed=max(0.0, b1 - per_token * n1 - squared * n1 * n1),
        per_token=per_token,
        per_token_squared=squared,
    )


def logits_bytes(positions: int, vocab: int, precision: str) -> float:
    """The loss's vocabulary-sized tensors at ``positions``: logits in the compute dtype (kept by the
    output), their fp32 copy under bf16, the fp32 log-softmax saved for backward, and in backward the
    fp32 gradient of both and the compute-dtype one of the logits."""
    per = (2 + 4 + 4 + 4 + 4 + 2) if precision == "bf16" else (4 + 4 + 4 + 4)
    return float(positions) * vocab * per


def estimate_peak(
    config_dict: dict,
    arch_class,
    adapter,
    *,
    batch_size: int,
    tokens: int,
    supervised_tokens: int,
    image_patches: tuple[int, ...],
    precision: str,
    gradient_checkpointing: bool,
    attention: str,
    loss_logits: str,
    runtime_bytes: float,
    trained_layers: tuple[int, ...] | None = None,
    foreach_step: bool = False,
) -> MemoryEstimate:
    """The peak of a step on ``batch_size`` samples padded to ``tokens`` tokens, ``supervised_tokens``
    labelled tokens per sample and ``image_patches`` vision patches of each image of a sample (before
    merging; the pixel values alone are ``patch volume x 4`` bytes per patch). ``foreach_step``: AdamW
    runs its multi-tensor ("foreach") step, torch's default on CUDA, which allocates one fp32 temporary
    the size of all trained parameters; it comes after backward, so only its excess over what backward
    held counts."""
    key = json.dumps(config_dict, sort_keys=True)
    total, trainable = _cached("counts", key, arch_class, adapter, precision, attention)
    base_bytes = 2 if precision == "bf16" and adapter.method == "lora" else 4
    text = text_section(config_dict)
    layers, hidden, vocab = int(text["num_hidden_layers"]), int(text["hidden_size"]), int(text["vocab_size"])
    # Layers under the lowest trained one need no gradient and keep nothing for backward.
    depth = layers - (min(trained_layers) if trained_layers else 0)
    probe = _cached("layer", key, arch_class, adapter, precision, attention)
    act_bytes = 2 if precision == "bf16" else 4
    per_sample_layer = probe.bytes(tokens)
    if gradient_checkpointing:  # each layer keeps its input (and eager's returned weights); one recomputes
        kept = depth * tokens * hidden * act_bytes + (
            depth * probe.per_token_squared * tokens**2 if attention == "eager" else 0.0
        )
        activations = batch_size * (kept + per_sample_layer) + probe.fixed
    else:
        activations = batch_size * depth * per_sample_layer + depth * probe.fixed
    vision = config_dict.get("vision_config", {})
    if adapter.tune_vision and image_patches:
        block = _cached("vision", key, arch_class, adapter, precision, attention)
        per_sample = sum(block.bytes(p) for p in image_patches)
        blocks = 1 if gradient_checkpointing else int(vision["depth"])
        activations += blocks * (batch_size * per_sample + block.fixed)
    patch_volume = (
        int(vision.get("in_channels", 3))
        * int(vision.get("temporal_patch_size", 2))
        * int(vision.get("patch_size", 16)) ** 2
    )
    inputs = batch_size * sum(image_patches) * patch_volume * 4
    positions = batch_size * (supervised_tokens if loss_logits == "supervised" else tokens)
    parts = {
        "weights": (total - trainable) * base_bytes,
        "trainable state": trainable * _TRAINED_BYTES,
        "activations": activations,
        "inputs": inputs,
        "logits": logits_bytes(positions, vocab, precision),
        "runtime": runtime_bytes,
    }
    return MemoryEstimate(
        batch_size=batch_size,
        tokens=tokens,
        supervised_tokens=supervised_tokens,
        precision=precision,
        gradient_checkpointing=gradient_checkpointing,
        loss_logits=loss_logits,
        parts=parts,
        step_temporaries=trainable * 4.0 if foreach_step else 0.0,
    )


def available_bytes(device) -> tuple[float, str]:
    """``(bytes, what)``: free memory on ``device`` (CUDA: ``mem_get_info``; CPU: ``MemAvailable`` plus
    what this process already holds, since the estimate counts that as its runtime part)."""
    import torch

    if getattr(device, "type", str(device)) == "cuda":
        free, _ = torch.cuda.mem_get_info(device)
        return float(free) + torch.cuda.memory_reserved(device), f"free on {device}"
    with open("/proc/meminfo") as handle:
        fields = {line.split(":")[0]: line.split()[1] for line in handle}
    return float(fields["MemAvailable"]) * 1024 + resident_bytes(), "available on this machine (MemAvailable)"


def resident_bytes() -> float:
    """This process's resident memory now (Linux ``/proc/self/statm``)."""
    import os

    with open("/proc/self/statm") as handle:
        return float(handle.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


def largest_fitting_batch(estimate_for, budget: float, upto: int) -> int:
    """The largest batch size ``<= upto`` whose ``estimate_for(batch).total`` fits ``budget`` (0: none)."""
    best = 0
    for batch in range(1, upto + 1):
        if estimate_for(batch).total > budget:
            break
        best = batch
    return best


def gb(value: float) -> str:
    return f"{value / GB:.1f} GB" if math.isfinite(value) else "unlimited"


def summary_lines(
    stages: list[StageTokens], estimate: MemoryEstimate, budget: float | None, where: str
) -> list[str]:
    """The lines a run prints before it loads the model: tokens by stage, the estimate, the budget."""
    lines = [
        "tokens per sample: "
        + "; ".join(
            f"{s.stage} {s.count} x mean {s.mean:.0f}, max {s.max} ({s.max_supervised} supervised)"
            for s in stages
        )
    ]
    lines.append(estimate.describe())
    if budget is not None:
        lines.append(f"memory budget: {gb(budget)} {where}")
    return lines
