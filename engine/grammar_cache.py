"""xgrammar's tokenizer tables and compiled grammars, built once per process and kept on disk.

Why: at a real checkpoint's vocabulary, building xgrammar's ``TokenizerInfo`` and compiling the
Qwen3-VL point schema are the slow part of the first constrained answer, in every process that
constrains one (each ``unilm-nav eval`` worker, each ``run``, each test session); reading both back
from JSON is much faster (docs/real_checkpoints.md, "Performance at the real vocabulary", its
"Where the time goes" table). The files are xgrammar's
own JSON serialisation, so loading one never runs code; a file that does not load (another xgrammar
version, a torn write) is rebuilt and replaced.

The folder is ``$UNILM_NAV_CACHE_DIR/xgrammar`` (default ``~/.cache/unilm_nav/xgrammar``);
``UNILM_NAV_CACHE_DIR=off`` keeps everything in memory.
"""

from __future__ import annotations

import hashlib
import os
import threading
from pathlib import Path
from typing import Sequence

_LOCK = threading.Lock()
_INFOS: dict[str, object] = {}
_COMPILERS: dict[str, object] = {}
_GRAMMARS: dict[tuple[str, str, str], object] = {}


def cache_dir() -> Path | None:
    """Where the files go, or ``None`` when the disk cache is off."""
    value = os.environ.get("UNILM_NAV_CACHE_DIR", "~/.cache/unilm_nav")
    if value.strip().lower() in ("", "off", "0", "none"):
        return None
    return Path(value).expanduser() / "xgrammar"


def _tokenizer_files_digest(tokenizer) -> str | None:
    """A digest of the tokenizer's own files, or ``None`` when it has none on disk to name it by."""
    folder = Path(str(getattr(tokenizer, "name_or_path", "") or ""))
    files = [
        folder / name for name in ("tokenizer.json", "tokenizer_config.json") if (folder / name).is_file()
    ]
    if not files:
        return None
    digest = hashlib.sha256()
    for file in files:
        digest.update(file.name.encode() + b"\0" + file.read_bytes())
    return digest.hexdigest()


def tokenizer_key(tokenizer, vocab_size: int, stop_token_ids: Sequence[int]) -> str:
    """What identifies a tokenizer table: its files, the model's vocabulary size, the stop ids, xgrammar's format."""
    import xgrammar as xgr

    files = _tokenizer_files_digest(tokenizer)
    text = f"{files or id(tokenizer)}|{vocab_size}|{list(stop_token_ids)}|{xgr.get_serialization_version()}"
    return ("disk-" if files else "mem-") + hashlib.sha256(text.encode()).hexdigest()[:32]


def _read(path: Path | None) -> str | None:
    if path is None or not path.is_file():
        return None
    try:
        return path.read_text()
    except OSError:
        return None


def _write(path: Path | None, text: str) -> None:
    if path is None:
        return
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(text)
        tmp.replace(path)
    except OSError:
        pass  # a read-only home or full disk costs only the next process's build time


def tokenizer_info(tokenizer, vocab_size: int, stop_token_ids: Sequence[int]):
    """xgrammar's ``TokenizerInfo`` for ``tokenizer`` (from memory, then disk, then built)."""
    import xgrammar as xgr

    key = tokenizer_key(tokenizer, vocab_size, stop_token_ids)
    with _LOCK:
        if key in _INFOS:
            return key, _INFOS[key]
    folder = cache_dir()
    path = folder / f"tokenizer-{key}.json" if folder and key.startswith("disk-") else None
    info = None
    text = _read(path)
    if text is not None:
        try:
            info = xgr.TokenizerInfo.deserialize_json(text)
        except Exception:  # noqa: BLE001 - any unreadable file is rebuilt
            info = None
    if info is None:
        info = xgr.TokenizerInfo.from_huggingface(
            tokenizer, vocab_size=vocab_size, stop_token_ids=list(stop_token_ids)
        )
        _write(path, info.serialize_json())
    with _LOCK:
        _INFOS.setdefault(key, info)
        return key, _INFOS[key]


def _compiler(key: str, info):
    import xgrammar as xgr

    with _LOCK:
        if key not in _COMPILERS:
            _COMPILERS[key] = xgr.GrammarCompiler(info, max_threads=1)
        return _COMPILERS[key]


def compiled_grammar(key: str, info, kind: str, source: str):
    """The compiled grammar of ``source`` (``kind``: json_schema | regex | ebnf) for tokenizer ``key``."""
    import xgrammar as xgr

    memo = (key, kind, source)
    with _LOCK:
        if memo in _GRAMMARS:
            return _GRAMMARS[memo]
    folder = cache_dir()
    digest = hashlib.sha256(f"{kind}|{source}".encode()).hexdigest()[:32]
    path = folder / f"grammar-{key}-{digest}.json" if folder and key.startswith("disk-") else None
    grammar = None
    text = _read(path)
    if text is not None:
        try:
            grammar = xgr.CompiledGrammar.deserialize_json(text, info)
        except Exception:  # noqa: BLE001 - any unreadable file is rebuilt
            grammar = None
    if grammar is None:
        compiler = _compiler(key, info)
        if kind == "json_schema":
            grammar = compiler.compile_json_schema(source, any_whitespace=False, strict_mode=True)
        elif kind == "regex":
            grammar = compiler.compile_regex(source)
        else:
            grammar = compiler.compile_grammar(source)
        _write(path, grammar.serialize_json())
    with _LOCK:
        _GRAMMARS.setdefault(memo, grammar)
        return _GRAMMARS[memo]
