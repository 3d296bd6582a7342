"""The benchmark runner: regenerate episodes, ask the method in batches, execute, write predictions,
then metrics and the report.

Outputs in ``out``: ``config.json`` (the resolved config; a rerun into the same folder must resolve
the same method, split and episode settings; ``recommended`` says which of the method's preset,
backend and stage models came from the checkpoint's recommendation, ``engine.recommended``),
``predictions.jsonl`` (one ``EpisodeOutcome`` per line, appended as batches finish: a killed run
restarted skips the finished episodes), ``metrics.json``, ``report.md`` and the PNGs
(``report.write_run_report``), ``cards/`` (one per failed episode, for the gallery) and
``timing.json`` (episodes per second of this invocation). The folder is written only once the
configuration has loaded and validated (``run``).

Batches and workers. The split is cut into fixed batches of ``batch`` specs in split order (the same
cut whatever the worker count, finished episodes dropped from their batch on resume); each batch is
one ``Method.goals`` call over all its legs, so the pipeline sends one batched request per stage.
``workers > 1`` runs batches in spawned processes, each with its own method (backend) and renderer;
every episode's randomness comes from its spec alone, so outcomes do not depend on the worker count.
With ``--backend openai`` each worker is one client of the same server (its own connection pool,
``max_in_flight`` requests open), and the server batches what they send. A worker that cannot build
its method (no model, no server) fails the run with its error instead of being restarted forever.

Shards. ``shard=(i, n)`` runs episode ``k`` of the split (of its ``episodes`` subset) when
``k % n == i``, as ``unilm-nav gen --shard i/n`` writes shard numbers ``i`` modulo ``n``: every cell
of the split spreads over the shards. Each shard is a normal run folder whose resolved config holds
``shard``; ``eval merge`` (``merge.py``) joins complete shards into the folder one run would write.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path

from unilm_nav.errors import UserError

from .episodes import EpisodeSettings
from .methods import MethodConfig
from .outcome import EpisodeOutcome

_WORKER: dict = {}


class WorkerStartError(UserError, RuntimeError):
    """An eval worker could not build its method (a missing checkpoint, an unreachable server)."""


class RunFolderError(UserError, ValueError):
    """``--out`` holds a run of another method or settings than this one."""


@dataclass(frozen=True)
class EvalConfig:
    method: MethodConfig
    out: str
    split: str = "smoke"
    episodes: int | None = None  # N specs of the split, stratified over its cells (splits.stratified_subset)
    workers: int = 1
    batch: int = 4
    settings: EpisodeSettings = field(default_factory=EpisodeSettings)
    progress: bool = True
    cards: bool = True
    shard: tuple[int, int] = (0, 1)  # (i, n): episode k of the split runs here when k % n == i
    # MethodSettings.record(): which method settings the checkpoint recommended (not compared on resume)
    recommended: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        from .splits import get_split

        get_split(self.split)
        if self.workers < 1 or self.batch < 1 or (self.episodes is not None and self.episodes < 1):
            raise ValueError(
                f"--workers, --batch and --episodes must be >= 1; got {self.workers}, {self.batch}, "
                f"{self.episodes}"
            )
        i, n = self.shard
        if not (n >= 1 and 0 <= i < n):
            raise ValueError(f"--shard i/n needs 0 <= i < n, got {i}/{n}")

    def resolved(self) -> dict:
        """What decides the outcomes (compared on resume); workers, batch, progress and how a server is
        reached (``method.client``) do not. A shard adds ``shard: [i, n]``; an unsharded run has none, so
        its config reads as before shards existed and as a merge of shards writes it."""
        from .splits import SPLIT_VERSION

        resolved = {
            "method": self.method.resolved(),
            "method_name": self.method.name,
            "split": self.split,
            "split_version": SPLIT_VERSION,
            "settings": self.settings.to_dict(),
        }
        if self.shard != (0, 1):
            resolved["shard"] = list(self.shard)
        return resolved


def specs_of(cfg: EvalConfig):
    """The specs this run scores: the split (a stratified ``episodes`` of it), then this shard's of them."""
    from .splits import get_split, stratified_subset

    specs = stratified_subset(get_split(cfg.split), cfg.episodes)
    i, n = cfg.shard
    return [spec for k, spec in enumerate(specs) if k % n == i] if n > 1 else specs


