"""Find a checkpoint on local disk from a registry name, a Hugging Face id or a directory: offline.

Order: an existing directory; ``$UNILM_NAV_MODEL_DIR/<name>`` or ``/<repo name>``; the Hugging Face
cache (``local_files_only``). Nothing is ever downloaded; a miss says exactly where to put weights.
The architecture comes from the checkpoint's ``config.json`` (``model_type``), never from its path.

Which registry entry a *directory* is (RoboBrain 2.5 and Qwen3-VL share an architecture but not an
answer grammar) is decided by the first of these that names one (``ResolvedCheckpoint.recognised_by``):

1. ``unilm_nav.json`` beside the weights, ``{"registry_name": "robobrain2.5-8b-nv"}``;
2. the folder's name: the Hugging Face repository name (``~/models/RoboBrain2.5-8B-NV``, as
   ``hf download --local-dir`` writes it) or the cache's ``models--BAAI--RoboBrain2.5-8B-NV``;
3. ``config.json``'s ``_name_or_path``, where the saving code left a Hugging Face id.

Otherwise the architecture's defaults apply (Qwen3-VL JSON, Qwen2.5-VL JSON), with the family's
registry pixel budget, so a named and an unnamed copy of the same weights see the same images.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

from unilm_nav.errors import UserError
from unilm_nav.registry import nearest

from .registry import (
    DEFAULT_GRAMMAR_BY_ARCH,
    DEFAULT_PIXELS_BY_ARCH,
    EMBEDDED_ROOT,
    MODELS,
    ModelEntry,
    entry_by_hf_id,
    entry_by_repo_name,
)

METADATA_FILE = "unilm_nav.json"
SUPPORTED_ARCHES = ("qwen3_vl", "qwen3_vl_moe", "qwen2_5_vl")


class CheckpointError(UserError, RuntimeError):
    """A checkpoint is missing, incomplete or of an unsupported kind; the message says what to do."""


@dataclass(frozen=True)
class ResolvedCheckpoint:
    """A checkpoint directory and what the engine needs to know to serve it.

    ``min_pixels``/``max_pixels`` are the budget per image before the user's own (``--max-pixels``);
    ``generation_suffix`` is appended after the chat template's generation prompt; ``recognised_by``
    says how the registry entry was found (or that the architecture's defaults apply)."""

    path: Path
    arch: str
    grammar: str
    thinking: bool
    entry: ModelEntry | None
    weight_files: tuple[str, ...]
    min_pixels: int | None = None
    max_pixels: int | None = None
    generation_suffix: str = ""
    recognised_by: str = "architecture default"


def _model_dir_env() -> Path | None:
    value = os.environ.get("UNILM_NAV_MODEL_DIR")
    return Path(value).expanduser() if value else None


def _hf_cache_snapshot(hf_id: str) -> Path | None:
    try:
        from huggingface_hub import snapshot_download

        return Path(snapshot_download(hf_id, local_files_only=True))
    except Exception:  # noqa: BLE001 - any miss (not cached, no hub lib, bad id) means "not here"
        return None


def _where_to_put(spec: str, entry: ModelEntry | None) -> str:
    """The message for a checkpoint that is nowhere on this disk (``locate`` handles embedded ones)."""
    hf_id = entry.hf_id if entry else spec
    base = _model_dir_env() or Path("~/models")
    return (
        f"No local weights for {spec!r}. This engine never downloads. On a machine with internet run\n"
        f"  hf download {hf_id} --local-dir {base / hf_id.split('/')[-1]}\n"
        f"then pass that directory as --model, or set UNILM_NAV_MODEL_DIR={base} and pass {spec!r}, "
        f"or place it in the Hugging Face cache (HF_HOME)."
    )


def locate(spec: str) -> tuple[Path, ModelEntry | None]:
    """The directory holding ``spec`` and its registry entry (if any); raises ``CheckpointError``.

    A directory given as ``spec`` gets no entry here: ``recognise_directory`` decides that."""
    path = Path(spec).expanduser()
    if path.is_dir():
        return path, None
    if spec.startswith(("/", ".", "~")) or spec.count("/") > 1:
        raise CheckpointError(
            f"{spec}: no such directory (a checkpoint is a directory, a registry name or a "
            "Hugging Face id such as Qwen/Qwen3-VL-4B-Instruct)"
        )
    entry = MODELS.get(spec) or entry_by_hf_id(spec)
    if entry is None and "/" not in spec:
        close = nearest(spec, MODELS)
        hint = f" Did you mean {close!r}?" if close else ""
        raise CheckpointError(
            f"{spec!r} is neither a directory, a registry name nor a Hugging Face id.{hint} "
            f"Registry names: {', '.join(sorted(MODELS))}"
        )
    if entry is not None and entry.embedded:
        embedded = EMBEDDED_ROOT / entry.embedded
        if (embedded / "config.json").exists():
            return embedded, entry
        raise CheckpointError(
            f"{spec!r} is the embedded default model, but {embedded} holds no checkpoint: "
            "reinstall the package, or rebuild it with the recipe in its model card"
        )
    hf_id = entry.hf_id if entry else spec
    base = _model_dir_env()
    if base is not None:
        for candidate in (base / spec, base / hf_id.split("/")[-1], base / hf_id):
            if candidate.is_dir():
                return candidate, entry
    snapshot = _hf_cache_snapshot(hf_id)
    if snapshot is not None:
        return snapshot, entry
    raise CheckpointError(_where_to_put(spec, entry))


def _read_json(path: Path) -> dict:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise CheckpointError(f"{path} is missing: a checkpoint directory needs config.json") from None
    except UnicodeDecodeError as error:
        raise CheckpointError(f"{path} is not UTF-8 text (byte offset {error.start})") from None
    except RecursionError:
        raise CheckpointError(f"{path} nests too deeply to be a config") from None
    except json.JSONDecodeError as error:
        raise CheckpointError(f"{path} is not valid JSON: {error}") from None


# Far beyond any released vision-language model (Qwen3-VL-235B: 94 text layers, hidden 4,096,
# vocabulary 151,936), so a real config passes; a corrupt or hostile one that would make the
# loader build for minutes before failing is refused by name at once.
CONFIG_SIZE_LIMITS = {
    "num_hidden_layers": 1_000,
    "depth": 1_000,
    "hidden_size": 65_536,
    "intermediate_size": 1_048_576,
    "num_attention_heads": 4_096,
    "vocab_size": 4_194_304,
}


def check_config_sizes(file: Path, config: dict) -> None:
    """Refuse a ``config.json`` whose model sizes (top level, ``text_config``, ``vision_config``) are
    not positive whole numbers within ``CONFIG_SIZE_LIMITS``."""
    for section in (None, "text_config", "vision_config"):
        values = config if section is None else config.get(section)
        if not isinstance(values, dict):
            continue
        for key, limit in CONFIG_SIZE_LIMITS.items():
            value = values.get(key)
            if value is None:
                continue
            where = f"{section}.{key}" if section else key
            if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= limit:
                raise CheckpointError(
                    f"{file}: {where} is {value!r}; a model's must be a whole number from 1 "
                    f"to {limit:,}: the file is corrupt or not a model config"
                )


def check_tokenizer(path: Path) -> None:
    """Refuse a checkpoint without tokenizer files.

    Why: transformers 5 then builds an empty tokenizer (a vocabulary of 1) without a word, and the
    first request with an image fails with "Mismatch in `image` token count between text and
    `input_ids`", which names neither the file nor the checkpoint."""
    if (path / "tokenizer.json").is_file() or all(
        (path / name).is_file() for name in ("vocab.json", "merges.txt")
    ):
        return
    raise CheckpointError(
        f"{path / 'tokenizer.json'} is missing (and no vocab.json + merges.txt): the checkpoint has no tokenizer; "
        "copy the base model's tokenizer files into it"
    )


def weight_files(path: Path, allow_pickle: bool) -> tuple[str, ...]:
    """The weight files to load; pickle formats only when the user allowed them."""
    safetensors = sorted(p.name for p in path.glob("*.safetensors"))
    if safetensors:
        return tuple(safetensors)
    pickled = sorted(p.name for p in path.glob("*.bin")) + sorted(p.name for p in path.glob("*.pt"))
    if pickled and not allow_pickle:
        raise CheckpointError(
            f"{path} holds only pickle weights ({', '.join(pickled[:3])}); these can run code when loaded. "
            "Convert them to safetensors, or pass --allow-pickle-weights if you trust the source."
        )
    if pickled:
        return tuple(pickled)
    raise CheckpointError(
        f"{path} has config.json but no weights (*.safetensors); the download is incomplete"
    )


def _cache_repo_name(path: Path) -> str | None:
    """``RoboBrain2.5-8B-NV`` for a Hugging Face cache snapshot ``.../models--BAAI--RoboBrain2.5-8B-NV/snapshots/<sha>``."""
    for part in reversed(path.resolve().parts):
        if part.startswith("models--") and part.count("--") >= 2:
            return part.split("--", 2)[2]
    return None


def recognise_directory(path: Path, config: dict, metadata: dict) -> tuple[ModelEntry | None, str]:
    """The registry entry a checkpoint directory is, and which rule said so (the module docstring's order).

    A name only counts when its entry has the directory's architecture (``config.json``), so a
    Qwen2.5-VL fine-tune saved as ``Qwen3-VL-2B-Instruct`` is not taken for Qwen3-VL."""
    arch = config.get("model_type")
    name = metadata.get("registry_name")
    if name is not None:
        if not isinstance(name, str) or name not in MODELS:
            close = nearest(name, MODELS)
            hint = f"; did you mean {close!r}?" if close else ""
            raise CheckpointError(
                f"{path / METADATA_FILE}: registry_name {name!r} is not in the registry{hint}"
            )
        return MODELS[name], f"{METADATA_FILE} registry_name"
    for candidate in (path.name, _cache_repo_name(path)):
        entry = entry_by_repo_name(candidate) if candidate else None
        if entry is not None and not entry.embedded and entry.arch == arch:
            return entry, f"directory name {candidate!r}"
    origin = config.get("_name_or_path")
    if isinstance(origin, str) and origin.count("/") == 1 and not origin.startswith((".", "/", "~")):
        entry = entry_by_hf_id(origin)
        if entry is not None and not entry.embedded and entry.arch == arch:
            return entry, f"config.json _name_or_path {origin!r}"
    return None, "architecture default"


def _metadata_pixels(metadata: dict, key: str, path: Path) -> int | None:
    value = metadata.get(key)
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
        raise CheckpointError(
            f"{path / METADATA_FILE}: {key} must be a positive integer number of pixels, got {value!r}"
        )
    return value


# Image processors that transformers renamed: the name in preprocessor_config.json -> today's.
_RENAMED_IMAGE_PROCESSORS = {"Qwen2_5_VLImageProcessor": "Qwen2VLImageProcessor"}


def check_preprocessor(path: Path) -> None:
    """Refuse a preprocessor config that names an image processor transformers no longer has.

    Why: older Qwen2.5-VL fine-tunes name ``Qwen2_5_VLImageProcessor``, which ends in a bare
    ``ValueError`` deep inside ``AutoProcessor``; the fix is one word in one file."""
    file = path / "preprocessor_config.json"
    if not file.exists():
        return
    kind = _read_json(file).get("image_processor_type")
    if kind in _RENAMED_IMAGE_PROCESSORS:
        raise CheckpointError(
            f"{file}: image_processor_type {kind!r} no longer exists in transformers; change it to "
            f"{_RENAMED_IMAGE_PROCESSORS[kind]!r} (the same processor under its current name)"
        )


def resolve_checkpoint(
    spec: str, allow_pickle: bool = False, grammar: str | None = None
) -> ResolvedCheckpoint:
    """Locate ``spec`` and read what it is; ``grammar`` overrides the answer grammar."""
    path, entry = locate(spec)
    config = _read_json(path / "config.json")
    check_config_sizes(path / "config.json", config)
    arch = config.get("model_type", "")
    if arch not in SUPPORTED_ARCHES:
        raise CheckpointError(
            f"{path / 'config.json'}: model_type {arch!r} (architectures {config.get('architectures')}) is not "
            f"supported; supported: {', '.join(SUPPORTED_ARCHES)}"
        )
    files = weight_files(path, allow_pickle)
    check_tokenizer(path)
    metadata = _read_json(path / METADATA_FILE) if (path / METADATA_FILE).exists() else {}
    if not isinstance(metadata, dict):
        raise CheckpointError(
            f"{path / METADATA_FILE} must hold a JSON object, got {type(metadata).__name__}"
        )
    recognised_by = "registry name"
    if entry is None:
        entry, recognised_by = recognise_directory(path, config, metadata)
    chosen = grammar or metadata.get("grammar") or (entry.grammar if entry else DEFAULT_GRAMMAR_BY_ARCH[arch])
    thinking = (
        bool(metadata["thinking"])
        if "thinking" in metadata
        else (entry.thinking if entry else _template_thinks(path))
    )
    pixels = dict(entry_pixels(entry) if entry else DEFAULT_PIXELS_BY_ARCH[arch])
    for key in ("min_pixels", "max_pixels"):
        pixels[key] = _metadata_pixels(metadata, key, path) or pixels[key]
    suffix = metadata.get("generation_suffix", entry.generation_suffix if entry else "")
    if not isinstance(suffix, str):
        raise CheckpointError(f"{path / METADATA_FILE}: generation_suffix must be a string, got {suffix!r}")
    return ResolvedCheckpoint(
        path=path,
        arch=arch,
        grammar=chosen,
        thinking=thinking,
        entry=entry,
        weight_files=files,
        min_pixels=pixels["min_pixels"],
        max_pixels=pixels["max_pixels"],
        generation_suffix=suffix,
        recognised_by=recognised_by,
    )


def entry_pixels(entry: ModelEntry) -> dict[str, int]:
    return {"min_pixels": entry.min_pixels, "max_pixels": entry.max_pixels}


def _chat_template_text(path: Path) -> str | None:
    if (path / "chat_template.jinja").exists():
        return (path / "chat_template.jinja").read_text()
    for name in ("chat_template.json", "tokenizer_config.json", "processor_config.json"):
        if (path / name).exists():
            template = _read_json(path / name).get("chat_template")
            if isinstance(template, str):
                return template
    return None


def _template_thinks(path: Path) -> bool:
    """A Thinking checkpoint's generation prompt opens ``<think>``: render the template and look."""
    template = _chat_template_text(path)
    if not template or "<think>" not in template:
        return False
    from jinja2.sandbox import ImmutableSandboxedEnvironment

    try:
        env = ImmutableSandboxedEnvironment(trim_blocks=True, lstrip_blocks=True)
        prompt = env.from_string(template).render(
            messages=[{"role": "user", "content": [{"type": "text", "text": "hi"}]}],
            add_generation_prompt=True,
        )
    except Exception:  # noqa: BLE001 - a template we cannot render here is treated as non-thinking
        return False
    return prompt.rstrip().endswith("<think>")
