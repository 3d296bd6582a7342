"""Issue 28's bad-input corpus: every command, given a bad file, folder, checkpoint or flag, refuses it
as a user sees it: exit status 2, one line on stderr that names the file, field or flag, no traceback.

Each case runs ``python -m unilm_nav.engine.cli ...`` in a subprocess, on inputs built in ``tmp_path``
from real things: an episode (``make_episode`` + ``save_episode``), a dataset written by ``unilm-nav
gen`` (``scene_records``), a tiny real-architecture checkpoint (``tiny_qwen3_vl``), each then broken
one way. A command that would load a model must refuse before loading it. argparse's refusals keep its
usage lines above the one ``error:`` line; the line counted is that one.

``python scripts/bad_input_report.py`` runs the same cases outside pytest and prints the counts
(clean / traceback / silently accepted / other) that docs/robustness.md reports.
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
import shutil
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import pytest

TIMEOUT_S = 120


@dataclass(frozen=True)
class Inputs:
    """The real, good inputs each case copies and breaks."""

    episode: Path  # a saved episode folder (2 views)
    answers: Path  # a replay answers file that parses
    checkpoint: Path  # a tiny qwen3_vl checkpoint
    dataset: Path  # a dataset written by unilm-nav gen (manifest layout)


@dataclass(frozen=True)
class Case:
    """``argv(inputs, tmp)`` builds the broken input under ``tmp`` and returns the command's arguments;
    ``names``: what the error line must contain (the file, field or flag). ``known``: why this case is
    not clean yet and which file owns the fix (an xfail, strict: a fix turns it into a failure that
    says to drop the note)."""

    id: str
    argv: Callable[[Inputs, Path], list[str]]
    names: tuple[str, ...]
    stdin: bytes = b""
    env: dict = field(default_factory=dict)
    known: str = ""


def make_inputs(root: Path, checkpoint: Path, dataset: Path) -> Inputs:
    from unilm_nav.engine.episode import save_episode
    from unilm_nav.engine.synthetic_episode import make_episode

    episode = save_episode(make_episode(num_views=2), root / "episode")
    answers = root / "answers.jsonl"
    answers.write_text(json.dumps({"stage": "view_selection", "text": '{"ID": 0}'}) + "\n")
    return Inputs(episode, answers, Path(checkpoint), Path(dataset))


# --- building broken copies ----------------------------------------------------------------------------


def _copy(src: Path, tmp: Path, name: str) -> Path:
    return Path(shutil.copytree(src, tmp / name, symlinks=True))


def _episode_json(inputs: Inputs, tmp: Path, edit: Callable[[dict], object]) -> Path:
    folder = _copy(inputs.episode, tmp, "ep")
    doc = json.loads((folder / "episode.json").read_text())
    edited = edit(doc)
    (folder / "episode.json").write_text(edited if isinstance(edited, str) else json.dumps(doc))
    return folder


def _episode_file(inputs: Inputs, tmp: Path, name: str, data: bytes | None) -> Path:
    folder = _copy(inputs.episode, tmp, "ep")
    (folder / name).unlink()
    if data is not None:
        (folder / name).write_bytes(data)
    return folder


def _symlinked_view(inputs: Inputs, tmp: Path) -> Path:
    folder = _copy(inputs.episode, tmp, "ep")
    outside = tmp / "outside.png"
    shutil.copyfile(folder / "rgb_0.png", outside)
    (folder / "rgb_0.png").unlink()
    (folder / "rgb_0.png").symlink_to(outside)
    return folder


def _jpeg_bytes() -> bytes:
    import io

    import numpy as np
    from PIL import Image

    buffer = io.BytesIO()
    Image.fromarray(np.zeros((640, 480, 3), np.uint8)).save(buffer, format="JPEG")
    return buffer.getvalue()


def _set(path: list, value) -> Callable[[dict], None]:
    def edit(doc):
        target = doc
        for key in path[:-1]:
            target = target[key]
        target[path[-1]] = value

    return edit


def _checkpoint(inputs: Inputs, tmp: Path, edit: Callable[[Path], None]) -> Path:
    folder = _copy(inputs.checkpoint, tmp, "ckpt")
    edit(folder)
    return folder


def _edit_weights(folder: Path, edit) -> None:
    from safetensors.torch import load_file, save_file

    tensors = load_file(folder / "model.safetensors")
    save_file(edit(tensors), folder / "model.safetensors", metadata={"format": "pt"})


def _nan_weights(folder: Path) -> None:
    _edit_weights(folder, lambda t: {k: v.float().fill_(float("nan")).to(v.dtype) for k, v in t.items()})


def _half_weights(folder: Path) -> None:
    _edit_weights(folder, lambda t: dict(list(t.items())[: len(t) // 2]))


def _edit_config(edit) -> Callable[[Path], None]:
    def apply(folder: Path) -> None:
        doc = json.loads((folder / "config.json").read_text())
        edit(doc)
        (folder / "config.json").write_text(json.dumps(doc))

    return apply


def _manifest(inputs: Inputs, tmp: Path, edit: Callable[[dict, Path], None]) -> Path:
    """A copy of the dataset with its first train shard's manifest entry edited (``edit(entry, ds)``)."""
    ds = _copy(inputs.dataset, tmp, "ds")
    for manifest in sorted((ds / "manifests").glob("shard-*.json")):
        doc = json.loads(manifest.read_text())
        entry = doc["files"].get("train")
        if entry:
            edit(entry, ds)
            manifest.write_text(json.dumps(doc))
            return ds
    raise AssertionError(f"no train shard in {ds}")


