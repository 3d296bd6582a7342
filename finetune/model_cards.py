"""Model cards (``README.md``) for what ``tune`` writes: the adapter folder, a fully tuned model, a merge.

Why: peft's ``save_pretrained`` leaves its unfilled template ("[More Information Needed]" forty
times), and a merged or fully tuned folder used to carry a copy of the *base's* card, so it described
a model it was not. Each card here is filled from one source, the run record that ``tune`` writes
as ``tune_config.json`` beside the weights (its config, base, steps, samples, evaluation) and the
``data_manifest.json`` beside it (hashed here, so the card names exactly the data it was tuned on);
``tune merge`` reads the adapter's copies of the same two files. Pure text: no torch, no I/O but
reading those files.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any


def manifest_digest(manifest_file: str | Path) -> str | None:
    """The sha256 of a ``data_manifest.json`` (``sha256sum`` gives the same), or ``None`` when absent."""
    path = Path(manifest_file)
    return hashlib.sha256(path.read_bytes()).hexdigest() if path.is_file() else None


def _front_matter(record: dict, library: str, tags: tuple[str, ...]) -> str:
    base = record.get("base_hf_id") or record.get("base_checkpoint", "")
    lines = ["---", f"base_model: {json.dumps(base)}", f"library_name: {library}", "tags:"]
    lines += [f"- {tag}" for tag in tags]
    return "\n".join(lines + ["---", ""])


def _base_name(record: dict) -> str:
    name = record.get("base_registry_name")
    return (
        f"`{name}` ({record.get('base_checkpoint', '')})"
        if name
        else f"`{record.get('base_checkpoint', '')}`"
    )


def _method(tune: dict) -> str:
    adapter = tune.get("adapter", {})
    if adapter.get("method") == "full":
        what = "full tuning of the language model"
    else:
        what = (
            f"LoRA r {adapter.get('r')}, alpha {adapter.get('alpha'):g}, dropout {adapter.get('dropout'):g}"
            " on the language model's linear layers"
        )
    extras = [
        words
        for key, words in (("tune_vision", "the vision blocks"), ("tune_merger", "the vision merger in full"))
        if adapter.get(key)
    ]
    if adapter.get("language_layers"):
        extras.append(f"only text layers {list(adapter['language_layers'])}")
    frozen = "" if adapter.get("tune_vision") else "; vision tower frozen"
    return what + (" + " + ", ".join(extras) if extras else "") + frozen


def _data_rows(record: dict, manifest: dict | None, digest: str | None) -> list[tuple[str, str]]:
    tune = record.get("tune", {})
    if manifest is None:
        return [("data", f"`{tune.get('data_dir', '?')}` (no data_manifest.json beside it)")]
    splits = manifest.get("splits", {})
    train = splits.get(tune.get("data", {}).get("train_split", "train"), {})
    stages = ", ".join(f"{stage} {n}" for stage, n in sorted(train.get("stages", {}).items()))
    rows = [
        ("data", f"`{manifest.get('data_dir', tune.get('data_dir', '?'))}`"),
        (
            "train records",
            f"{train.get('records', '?')} ({stages})" if stages else str(train.get("records", "?")),
        ),
        ("val", record.get("val") or "?"),
    ]
    if digest:
        rows.append(("data manifest", f"`data_manifest.json`, sha256 `{digest}`"))
    return rows


def _training_rows(record: dict) -> list[tuple[str, str]]:
    tune = record.get("tune", {})
    loop, optim = tune.get("loop", {}), tune.get("optim", {})
    steps = f"{record.get('step', '?')} optimizer steps"
    if record.get("total_steps"):
        steps += f" of {record['total_steps']}"
    steps += (
        f", {record.get('samples_seen', '?')} samples, batch {loop.get('batch_size')} x "
        f"{loop.get('grad_accum')} accumulation, lr {optim.get('lr')} ({optim.get('schedule')}), {loop.get('precision')}"
    )
    evaluation = record.get("evaluation") or {}
    if evaluation.get("final_eval_loss") is not None:
        loss = (
            f"{evaluation['final_eval_loss']:.4f} at step {evaluation['final_eval_step']} (best "
            f"{evaluation['best_eval_loss']:.4f} at step {evaluation['best_eval_step']})"
        )
    else:
        loss = "not evaluated"
    rows = [("preset", f"`{tune.get('preset') or '(none)'}`"), ("training", steps), ("val loss", loss)]
    if evaluation.get("answer_accuracy") is not None:
        rows.append(("val answer accuracy", f"{evaluation['answer_accuracy']:.3f} (greedy, last evaluation)"))
    return rows


def _table(rows: list[tuple[str, str]]) -> str:
    return "\n".join(["| | |", "| --- | --- |"] + [f"| {key} | {value} |" for key, value in rows])


def adapter_card(record: dict, manifest: dict | None, digest: str | None, folder: str | Path) -> str:
    """The card of ``OUT/adapter``: what it was tuned on and from, how far, and how to serve it."""
    tune = record.get("tune", {})
    base = record.get("base_registry_name") or record.get("base_checkpoint", "BASE")
    rows = [
        ("base model", _base_name(record)),
        ("answer grammar", f"`{record.get('grammar', '?')}`"),
        ("method", _method(tune)),
        *_training_rows(record),
        *_data_rows(record, manifest, digest),
    ]
    return (
        _front_matter(record, "peft", ("unilm-nav", "lora", "robotics"))
        + f"\n# LoRA adapter for {base} (unilm-nav tune)\n\n"
        "A peft LoRA adapter written by `unilm-nav tune`: it changes the base model's answers to the "
        "navigation pipeline's prompts (affordance point, view choice, base pose). It is not a model by "
        "itself: serve it on its base.\n\n" + _table(rows) + "\n\n## Use\n\n```bash\n"
        f"unilm-nav run --model {base} --adapter {folder} ...\n"
        f"unilm-nav eval --model {base} --adapter {folder} --split val --out runs/eval-adapter\n"
        f"unilm-nav tune merge {folder} --out MERGED   # one checkpoint for --model (and vLLM)\n"
        "```\n\nBeside it: `tune_config.json` (the resolved config and this run's record), "
        "`data_manifest.json` (every file read, with sha256), `adapter_config.json` and "
        "`adapter_model.safetensors` (peft's own).\n"
    )


def checkpoint_card(
    record: dict,
    manifest: dict | None,
    digest: str | None,
    folder: str | Path,
    adapter: str | None = None,
    dtype: str | None = None,
) -> str:
    """The card of a fully tuned ``OUT/model`` or of a ``tune merge`` (``adapter`` set): its own, not the base's."""
    tune = record.get("tune", {})
    merged = adapter is not None
    rows = [("base model", _base_name(record))]
    if merged:
        rows.append(
            ("adapter", f"`{adapter}`, merged into the base weights" + (f" ({dtype})" if dtype else ""))
        )
    rows += [("answer grammar", f"`{record.get('grammar', '?')}`"), ("method", _method(tune))]
    if tune:
        rows += _training_rows(record) + _data_rows(record, manifest, digest)
    else:
        rows.append(("training", "unknown: the adapter folder has no tune_config.json"))
    how = "a LoRA adapter merged into its base" if merged else "the base model tuned in full"
    return (
        _front_matter(record, "transformers", ("unilm-nav", "merged-lora" if merged else "full-finetune"))
        + f"\n# {Path(folder).name} (unilm-nav tune{' merge' if merged else ''})\n\n"
        f"A complete checkpoint, {how} by `unilm-nav tune`: weights, config, processor, tokenizer, chat "
        "template and `unilm_nav.json` (answer grammar, pixel budget, `tuned_from`). It is not the base "
        "model and has no registry name of its own.\n\n"
        + _table(rows)
        + f"\n\n## Use\n\n```bash\nunilm-nav run --model {folder} ...\n"
        f"unilm-nav eval --model {folder} --split val --out runs/eval-tuned\n```\n"
    )


def read_run_record(folder: str | Path) -> tuple[dict, dict | None, str | None]:
    """``(record, manifest, manifest sha256)`` from a folder's ``tune_config.json`` and ``data_manifest.json``
    (``{}`` / ``None`` for what is missing)."""
    folder = Path(folder)
    record: dict[str, Any] = {}
    if (folder / "tune_config.json").is_file():
        record = json.loads((folder / "tune_config.json").read_text())
    manifest_file = folder / "data_manifest.json"
    manifest = json.loads(manifest_file.read_text()) if manifest_file.is_file() else None
    return record, manifest, manifest_digest(manifest_file)