def _unavailable(spec, method: str, error) -> EpisodeOutcome:
    return EpisodeOutcome(
        key=spec.key,
        method=method,
        robot=spec.robot,
        kind=spec.kind,
        relational=spec.relational,
        failure_reason=str(error),
        details={"unavailable": True, "rejected_scenes": error.rejected},
    )


def evaluate_batch(cfg: EvalConfig, method, specs) -> list[EpisodeOutcome]:
    """Outcomes of ``specs`` (in order): regenerate, one ``goals`` call for all legs, execute, score."""
    from .episodes import EpisodeUnavailable, regenerate
    from .gallery import card_name, write_card
    from .scoring import score_episode

    tic = time.perf_counter()
    episodes, outcomes = [], {}
    for spec in specs:
        try:
            episodes.append(regenerate(spec, cfg.settings))
        except EpisodeUnavailable as error:
            outcomes[spec.key] = _unavailable(spec, cfg.method.name, error)
    legs = [leg for episode in episodes for leg in episode.legs]
    regenerated = time.perf_counter()
    goals = method.goals(legs) if legs else []
    answered = time.perf_counter()
    start = 0
    for episode in episodes:
        n = len(episode.legs)
        outcome = score_episode(episode, goals[start : start + n], cfg.method.name)
        if cfg.cards and not outcome.success:
            failed = next((i for i, leg in enumerate(outcome.legs) if leg["success"] is not True), n - 1)
            write_card(
                Path(cfg.out) / "cards" / card_name(episode.spec.key),
                episode.legs[failed],
                goals[start + failed],
            )
        outcomes[episode.spec.key] = outcome
        start += n
    share = 1.0 / max(1, len(specs))
    for outcome in outcomes.values():
        outcome.details["seconds"] = {
            "regenerate": (regenerated - tic) * share,
            "method": (answered - regenerated) * share,
            "execute": (time.perf_counter() - answered) * share,
        }
    return [outcomes[spec.key] for spec in specs]


def _init_worker(cfg: EvalConfig) -> None:
    from unilm_nav.data_gen.scene_job import worker_init

    from .methods import create_method

    worker_init(cfg.workers)
    _WORKER["cfg"] = cfg
    try:
        _WORKER["method"] = create_method(cfg.method, cfg.settings)
    except Exception as error:  # noqa: BLE001 - a Pool initializer that raises is restarted forever: keep it for the first batch
        import traceback

        _WORKER["error"] = (
            WorkerStartError(f"an eval worker could not build {cfg.method.name!r}: {error}")
            if isinstance(error, UserError)
            else RuntimeError(
                f"an eval worker could not build {cfg.method.name!r}:\n{traceback.format_exc()}"
            )
        )


def _worker_batch(specs) -> list[dict]:
    if "error" in _WORKER:
        raise _WORKER["error"]  # a plain one-message exception: it pickles back to the parent as it is
    return [o.to_dict() for o in evaluate_batch(_WORKER["cfg"], _WORKER["method"], specs)]


def check_config(path: Path, resolved: dict, hint: str = "") -> None:
    """Refuse (``RunFolderError``) a folder whose ``config.json`` resolved another run than ``resolved``;
    ``hint`` ends the message."""
    if not path.exists():
        return
    try:
        saved = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError, RecursionError) as error:
        raise RunFolderError(
            f"{path} is not a run's config.json ({type(error).__name__}: {error}); "
            "use another --out, or remove the file if the folder holds no run"
        ) from None
    saved = saved.get("resolved") if isinstance(saved, dict) else None
    if saved != json.loads(json.dumps(resolved)):
        raise RunFolderError(
            f"{path}: this folder holds a run of {saved and saved.get('method_name')!r} with other settings "
            f"than this one ({resolved['method_name']!r}); use another --out, or the same settings to resume"
            + hint
        )


def _recommended_hint(cfg: EvalConfig) -> str:
    taken = cfg.recommended.get("recommended_fields") or []
    if not taken:
        return ""
    return (
        f" (this run's {', '.join(taken)} came from {cfg.recommended['recommended_by']}: "
        "give --preset / --backend, or --no-recommended, to run the plain method)"
    )


