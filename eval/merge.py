"""``unilm-nav eval merge SHARD_DIR... --out DIR``: the shards of one run joined into the folder that
run would have written in one process.

Why a merge, not a shared folder: shards run on machines that share nothing (a SLURM array, several
hosts), each writing a normal, resumable run folder (``runner.run`` with ``shard=(i, n)``). The merge
reads them and checks, before writing anything, that they are one run cut ``n`` ways:

- the same resolved config (split, split version, method, episode settings: ``config.json``) and
  ``--episodes``, apart from ``shard`` itself; how each reached a server may differ;
- every shard ``0 .. n-1`` exactly once;
- each shard finished (a prediction for every episode it owns) and holding no episode it does not
  own, so every episode of the split appears exactly once.

Anything else is a :class:`MergeError` naming the folder and what differs (one line, exit 2). The
merged ``predictions.jsonl`` lists the outcomes in split order; ``metrics.json``, ``report.md`` and the
plots come from ``report.write_run_report``, as for a single run, over the same outcomes; the failure
cards are copied so the gallery finds them. ``config.json`` holds the resolved config without
``shard`` (what one run writes) and, under ``run``, the shard folders. No ``timing.json``: each shard
keeps its own.
"""

from __future__ import annotations

import json
import shutil
from dataclasses import dataclass
from pathlib import Path

from unilm_nav.errors import UserError

from .outcome import EpisodeOutcome


class MergeError(UserError, ValueError):
    """Folders given to ``eval merge`` are not the complete shards of one run."""


@dataclass(frozen=True)
class ShardRun:
    """One shard folder as the merge reads it: its resolved config (``shard`` taken out), its place
    ``(i, n)``, its ``--episodes`` and its outcomes by key (the first of a key, as the runner reads)."""

    folder: Path
    resolved: dict
    shard: tuple[int, int]
    episodes: int | None
    outcomes: dict[str, EpisodeOutcome]


def read_shard(folder: str | Path) -> ShardRun:
    """``folder``'s config and predictions; ``MergeError`` if it is not an eval run folder."""
    from .predictions import read_outcomes

    folder = Path(folder)
    config_path, predictions = folder / "config.json", folder / "predictions.jsonl"
    if not config_path.is_file():
        raise MergeError(f"{config_path} does not exist: {folder} is not a run folder of unilm-nav eval")
    try:
        config = json.loads(config_path.read_text())
    except json.JSONDecodeError as error:
        raise MergeError(f"{config_path} is not valid JSON: {error}") from None
    resolved = config.get("resolved") if isinstance(config, dict) else None
    if not isinstance(resolved, dict):
        raise MergeError(
            f"{config_path} has no 'resolved' config: {folder} is not a run folder of unilm-nav eval"
        )
    resolved = dict(resolved)
    shard = tuple(resolved.pop("shard", (0, 1)))
    if not predictions.is_file():
        raise MergeError(f"{predictions} does not exist: shard {folder} has not scored any episode yet")
    try:
        outcomes: dict[str, EpisodeOutcome] = {}
        for outcome in read_outcomes(predictions, repair=False):  # never rewrite a shard's folder
            outcomes.setdefault(outcome.key, outcome)
    except (ValueError, TypeError, KeyError) as error:
        raise MergeError(f"{predictions}: {error}") from None
    return ShardRun(
        folder, resolved, (int(shard[0]), int(shard[1])), (config.get("run") or {}).get("episodes"), outcomes
    )


def first_difference(a, b, prefix: str = "") -> tuple[str, object, object] | None:
    """The first key path where ``a`` and ``b`` differ, with both values; ``None`` if equal."""
    if isinstance(a, dict) and isinstance(b, dict):
        for key in sorted(set(a) | set(b)):
            found = first_difference(a.get(key), b.get(key), f"{prefix}{key}.")
            if found:
                return found
        return None
    return None if a == b else (prefix.rstrip("."), a, b)


