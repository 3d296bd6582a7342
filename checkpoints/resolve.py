"""Find a checkpoint on local disk from a registry name, a Hugging Face id or a directory: offline.

Order: an existing directory; ``$UNILM_NAV_MODEL_DIR/<name>`` or ``/<repo name>``; the Hugging Face
cache (``local_files_only``). Nothing is ever downloaded; a miss says exactly where to put weights.
What the checkpoint *is* comes from its ``config.json`` (``model_type``), never from its path.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

from .registry import DEFAULT_GRAMMAR_BY_ARCH, EMBEDDED_ROOT, MODELS, ModelEntry, entry_by_hf_id

METADATA_FILE = "unilm_nav.json"
SUPPORTED_ARCHES = ("qwen3_vl", "qwen3_vl_moe", "qwen2_5_vl")


class CheckpointError(RuntimeError):
    """A checkpoint is missing, incomplete or of an unsupported kind; the message says what to do."""


@dataclass(frozen=True)
class ResolvedCheckpoint:
    """A checkpoint directory and what the engine needs to know to serve it."""

    path: Path
    arch: str
    grammar: str
    thinking: bool
    entry: ModelEntry | None
    weight_files: tuple[str, ...]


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
        f"  huggingface-cli download {hf_id} --local-dir {base / hf_id.split('/')[-1]}\n"
        f"then pass that directory as --model, or set UNILM_NAV_MODEL_DIR={base} and pass {spec!r}, "
        f"or place it in the Hugging Face cache (HF_HOME)."
    )


def locate(spec: str) -> tuple[Path, ModelEntry | None]:
    """The directory holding ``spec`` and its registry entry (if any); raises ``CheckpointError``."""
    path = Path(spec).expanduser()
    if path.is_dir():
        return path, None
    entry = MODELS.get(spec) or entry_by_hf_id(spec)
    if entry is None and "/" not in spec:
        import difflib

        close = difflib.get_close_matches(spec, list(MODELS), n=1)
        hint = f" Did you mean {close[0]!r}?" if close else ""
        raise CheckpointError(
            f"{spec!r} is neither a directory, a registry name nor a Hugging Face id.{hint} "
            f"Registry names: {', '.join(sorted(MODELS))}"
        )
    if entry is not None and entry.embedded:
        embedded = EMBEDDED_ROOT / entry.embedded
        if (embedded / "config.json").exists():
            return embedded, entry
        raise CheckpointError(f"{spec!r} is the embedded default model, but {embedded} holds no checkpoint: "
                              "reinstall the package, or rebuild it with the recipe in its model card")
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
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise CheckpointError(f"{path} is missing: a checkpoint directory needs config.json") from None
    except json.JSONDecodeError as error:
        raise CheckpointError(f"{path} is not valid JSON: {error}") from None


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
    raise CheckpointError(f"{path} has config.json but no weights (*.safetensors); the download is incomplete")


def resolve_checkpoint(spec: str, allow_pickle: bool = False, grammar: str | None = None) -> ResolvedCheckpoint:
    """Locate ``spec`` and read what it is; ``grammar`` overrides the answer grammar."""
    path, entry = locate(spec)
    config = _read_json(path / "config.json")
    arch = config.get("model_type", "")
    if arch not in SUPPORTED_ARCHES:
        raise CheckpointError(
            f"{path / 'config.json'}: model_type {arch!r} (architectures {config.get('architectures')}) is not "
            f"supported; supported: {', '.join(SUPPORTED_ARCHES)}"
        )
    files = weight_files(path, allow_pickle)
    metadata = _read_json(path / METADATA_FILE) if (path / METADATA_FILE).exists() else {}
    if entry is None and metadata.get("registry_name") in MODELS:
        entry = MODELS[metadata["registry_name"]]
    chosen = grammar or metadata.get("grammar") or (entry.grammar if entry else DEFAULT_GRAMMAR_BY_ARCH[arch])
    thinking = bool(metadata["thinking"]) if "thinking" in metadata else (entry.thinking if entry else _template_thinks(path))
    return ResolvedCheckpoint(path=path, arch=arch, grammar=chosen, thinking=thinking, entry=entry, weight_files=files)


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
            messages=[{"role": "user", "content": [{"type": "text", "text": "hi"}]}], add_generation_prompt=True
        )
    except Exception:  # noqa: BLE001 - a template we cannot render here is treated as non-thinking
        return False
    return prompt.rstrip().endswith("<think>")
