"""Parse time against input size on adversarial answers: ``python -m unilm_nav.engine.formats.parse_bench``.

Each input kind (a megabyte of ``"``, of ``[``, Qwen2-VL box tokens without an end, "view" followed
by spaces, ...) is built at every size and parsed once by every registered format; the table shows the
slowest format's time, in CPU seconds of the process (steadier than wall time on a shared machine). A parser
that is linear takes ten times longer for ten times the input; a
quadratic one a hundred times. Each kind runs in its own process under ``--timeout`` seconds, so a
catastrophic case shows as ``> T s`` instead of hanging the benchmark.

- ``--engine-dir DIR`` times the formats of another checkout's ``engine/`` folder, e.g. the code before
  a change: ``git archive HEAD~1 engine | tar -x -C /tmp/old`` then ``--engine-dir /tmp/old/engine``.
- ``--uncapped`` lifts ``MAX_TEXT_CHARS`` / ``MAX_ANSWER_CHARS`` (``base.py``), so the scanners
  themselves are timed on the long inputs instead of the length check that refuses them.

Figures belong in ``docs/robustness.md`` with the command that produced them, not here.
"""

from __future__ import annotations

import argparse
import importlib
import json
import subprocess
import sys
import time
import types
from collections.abc import Callable
from pathlib import Path


def _fill(unit: str, size: int, head: str = "", tail: str = "") -> str:
    body = size - len(head) - len(tail)
    return head + (unit * (body // len(unit) + 1))[:body] + tail


# name -> text of (about) ``size`` characters; each one aims at a path that once was super-linear.
KINDS: dict[str, Callable[[int], str]] = {
    "quotes": lambda n: '"' * n,
    "open-brackets": lambda n: "[" * n,
    "open-braces": lambda n: "{" * n,
    "digits": lambda n: "1" * n,
    "backticks": lambda n: "`" * n,
    "nested-brackets": lambda n: "[" * (n // 2) + "]" * (n - n // 2),
    "box-tokens": lambda n: _fill("<|box_start|>", n),
    "ref-tokens": lambda n: _fill("<|object_ref_start|>", n),
    "view-spaces": lambda n: _fill(" ", n, head="view", tail="x"),
    "id-string-spaces": lambda n: _fill(" ", n, head='{"ID": "', tail='x"}'),
    "points-attr-spaces": lambda n: _fill(" ", n, head="<points x=", tail=">"),
    "labelled-boxes": lambda n: _fill('"label": "a", "bbox": [1, 2, 3, 4], ', n, head="{", tail="}"),
    "point-list": lambda n: _fill("(10, 20), ", n, head="[", tail="]"),
}
SIZES = (10_000, 100_000, 1_000_000)


def _load_formats(engine_dir: str | None):
    """The ``formats`` package: this checkout's, or the one under ``engine_dir`` (another ``engine/``)."""
    if engine_dir is None:
        return importlib.import_module("unilm_nav.engine.formats")
    package = types.ModuleType("_bench_engine")  # a bare parent, so its __init__ (and imports) never run
    package.__path__ = [str(Path(engine_dir).resolve())]
    sys.modules["_bench_engine"] = package
    return importlib.import_module("_bench_engine.formats")


def _time_kind(kind: str, sizes: list[int], engine_dir: str | None, uncapped: bool) -> None:
    """Child process: print one JSON line per size, ``{"size", "seconds", "format", "outcomes"}``."""
    formats = _load_formats(engine_dir)
    if uncapped:
        base = importlib.import_module(formats.__name__ + ".base")
        for limit in ("MAX_TEXT_CHARS", "MAX_ANSWER_CHARS"):
            if hasattr(base, limit):
                setattr(base, limit, sys.maxsize)
    geometry = formats.ImageGeometry(640, 480, 644, 476)
    for size in sizes:
        text = KINDS[kind](size)
        slowest, slowest_name, outcomes = 0.0, "", {}
        for name in formats.format_names():
            answer_format = formats.get_format(name)
            start = time.process_time()
            try:
                answer_format.parse(text, geometry, num_views=4)
                outcomes[name] = "ok"
            except formats.FormatParseError as error:
                outcomes[name] = f"error ({len(str(error))} chars)"
            elapsed = time.process_time() - start
            if elapsed >= slowest:
                slowest, slowest_name = elapsed, name
        print(
            json.dumps({"size": size, "seconds": slowest, "format": slowest_name, "outcomes": outcomes}),
            flush=True,
        )


def _run_kind(kind: str, sizes: list[int], args: argparse.Namespace) -> dict[int, dict | None]:
    """Time ``kind`` in a child process; a size not reached within ``args.timeout`` maps to ``None``."""
    command = [
        sys.executable,
        "-m",
        __spec__.name if __spec__ else "unilm_nav.engine.formats.parse_bench",
        "--child",
        kind,
        "--sizes",
        ",".join(map(str, sizes)),
    ]
    if args.engine_dir:
        command += ["--engine-dir", args.engine_dir]
    if args.uncapped:
        command.append("--uncapped")
    try:
        output = subprocess.run(
            command, capture_output=True, text=True, timeout=args.timeout, check=True
        ).stdout
    except subprocess.TimeoutExpired as error:
        output = error.stdout.decode() if isinstance(error.stdout, bytes) else (error.stdout or "")
    rows = {row["size"]: row for row in map(json.loads, output.splitlines())}
    return {size: rows.get(size) for size in sizes}


def _cell(row: dict | None, timeout: float) -> str:
    if row is None:
        return f"> {timeout:g} s"
    seconds = row["seconds"]
    return f"{seconds * 1000:.1f} ms" if seconds < 1 else f"{seconds:.2f} s"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m unilm_nav.engine.formats.parse_bench", description=__doc__.split("\n")[0]
    )
    parser.add_argument(
        "--sizes", default=",".join(map(str, SIZES)), help="input sizes in characters, comma-separated"
    )
    parser.add_argument(
        "--kinds", default=",".join(KINDS), help="input kinds, comma-separated: " + ", ".join(KINDS)
    )
    parser.add_argument(
        "--engine-dir", help="time the formats of this engine/ folder (another checkout) instead"
    )
    parser.add_argument("--uncapped", action="store_true", help="lift MAX_TEXT_CHARS / MAX_ANSWER_CHARS")
    parser.add_argument(
        "--timeout", type=float, default=30.0, help="seconds per input kind, all sizes together"
    )
    parser.add_argument("--child", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    sizes = [int(size) for size in args.sizes.split(",")]
    if args.child:
        _time_kind(args.child, sizes, args.engine_dir, args.uncapped)
        return 0
    kinds = args.kinds.split(",")
    unknown = [kind for kind in kinds if kind not in KINDS]
    if unknown:
        parser.error(f"unknown --kinds {', '.join(unknown)}; valid: {', '.join(KINDS)}")
    source = args.engine_dir or "this checkout"
    print(
        f"slowest of all formats per parse; formats from {source}{', caps lifted' if args.uncapped else ''}\n"
    )
    print("| input | " + " | ".join(f"{size:,} chars" for size in sizes) + " | slowest format |")
    print("|---" * (len(sizes) + 2) + "|")
    for kind in kinds:
        rows = _run_kind(kind, sizes, args)
        reached = [row for row in rows.values() if row is not None]
        slowest = reached[-1]["format"] if reached else "?"
        print(
            f"| {kind} | "
            + " | ".join(_cell(rows[size], args.timeout) for size in sizes)
            + f" | {slowest} |",
            flush=True,
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