def check_startable(cfg: EvalConfig) -> None:
    """What can fail before any episode runs, checked before the run folder is written: the resume
    check is the caller's; here every checkpoint and the adapter the method loads (found and complete,
    ``engine.recommended.check_checkpoints``; preset, backend and stage models were checked by
    ``MethodConfig``)."""
    from unilm_nav.engine.recommended import check_checkpoints

    m = cfg.method
    if m.baseline is None:
        check_checkpoints(m.backend, m.model, m.stage_models, m.thinking_model, m.adapter)


def _undo_start(out: Path, created: bool) -> None:
    """Remove what a start that scored no episode wrote into ``out``, a folder that held nothing before
    it (the folder itself too when this start ``created`` it), so the corrected command finds it free."""
    import shutil

    for entry in out.iterdir():
        shutil.rmtree(entry) if entry.is_dir() else entry.unlink()
    if created:
        out.rmdir()


def _batches(cfg: EvalConfig, done: set[str]) -> list:
    specs = specs_of(cfg)
    cut = [specs[i : i + cfg.batch] for i in range(0, len(specs), cfg.batch)]
    return [todo for todo in ([s for s in chunk if s.key not in done] for chunk in cut) if todo]


def run(cfg: EvalConfig) -> dict:
    """Run (or resume) the benchmark of ``cfg`` and write every output; returns ``metrics.json``.

    The folder is written only after everything checkable without running passed (the resume check,
    ``check_startable``); a start that then fails before scoring an episode (the checkpoint does not
    load, a worker cannot start) removes what it wrote into a folder that was empty, so the corrected
    command starts afresh there; a folder holding outcomes stays as it was, ready to resume."""
    from .predictions import read_outcomes, write_json_atomic

    out = Path(cfg.out)
    check_config(out / "config.json", cfg.resolved(), _recommended_hint(cfg))
    check_startable(cfg)  # nothing is written before this passes
    created = not out.exists()
    fresh = created or (out.is_dir() and not any(out.iterdir()))
    out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(
        out / "config.json",
        {
            "resolved": cfg.resolved(),
            "pipeline": cfg.method.pipeline_config(),
            "recommended": cfg.recommended,
            "run": {
                "workers": cfg.workers,
                "batch": cfg.batch,
                "episodes": cfg.episodes,
                **cfg.method.client.given(),
            },
        },
    )
    try:
        return _run_in(cfg, out)
    except BaseException:
        if fresh and not read_outcomes(out / "predictions.jsonl"):
            _undo_start(out, created)  # e.g. the checkpoint did not load: nothing to resume
        raise


def _run_in(cfg: EvalConfig, out: Path) -> dict:
    from tqdm import tqdm

    from .predictions import append_outcomes, read_outcomes, write_json_atomic
    from .report import write_run_report

    predictions = out / "predictions.jsonl"
    keys = [s.key for s in specs_of(cfg)]
    done = {o.key for o in read_outcomes(predictions)} & set(keys)
    batches = _batches(cfg, done)
    todo = sum(len(b) for b in batches)
    bar = tqdm(
        total=len(keys),
        initial=len(done),
        desc=f"eval {cfg.method.name}",
        unit="ep",
        disable=not cfg.progress,
    )
    tic = time.perf_counter()
    if batches and cfg.workers == 1:
        from .methods import create_method

        method = create_method(cfg.method, cfg.settings)
        try:
            for batch in batches:
                outcomes = evaluate_batch(cfg, method, batch)
                append_outcomes(predictions, outcomes)
                bar.update(len(outcomes))
        finally:
            method.close()
    elif batches:
        import multiprocessing

        with multiprocessing.get_context("spawn").Pool(cfg.workers, _init_worker, (cfg,)) as pool:
            for rows in pool.imap(_worker_batch, batches):
                append_outcomes(predictions, [EpisodeOutcome.from_dict(r) for r in rows])
                bar.update(len(rows))
    bar.close()
    seconds = time.perf_counter() - tic
    if todo:
        write_json_atomic(
            out / "timing.json",
            {
                "episodes": todo,
                "seconds": seconds,
                "episodes_per_s": todo / seconds,
                "workers": cfg.workers,
                "batch": cfg.batch,
            },
        )
    by_key: dict[str, EpisodeOutcome] = {}
    for outcome in read_outcomes(predictions):
        by_key.setdefault(outcome.key, outcome)
    outcomes = [by_key[k] for k in keys if k in by_key]
    return write_run_report(out, cfg.method.name, outcomes, cfg.resolved())