def check_shards(shards: list[ShardRun]) -> list[str]:
    """Raise ``MergeError`` unless ``shards`` are every shard of one finished run; returns the episode
    keys of that run in split order."""
    from .splits import SPLIT_VERSION, get_split, stratified_subset

    if not shards:
        raise MergeError("no run folders given")
    first = shards[0]
    for other in shards[1:]:
        found = first_difference(first.resolved, other.resolved)
        if found:
            where, mine, theirs = found
            raise MergeError(
                f"{other.folder} is not a shard of the same run as {first.folder}: {where} is {theirs!r} "
                f"there and {mine!r} here; merge the shards of one command that differ only in --shard"
            )
        if other.shard[1] != first.shard[1]:
            raise MergeError(
                f"{other.folder} is shard {other.shard[0]}/{other.shard[1]} but {first.folder} is "
                f"{first.shard[0]}/{first.shard[1]}: the run was cut into {first.shard[1]} shards there"
            )
        if other.episodes != first.episodes:
            raise MergeError(
                f"{other.folder} ran --episodes {other.episodes} but {first.folder} ran --episodes "
                f"{first.episodes}; shards of one run take the same --episodes"
            )
    n = first.shard[1]
    seen: dict[int, ShardRun] = {}
    for shard in shards:
        if shard.shard[0] in seen:
            raise MergeError(
                f"shard {shard.shard[0]}/{n} is given twice: {seen[shard.shard[0]].folder} and {shard.folder}"
            )
        seen[shard.shard[0]] = shard
    missing = [f"{i}/{n}" for i in range(n) if i not in seen]
    if missing:
        raise MergeError(
            f"shard {', '.join(missing)} {'is' if len(missing) == 1 else 'are'} missing (given: "
            f"{', '.join(f'{i}/{n}' for i in sorted(seen))}); every shard of the run must be merged"
        )
    split, version = first.resolved.get("split"), first.resolved.get("split_version")
    if version != SPLIT_VERSION:
        raise MergeError(
            f"{first.folder} was scored on split {split!r} version {version}, this code's is version "
            f"{SPLIT_VERSION}: rerun the shards with this version"
        )
    try:
        specs = get_split(split)
    except KeyError as error:
        raise MergeError(f"{first.folder}/config.json: {error.args[0]}") from None
    keys = [spec.key for spec in stratified_subset(specs, first.episodes)]
    for i, shard in sorted(seen.items()):
        own = [key for k, key in enumerate(keys) if k % n == i]
        unscored = [key for key in own if key not in shard.outcomes]
        if unscored:
            raise MergeError(
                f"{shard.folder} (shard {i}/{n}) is not finished: {len(unscored)} of its {len(own)} episodes "
                f"have no prediction (first: {unscored[0]}); rerun its command to resume it"
            )
        foreign = sorted(set(shard.outcomes) - set(own))
        if foreign:
            raise MergeError(
                f"{shard.folder} (shard {i}/{n}) holds {len(foreign)} episodes outside its shard "
                f"(first: {foreign[0]}); it is not a shard of this run"
            )
    return keys


def merge_runs(run_dirs: list[str | Path], out: str | Path) -> dict:
    """Check the shards in ``run_dirs`` (``check_shards``) and write the merged run into ``out``;
    returns its ``metrics.json``."""
    from .predictions import append_outcomes, write_json_atomic
    from .report import write_run_report
    from .runner import check_config

    shards = [read_shard(folder) for folder in run_dirs]
    keys = check_shards(shards)
    out = Path(out)
    for shard in shards:
        if out.resolve() == shard.folder.resolve():
            raise MergeError(f"--out {out} is one of the shards; merge into another folder")
    resolved = shards[0].resolved
    by_key = {key: outcome for shard in shards for key, outcome in shard.outcomes.items()}
    outcomes = [by_key[key] for key in keys]
    out.mkdir(parents=True, exist_ok=True)
    check_config(out / "config.json", resolved)  # RunFolderError: out holds another run
    write_json_atomic(
        out / "config.json",
        {
            "resolved": resolved,
            "run": {
                "episodes": shards[0].episodes,
                "shards": shards[0].shard[1],
                "merged_from": [str(shard.folder) for shard in sorted(shards, key=lambda s: s.shard)],
            },
        },
    )
    tmp = out / "predictions.jsonl.tmp"
    tmp.unlink(missing_ok=True)
    append_outcomes(tmp, outcomes)
    tmp.replace(out / "predictions.jsonl")
    for shard in shards:
        if (shard.folder / "cards").is_dir():
            shutil.copytree(shard.folder / "cards", out / "cards", dirs_exist_ok=True)
    return write_run_report(out, resolved.get("method_name", ""), outcomes, resolved)


__all__ = ["MergeError", "ShardRun", "check_shards", "first_difference", "merge_runs", "read_shard"]