def _train_shard(ds: Path) -> Path:
    return sorted((ds / "data" / "train").glob("*.parquet"))[0]


def _truncated_shard(inputs: Inputs, tmp: Path) -> Path:
    ds = _copy(inputs.dataset, tmp, "ds")
    shard = _train_shard(ds)
    shard.write_bytes(shard.read_bytes()[: shard.stat().st_size // 2])
    return ds


def _run_folder(tmp: Path, name: str, files: dict[str, str]) -> Path:
    folder = tmp / name
    folder.mkdir()
    for file, text in files.items():
        (folder / file).write_text(text)
    return folder


def _file(tmp: Path, name: str, data: bytes | str) -> Path:
    path = tmp / name
    path.write_bytes(data.encode() if isinstance(data, str) else data)
    return path


def _gen_out_with_config(tmp: Path, text: str) -> Path:
    return _run_folder(tmp, "gen-out", {"config.json": text})


# --- the corpus ----------------------------------------------------------------------------------------

REPLAY = ["--backend", "replay"]


def _run(folder_fn, *extra: str):
    """``unilm-nav run`` on the folder ``folder_fn(inputs, tmp)`` with the replay backend."""
    return lambda i, t: [
        "run",
        str(folder_fn(i, t)),
        *REPLAY,
        "--answers",
        str(i.answers),
        "--out",
        str(t / "o"),
        *extra,
    ]


def _run_model(ckpt_fn):
    return lambda i, t: [
        "run",
        str(i.episode),
        "--model",
        str(ckpt_fn(i, t)),
        "--out",
        str(t / "o"),
        "--device",
        "cpu",
    ]


def _tune(data_fn, *extra: str):
    return lambda i, t: [
        "tune",
        "--data",
        str(data_fn(i, t)),
        "--out",
        str(t / "tune"),
        "--preset",
        "scratch-tiny",
        "--model",
        "CKPT",
        *extra,
    ]


def _eval(*extra: str):
    return lambda i, t: ["eval", "--split", "smoke", "--episodes", "1", "--no-progress", *extra]


def _with_out(*extra: str):
    return lambda i, t: _eval(*extra)(i, t) + ["--out", str(t / "run")]


def _gen(*extra: str):
    return lambda i, t: ["gen", "--out", str(t / "gen-out"), "--scenes", "1", "--no-progress", *extra]


def _generate(*extra: str, model=None):
    return lambda i, t: [
        "generate",
        "--model",
        str(model(i, t) if model else i.checkpoint),
        "--prompt",
        "hi",
        "--device",
        "cpu",
        *extra,
    ]


def _demo(*extra: str):
    return lambda i, t: ["demo", "--out", str(t / "demo"), *extra]


NESTED = '{"a": ' * 100_000 + "1" + "}" * 100_000
PARSE = ["parse", "--format", "qwen3-vl", "--width", "640", "--height", "480"]
EVAL_CONFIG = json.dumps({"method": {"baseline": "random"}, "split": "smoke"})

CASES: list[Case] = [
    # run: a broken episode folder (replay backend: nothing to load)
    Case("run-missing-folder", lambda i, t: _run(lambda i, t: t / "nope")(i, t), ("nope",)),
    Case(
        "run-episode-json-broken", _run(lambda i, t: _episode_json(i, t, lambda d: "{bad")), ("episode.json",)
    ),
    Case(
        "run-episode-json-nested", _run(lambda i, t: _episode_json(i, t, lambda d: NESTED)), ("episode.json",)
    ),
    Case(
        "run-episode-json-list", _run(lambda i, t: _episode_json(i, t, lambda d: "[1, 2]")), ("episode.json",)
    ),
    Case(
        "run-episode-json-missing",
        _run(lambda i, t: _episode_file(i, t, "episode.json", None)),
        ("episode.json",),
    ),
    Case(
        "run-fx-overflow",
        _run(
            lambda i, t: _episode_json(
                i, t, lambda d: re.sub(r'"fx": [-+.e0-9]+', '"fx": 1e400', json.dumps(d), count=1)
            )
        ),
        ("fx",),
    ),
    Case(
        "run-fx-negative",
        _run(lambda i, t: _episode_json(i, t, _set(["views", 0, "intrinsics", "fx"], -5.0))),
        ("fx",),
    ),
    Case(
        "run-pose-strings",
        _run(lambda i, t: _episode_json(i, t, _set(["views", 0, "base_pose"], ["1", "2", "3"]))),
        ("base_pose",),
    ),
    Case(
        "run-transform-not-4x4",
        _run(lambda i, t: _episode_json(i, t, _set(["views", 0, "T_world_cam"], [[1, 0], [0, 1]]))),
        ("T_world_cam",),
    ),
    Case(
        "run-num-views-wrong", _run(lambda i, t: _episode_json(i, t, _set(["num_views"], 7))), ("num_views",)
    ),
    Case("run-unknown-robot", _run(lambda i, t: _episode_json(i, t, _set(["robot"], "robbie"))), ("robbie",)),
    Case(
        "run-unknown-task-kind",
        _run(lambda i, t: _episode_json(i, t, _set(["task", "kind"], "juggle"))),
        ("juggle",),
    ),
    Case(
        "run-object-name-1mb",
        _run(lambda i, t: _episode_json(i, t, _set(["task", "object_name"], "x" * 1_000_000))),
        ("object_name",),
    ),
    Case(
        "run-object-name-surrogate",
        _run(lambda i, t: _episode_json(i, t, _set(["task", "object_name"], "cup\udc80"))),
        ("object_name",),
    ),
    Case(
        "run-object-name-empty",
        _run(lambda i, t: _episode_json(i, t, _set(["task", "object_name"], ""))),
        ("object_name",),
    ),
    Case(
        "run-format-version",
        _run(lambda i, t: _episode_json(i, t, _set(["format_version"], 99))),
        ("format_version",),
    ),
    Case("run-rgb-missing", _run(lambda i, t: _episode_file(i, t, "rgb_0.png", None)), ("rgb_0.png",)),
    Case(
        "run-rgb-jpeg-bytes",
        _run(lambda i, t: _episode_file(i, t, "rgb_0.png", _jpeg_bytes())),
        ("rgb_0.png",),
    ),
    Case(
        "run-rgb-not-an-image", _run(lambda i, t: _episode_file(i, t, "rgb_0.png", b"hello")), ("rgb_0.png",)
    ),
    Case(
        "run-depth-not-npy", _run(lambda i, t: _episode_file(i, t, "depth_0.npy", b"hello")), ("depth_0.npy",)
    ),
    Case("run-rgb-symlink-outside", _run(_symlinked_view), ("rgb_0.png",)),
    # run: flags and the model
    Case(
        "run-answers-missing",
        lambda i, t: ["run", str(i.episode), *REPLAY, "--answers", str(t / "none.jsonl")],
        ("none.jsonl",),
    ),
    Case(
        "run-answers-not-json",
        lambda i, t: ["run", str(i.episode), *REPLAY, "--answers", str(_file(t, "a.jsonl", "{bad\n"))],
        ("a.jsonl",),
    ),
    Case(
        "run-answers-not-utf8",
        lambda i, t: [
            "run",
            str(i.episode),
            *REPLAY,
            "--answers",
            str(_file(t, "a.jsonl", b'{"stage": "\xff"}\n')),
        ],
        ("a.jsonl",),
    ),
    Case("run-preset-typo", _run(lambda i, t: i.episode, "--preset", "defualt"), ("defualt",)),
    Case(
        "run-stage-model-unknown",
        _run(lambda i, t: i.episode, "--stage-model", "juggling=x"),
        ("--stage-model",),
    ),
    Case(
        "run-openai-without-url", lambda i, t: ["run", str(i.episode), "--backend", "openai"], ("--base-url",)
    ),
    Case(
        "run-url-without-openai",
        _run(lambda i, t: i.episode, "--base-url", "http://localhost:1"),
        ("--base-url",),
    ),
    Case("run-max-retries-negative", _run(lambda i, t: i.episode, "--max-retries", "-1"), ("--max-retries",)),
    Case("run-model-missing", _run_model(lambda i, t: t / "no-model"), ("no-model",)),
    Case(
        "run-model-nan-weights",
        _run_model(lambda i, t: _checkpoint(i, t, _nan_weights)),
        ("ckpt",),
    ),
    Case(
        "run-model-half-weights",
        _run_model(lambda i, t: _checkpoint(i, t, _half_weights)),
        ("ckpt",),
    ),
    Case(
        "run-model-no-tokenizer",
        _run_model(lambda i, t: _checkpoint(i, t, lambda f: (f / "tokenizer.json").unlink())),
        ("tokenizer.json",),
    ),
    Case(
        "run-model-config-not-utf8",
        _run_model(
            lambda i, t: _checkpoint(i, t, lambda f: (f / "config.json").write_bytes(b'{"a": "\xff"}'))
        ),
        ("config.json",),
    ),
    Case(
        "run-model-unknown-grammar",
        _run_model(
            lambda i, t: _checkpoint(
                i, t, lambda f: (f / "unilm_nav.json").write_text(json.dumps({"grammar": "klingon"}))
            )
        ),
        ("unilm_nav.json",),
    ),
    # gen
    Case("gen-scenes-zero", lambda i, t: ["gen", "--out", str(t / "g"), "--scenes", "0"], ("--scenes",)),
    Case("gen-image-scale-tiny", _gen("--image-scale", "1e-9"), ("--image-scale",)),
    Case("gen-workers-zero", _gen("--workers", "0"), ("--workers",)),
    Case("gen-shard-out-of-range", _gen("--shard", "3/2"), ("--shard",)),
    Case("gen-shard-size-zero", _gen("--shard-size", "0"), ("--shard-size",)),
    Case("gen-family-unknown", _gen("--families", "spaceship"), ("spaceship",)),
    Case("gen-tasks-unknown", _gen("--tasks", "juggle"), ("juggle",)),
    Case(
        "gen-out-is-a-file",
        lambda i, t: ["gen", "--out", str(_file(t, "f", "x")), "--scenes", "1"],
        ("--out",),
    ),
    Case(
        "gen-config-json-broken",
        lambda i, t: _gen()(i, t) if _gen_out_with_config(t, "{bad") else [],
        ("config.json",),
    ),
    Case(
        "gen-config-json-list",
        lambda i, t: _gen()(i, t) if _gen_out_with_config(t, "[1]") else [],
        ("config.json",),
    ),
    Case(
        "gen-config-json-no-dataset",
        lambda i, t: _gen()(i, t) if _gen_out_with_config(t, '{"seed": 1}') else [],
        ("config.json",),
    ),
    Case(
        "gen-config-json-not-utf8",
        lambda i, t: (
            _gen()(i, t) if (t / "gen-out").mkdir() or _file(t / "gen-out", "config.json", b"\xff") else []
        ),
        ("config.json",),
    ),
    Case(
        "gen-config-json-another-seed",
        lambda i, t: _gen("--seed", "12345")(i, t) if shutil.copytree(i.dataset, t / "gen-out") else [],
        ("config.json",),
    ),
    # episode
    Case(
        "episode-index-negative",
        lambda i, t: ["episode", "--out", str(t / "e"), "--index", "-1"],
        ("--index",),
    ),
    Case(
        "episode-family-unknown",
        lambda i, t: ["episode", "--out", str(t / "e"), "--family", "spaceship"],
        ("spaceship",),
    ),
    Case(
        "episode-image-scale-zero",
        lambda i, t: ["episode", "--out", str(t / "e"), "--image-scale", "0"],
        ("--image-scale",),
    ),
    Case("episode-out-is-a-file", lambda i, t: ["episode", "--out", str(_file(t, "f", "x"))], ("--out",)),
    # eval
    Case("eval-no-method", _with_out(), ("--baseline", "--model")),
    Case("eval-no-out", _eval("--baseline", "random"), ("--out",)),
    Case("eval-baseline-unknown", _with_out("--baseline", "oracel"), ("oracel",)),
    Case(
        "eval-baseline-and-model",
        _with_out("--baseline", "oracle", "--model", "x"),
        ("--baseline", "--model"),
    ),
    Case(
        "eval-episodes-zero",
        lambda i, t: ["eval", "--baseline", "random", "--episodes", "0", "--out", str(t / "r")],
        ("--episodes",),
    ),
    Case("eval-workers-zero", _with_out("--baseline", "random", "--workers", "0"), ("--workers",)),
    Case("eval-batch-zero", _with_out("--baseline", "random", "--batch", "0"), ("--batch",)),
    Case("eval-shard-out-of-range", _with_out("--baseline", "random", "--shard", "2/2"), ("--shard",)),
    Case("eval-image-scale-two", _with_out("--baseline", "random", "--image-scale", "2"), ("--image-scale",)),
    Case(
        "eval-preset-typo",
        lambda i, t: _with_out(*REPLAY, "--answers", str(i.answers), "--preset", "defualt")(i, t),
        ("defualt",),
    ),
    Case(
        "eval-baseline-stage-model",
        _with_out("--baseline", "oracle", "--stage-model", "affordance=x"),
        ("--stage-model",),
    ),
    Case(
        "eval-replay-stage-model",
        lambda i, t: _with_out(*REPLAY, "--answers", str(i.answers), "--stage-model", "affordance=x")(i, t),
        ("--stage-model",),
    ),
    Case(
        "eval-baseline-url",
        _with_out("--baseline", "oracle", "--base-url", "http://localhost:1"),
        ("--base-url",),
    ),
    Case(
        "eval-model-missing",
        lambda i, t: _with_out("--model", str(t / "no-model"), "--device", "cpu")(i, t),
        ("no-model",),
    ),
    Case(
        "eval-out-config-broken",
        lambda i, t: [
            "eval",
            "--baseline",
            "random",
            "--episodes",
            "1",
            "--no-progress",
            "--out",
            str(_run_folder(t, "r", {"config.json": "{bad"})),
        ],
        ("config.json",),
    ),
    Case(
        "eval-out-another-run",
        lambda i, t: [
            "eval",
            "--baseline",
            "oracle",
            "--episodes",
            "1",
            "--no-progress",
            "--out",
            str(_run_folder(t, "r", {"config.json": EVAL_CONFIG})),
        ],
        ("config.json",),
    ),
    # eval compare / merge / legs
    Case(
        "compare-missing-folder",
        lambda i, t: ["eval", "compare", str(t / "a"), str(t / "b")],
        ("metrics.json",),
    ),
    Case(
        "compare-metrics-broken",
        lambda i, t: [
            "eval",
            "compare",
            str(_run_folder(t, "a", {"metrics.json": "{"})),
            str(_run_folder(t, "b", {"metrics.json": "{"})),
        ],
        ("metrics.json",),
    ),
    Case(
        "compare-metrics-list",
        lambda i, t: [
            "eval",
            "compare",
            str(_run_folder(t, "a", {"metrics.json": "[]"})),
            str(_run_folder(t, "b", {"metrics.json": "[]"})),
        ],
        ("metrics.json",),
    ),
    Case(
        "merge-no-config",
        lambda i, t: ["eval", "merge", str(_run_folder(t, "s0", {})), "--out", str(t / "m")],
        ("config.json",),
    ),
    Case(
        "merge-config-broken",
        lambda i, t: [
            "eval",
            "merge",
            str(_run_folder(t, "s0", {"config.json": "{"})),
            "--out",
            str(t / "m"),
        ],
        ("config.json",),
    ),
    Case("merge-no-out", lambda i, t: ["eval", "merge", str(t / "s0")], ("--out",)),
    Case(
        "legs-no-predictions",
        lambda i, t: ["eval", "legs", str(_run_folder(t, "r", {}))],
        ("predictions.jsonl",),
    ),
    Case(
        "legs-predictions-broken",
        lambda i, t: [
            "eval",
            "legs",
            str(_run_folder(t, "r", {"predictions.jsonl": '{"robot": "stretch", "legs": []}\n{"ro\n'})),
        ],
        ("predictions.jsonl",),
    ),
    # demo
    Case("demo-baseline-and-model", _demo("--baseline", "oracle", "--model", "x"), ("--model", "--baseline")),
    Case("demo-episode-out-of-range", _demo("--baseline", "oracle", "--episode", "99"), ("--episode",)),
    Case("demo-split-typo", _demo("--baseline", "oracle", "--split", "smok"), ("smok",)),
    Case("demo-image-scale-zero", _demo("--baseline", "oracle", "--image-scale", "0"), ("--image-scale",)),
    Case(
        "demo-preset-typo",
        lambda i, t: _demo("--model", str(i.checkpoint), "--preset", "defualt", "--device", "cpu")(i, t),
        ("defualt",),
    ),
    Case(
        "demo-model-missing",
        lambda i, t: _demo("--model", str(t / "no-model"), "--device", "cpu")(i, t),
        ("no-model",),
    ),
    # tune
    Case("tune-no-data", lambda i, t: ["tune", "--out", str(t / "o")], ("--data",)),
    Case("tune-batch-size-zero", _tune(lambda i, t: i.dataset, "--batch-size", "0"), ("--batch-size",)),
    Case("tune-grad-accum-zero", _tune(lambda i, t: i.dataset, "--grad-accum", "0"), ("--grad-accum",)),
    Case("tune-max-steps-negative", _tune(lambda i, t: i.dataset, "--max-steps", "-1"), ("--max-steps",)),
    Case("tune-lr-nan", _tune(lambda i, t: i.dataset, "--lr", "nan"), ("--lr",)),
    Case(
        "tune-freeze-vision-contradiction",
        _tune(lambda i, t: i.dataset, "--freeze-vision", "--tune-vision"),
        ("--freeze-vision", "--tune-vision"),
    ),
    Case(
        "tune-preset-typo",
        lambda i, t: ["tune", "--data", str(i.dataset), "--out", str(t / "o"), "--preset", "lora-defualt"],
        ("lora-defualt",),
    ),
    Case("tune-data-missing", _tune(lambda i, t: t / "no-data", "--dry-run"), ("no-data",)),
    Case(
        "tune-manifest-sha256",
        _tune(lambda i, t: _manifest(i, t, lambda e, ds: e.update(sha256="0" * 64)), "--dry-run"),
        ("sha256",),
    ),
    Case(
        "tune-manifest-rows",
        _tune(lambda i, t: _manifest(i, t, lambda e, ds: e.update(rows=e["rows"] + 1)), "--dry-run"),
        ("rows",),
    ),
    Case(
        "tune-manifest-path-outside",
        _tune(
            lambda i, t: _manifest(i, t, lambda e, ds: e.update(path="../../../outside/x.parquet")),
            "--dry-run",
        ),
        ("outside",),
    ),
    Case("tune-shard-truncated", _tune(_truncated_shard, "--dry-run"), (".parquet",)),
    Case(
        "tune-model-nan-weights",
        lambda i, t: _tune(
            lambda i, t: i.dataset, "--model", str(_checkpoint(i, t, _nan_weights)), "--max-steps", "1"
        )(i, t),
        ("ckpt",),
    ),
    Case(
        "tune-model-missing",
        lambda i, t: _tune(lambda i, t: i.dataset, "--model", str(t / "no-model"), "--max-steps", "1")(i, t),
        ("no-model",),
    ),
    # tune merge
    Case(
        "tune-merge-missing-adapter",
        lambda i, t: ["tune", "merge", str(t / "no-adapter"), "--out", str(t / "m")],
        ("no-adapter",),
    ),
    Case(
        "tune-merge-not-an-adapter",
        lambda i, t: [
            "tune",
            "merge",
            str(_run_folder(t, "adapter", {"adapter_config.json": "{bad"})),
            "--out",
            str(t / "m"),
        ],
        ("adapter_config.json",),
    ),
    Case(
        "tune-merge-dtype",
        lambda i, t: ["tune", "merge", str(t / "a"), "--out", str(t / "m"), "--dtype", "int3"],
        ("--dtype",),
    ),
    # generate
    Case("generate-schema-invalid", _generate("--schema", "SCHEMA"), ("--schema", "schema.json", "bogus")),
    Case(
        "generate-schema-list",
        lambda i, t: _generate("--schema", str(_file(t, "schema.json", "[1]")))(i, t),
        ("--schema", "schema.json"),
    ),
    Case(
        "generate-image-not-an-image",
        lambda i, t: _generate("--image", str(_file(t, "x.png", "hello")))(i, t),
        ("--image", "x.png"),
    ),
    Case("generate-temperature-negative", _generate("--temperature", "-1"), ("--temperature",)),
    Case("generate-model-missing", _generate(model=lambda i, t: t / "no-model"), ("no-model",)),
    Case(
        "generate-model-nan-weights",
        _generate(model=lambda i, t: _checkpoint(i, t, _nan_weights)),
        ("ckpt",),
    ),
    Case(
        "generate-model-many-layers",
        _generate(
            model=lambda i, t: _checkpoint(
                i, t, _edit_config(lambda d: d["text_config"].update(num_hidden_layers=100_000))
            )
        ),
        ("config.json",),
    ),
    # parse
    Case("parse-stdin-not-utf8", lambda i, t: PARSE, ("stdin",), stdin=b"\xff[(1, 2)]"),
    Case(
        "parse-format-unknown",
        lambda i, t: ["parse", "--format", "qwen9", "--width", "9", "--height", "9"],
        ("qwen9",),
        stdin=b"[(1, 2)]",
    ),
    Case(
        "parse-width-zero",
        lambda i, t: ["parse", "--format", "qwen3-vl", "--width", "0", "--height", "9"],
        ("--width",),
    ),
    # checkpoints
    Case(
        "checkpoints-show-missing", lambda i, t: ["checkpoints", "show", str(t / "no-model")], ("no-model",)
    ),
    Case(
        "checkpoints-show-config-broken",
        lambda i, t: [
            "checkpoints",
            "show",
            str(_checkpoint(i, t, lambda f: (f / "config.json").write_text("{bad"))),
        ],
        ("config.json",),
    ),
    Case(
        "checkpoints-show-config-nested",
        lambda i, t: [
            "checkpoints",
            "show",
            str(_checkpoint(i, t, lambda f: (f / "config.json").write_text(NESTED))),
        ],
        ("config.json",),
    ),
    Case(
        "make-tiny-like-missing",
        lambda i, t: ["checkpoints", "make-tiny", "--like", str(t / "no-files"), "--out", str(t / "o")],
        ("no-files",),
    ),
    Case(
        "make-tiny-out-is-a-file",
        lambda i, t: ["checkpoints", "make-tiny", "--arch", "qwen3_vl", "--out", str(_file(t, "f", "x"))],
        ("--out",),
    ),
    # bag to-episode
    Case(
        "bag-missing",
        lambda i, t: [
            "bag",
            "to-episode",
            str(t / "no.bag"),
            "--rgb-topic",
            "/rgb",
            "--depth-topic",
            "/d",
            "--out",
            str(t / "e"),
            "--object",
            "cup",
            "--receptacle",
            "table",
        ],
        ("no.bag",),
    ),
    Case(
        "bag-not-a-bag",
        lambda i, t: [
            "bag",
            "to-episode",
            str(_file(t, "x.bag", "hello")),
            "--rgb-topic",
            "/rgb",
            "--depth-topic",
            "/d",
            "--out",
            str(t / "e"),
            "--object",
            "cup",
            "--receptacle",
            "table",
        ],
        ("x.bag",),
    ),
    Case(
        "bag-views-zero",
        lambda i, t: [
            "bag",
            "to-episode",
            str(t / "x.bag"),
            "--rgb-topic",
            "/rgb",
            "--depth-topic",
            "/d",
            "--out",
            str(t / "e"),
            "--object",
            "cup",
            "--receptacle",
            "table",
            "--views",
            "0",
        ],
        ("--views",),
    ),
    # serve's flags (each refused before a socket opens or a model loads)
    Case(
        "serve-port-out-of-range",
        lambda i, t: ["serve", *REPLAY, "--answers", str(i.answers), "--port", "70000"],
        ("--port",),
    ),
    Case(
        "serve-max-batch-size-zero",
        lambda i, t: ["serve", *REPLAY, "--answers", str(i.answers), "--max-batch-size", "0"],
        ("--max-batch-size",),
    ),
    Case("serve-backend-unknown", lambda i, t: ["serve", "--backend", "bogus", "--model", "x"], ("bogus",)),
    Case(
        "serve-answers-missing",
        lambda i, t: ["serve", *REPLAY, "--answers", str(t / "none.jsonl"), "--port", "0"],
        ("none.jsonl",),
    ),
    Case(
        "serve-token-env-unset",
        lambda i, t: [
            "serve",
            *REPLAY,
            "--answers",
            str(i.answers),
            "--port",
            "0",
            "--token-env",
            "UNILM_NAV_CORPUS_UNSET_TOKEN",
        ],
        ("UNILM_NAV_CORPUS_UNSET_TOKEN",),
    ),
]


# Cases not clean yet, each with the file that owns the fix: an xfail(strict), so a fix shows. None now.
KNOWN: dict[str, str] = {}
# Cases that load a model before refusing it (10-25 s each)
SLOW = {
    "run-model-nan-weights",
    "run-model-half-weights",
    "tune-model-nan-weights",
    "generate-model-nan-weights",
    "run-model-unknown-grammar",
}
CASES = [dataclasses.replace(case, known=KNOWN.get(case.id, "")) for case in CASES]


def _fill_placeholders(argv: list[str], inputs: Inputs, tmp: Path) -> list[str]:
    """``CKPT``: the good checkpoint; ``SCHEMA``: a JSON object that is no schema."""
    out = []
    for arg in argv:
        if arg == "CKPT":
            arg = str(inputs.checkpoint)
        elif arg == "SCHEMA":
            arg = str(_file(tmp, "schema.json", '{"type": "bogus"}'))
        out.append(arg)
    return out


_OTHER_CODE = (
    "import runpy, sys; sys.meta_path[:] = [f for f in sys.meta_path if 'editable' not in "
    "(getattr(f, '__module__', '') or '')]; runpy.run_module('unilm_nav.engine.cli', run_name='__main__')"
)


def run_case(
    case: Case, inputs: Inputs, tmp: Path, code: Path | None = None
) -> subprocess.CompletedProcess | None:
    """The case run as a user runs it; ``None`` if it ran past ``TIMEOUT_S`` (a hang). ``code``: a
    folder holding another ``unilm_nav`` package to run instead (the report's "before" figures)."""
    argv = _fill_placeholders(case.argv(inputs, tmp), inputs, tmp)
    env = dict(os.environ, HF_HUB_OFFLINE="1", TRANSFORMERS_OFFLINE="1", **case.env)
    command = [sys.executable, "-m", "unilm_nav.engine.cli"]
    if code is not None:  # the editable install's finder would still map unilm_nav.engine here: drop it
        env["PYTHONPATH"] = str(code)
        command = [sys.executable, "-c", _OTHER_CODE]
    env.pop("UNILM_NAV_DEBUG", None)
    env.pop("UNILM_NAV_CORPUS_UNSET_TOKEN", None)
    try:
        return subprocess.run(
            [*command, *argv],
            input=case.stdin,
            capture_output=True,
            env=env,
            cwd=tmp,
            timeout=TIMEOUT_S,
        )
    except subprocess.TimeoutExpired:
        return None


_ARGPARSE_ERROR = re.compile(r"^unilm-nav[\w -]*: error: ")
# a command's progress log (engine.run_command.progress_printer) on stderr ("run [  0.1 s] loading ..."): not part of an error
_RUN_LOG = re.compile(r"^[\w-]+ \[\s*[\d.]+ s\] ")
# a progress bar's frames (tqdm: "Loading weights:  55%|####  | 30/55 [00:00<00:00, 9.1it/s]", datasets'
# "Generating train split: 12 examples [00:00, 98.4 examples/s]"): feedback, not the error
_PROGRESS_BAR = re.compile(r"^[\w ]+:\s.*\[\d\d:\d\d.*/s\]$")


def error_lines(stderr: str) -> list[str]:
    """stderr's lines, argparse's usage block (the lines above its ``error:`` line), ``run``'s
    progress log and progress-bar frames left out."""
    lines = [
        line
        for line in stderr.strip().splitlines()
        if line.strip() and not (_RUN_LOG.match(line) or _PROGRESS_BAR.match(line))
    ]
    for index, line in enumerate(lines):
        if _ARGPARSE_ERROR.match(line):
            return lines[index:]
    return lines


def classify(case: Case, result: subprocess.CompletedProcess | None) -> tuple[str, str]:
    """(verdict, detail): ``clean`` (exit 2, one line naming ``case.names``, no traceback),
    ``traceback``, ``accepted`` (exit 0), ``hang``, or ``unclear`` (anything else)."""
    if result is None:
        return "hang", f"ran past {TIMEOUT_S} s"
    err = result.stderr.decode("utf-8", "replace")
    if "Traceback" in err:
        return "traceback", err.strip().splitlines()[-1][:300]
    if result.returncode == 0:
        return "accepted", "exit 0"
    lines = error_lines(err)
    missing = [name for name in case.names if not lines or name not in lines[-1]]
    if result.returncode != 2 or len(lines) != 1 or missing:
        return (
            "unclear",
            f"exit {result.returncode}, {len(lines)} lines, missing {missing}: {err.strip()[-300:]}",
        )
    return "clean", lines[0][:300]


# --- the tests -----------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def inputs(tmp_path_factory, tiny_qwen3_vl, scene_records) -> Inputs:
    return make_inputs(tmp_path_factory.mktemp("corpus"), Path(tiny_qwen3_vl), Path(scene_records))


@pytest.mark.parametrize(
    "case",
    [
        pytest.param(
            c,
            id=c.id,
            marks=([pytest.mark.xfail(strict=True, reason=c.known)] if c.known else [])
            + ([pytest.mark.slow] if c.id in SLOW else []),
        )
        for c in CASES
    ],
)
def test_bad_input_is_refused_in_one_line(case, inputs, tmp_path):
    result = run_case(case, inputs, tmp_path)
    verdict, detail = classify(case, result)
    assert verdict == "clean", (verdict, detail)


def test_the_corpus_covers_every_command():
    commands = {tuple(c.id.split("-")[:1]) for c in CASES}
    assert {
        ("run",),
        ("gen",),
        ("episode",),
        ("eval",),
        ("compare",),
        ("merge",),
        ("legs",),
        ("demo",),
    } <= commands
    assert {
        ("tune",),
        ("generate",),
        ("parse",),
        ("checkpoints",),
        ("make",),
        ("bag",),
        ("serve",),
    } <= commands
    assert len({c.id for c in CASES}) == len(CASES) and set(KNOWN) <= {c.id for c in CASES}


def test_classify_tells_a_traceback_and_a_silent_accept_from_a_clean_refusal():
    """The verdicts the report counts, on real outputs of the console script."""
    case = Case("parse-width-zero", lambda i, t: [], ("--width",))

    def cli(*args: str, stdin: bytes = b"") -> subprocess.CompletedProcess:
        return subprocess.run(
            [sys.executable, "-m", "unilm_nav.engine.cli", *args], input=stdin, capture_output=True
        )

    assert classify(case, cli("parse", "--format", "qwen3-vl", "--width", "0", "--height", "9"))[0] == "clean"
    ok = cli("parse", "--format", "qwen3-vl", "--width", "9", "--height", "9", stdin=b"[(1, 2)]")
    assert classify(case, ok)[0] == "accepted"
    crash = subprocess.run([sys.executable, "-c", "raise ValueError('--width')"], capture_output=True)
    assert classify(case, crash)[0] == "traceback"
    assert classify(case, None)[0] == "hang"


def test_a_closed_stdout_pipe_exits_quietly(tmp_path):
    """``unilm-nav ... | head``: the reader gone before the answer is written is exit 141, no traceback."""
    process = subprocess.Popen(
        [sys.executable, "-m", "unilm_nav.engine.cli", *PARSE],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    process.stdout.close()
    _, err = process.communicate(b"[(500, 500)]", timeout=TIMEOUT_S)
    assert process.returncode == 141 and err == b"", (process.returncode, err)


# --- the report ----------------------------------------------------------------------------------------


def report(
    root: Path, *, only: str | None = None, verbose: bool = False, code: Path | None = None
) -> dict[str, int]:
    """Run the corpus outside pytest (real inputs built under ``root``) and print its counts."""
    import time

    from unilm_nav.checkpoints.tiny import TinyConfig, make_tiny_checkpoint
    from unilm_nav.data_gen.config import DatasetConfig, GenConfig
    from unilm_nav.data_gen.episodes import RenderConfig
    from unilm_nav.data_gen.gen import run as gen

    root.mkdir(parents=True, exist_ok=True)
    checkpoint = make_tiny_checkpoint(root / "tiny", TinyConfig(arch="qwen3_vl"))
    dataset = root / "dataset"
    gen(
        GenConfig(
            DatasetConfig(scenes=3, seed=7, shard_size=2, render=RenderConfig(image_scale=0.2)),
            str(dataset),
            progress=False,
        )
    )
    inputs = make_inputs(root, checkpoint, dataset)
    counts: dict[str, int] = {}
    start = time.perf_counter()
    for case in CASES:
        if only and only not in case.id:
            continue
        tmp = root / "cases" / case.id
        tmp.mkdir(parents=True)
        verdict, detail = classify(case, run_case(case, inputs, tmp, code))
        counts[verdict] = counts.get(verdict, 0) + 1
        if verbose or verdict != "clean":
            print(f"{verdict:9s} {case.id}: {detail}" + (f" [known: {case.known}]" if case.known else ""))
    total = sum(counts.values())
    order = ("clean", "traceback", "accepted", "hang", "unclear")
    print(
        f"{total} cases in {time.perf_counter() - start:.0f} s: "
        + ", ".join(f"{counts.get(k, 0)} {k}" for k in order)
    )
    return counts
