"""The per-episode JSONL file: append-only, flushed per line, and read back tolerating a torn last line.

A benchmark run that is killed leaves at most one partial line (the one being written); reading
drops it and rewrites the file without it, so a restarted run skips exactly the finished episodes.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable
from pathlib import Path

from .outcome import EpisodeOutcome


def read_outcomes(path: str | Path, repair: bool = True) -> list[EpisodeOutcome]:
    """All complete outcomes in ``path`` (none if it does not exist); drops a torn final line."""
    path = Path(path)
    if not path.exists():
        return []
    text = path.read_text()
    lines = text.splitlines(keepends=True)
    outcomes, good = [], []
    for number, line in enumerate(lines, start=1):
        try:
            record = json.loads(line)
            if not line.endswith("\n"):
                raise json.JSONDecodeError("no newline: the write was cut off", line, len(line))
        except json.JSONDecodeError:
            if number == len(lines):
                break  # a torn last line from a killed run
            raise ValueError(
                f"{path}:{number}: not a JSON line; this file is corrupt beyond a torn last line"
            ) from None
        outcomes.append(EpisodeOutcome.from_dict(record))
        good.append(line)
    if repair and len(good) != len(lines):
        tmp = path.with_suffix(path.suffix + ".tmp")
        tmp.write_text("".join(good))
        tmp.replace(path)
    return outcomes


def append_outcomes(path: str | Path, outcomes: Iterable[EpisodeOutcome]) -> None:
    """Append one JSON line per outcome and make it durable before returning."""
    with open(path, "a") as handle:
        handle.writelines(json.dumps(outcome.to_dict(), sort_keys=True) + "\n" for outcome in outcomes)
        handle.flush()
        os.fsync(handle.fileno())


def write_json_atomic(path: str | Path, value) -> Path:
    path = Path(path)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(value, indent=2, sort_keys=True) + "\n")
    tmp.replace(path)
    return path
