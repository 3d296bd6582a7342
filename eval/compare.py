"""``unilm-nav eval compare RUN...``: several finished runs side by side, checked and paired.

Why each part:

- **Same episodes, or say so.** A rate is only comparable to another over the same episodes: the
  same split, split version and episode settings (``config.json``; ``image_scale`` changes the
  labels) and the same episode ids. Runs scored over different sets are refused
  (``EpisodeSetError``) unless ``allow_different_episodes``; then the report opens with a warning
  naming each differing pair.
- **Paired test.** Two methods on the same episodes are compared episode by episode with McNemar's
  exact test (``statistics.mcnemar_paired``): on episode-level Overall success (pick-and-place
  episodes), success over all episodes, and per leg (every pick leg, every place leg; a chained
  place leg that never ran because its pick failed counts as a failure, as OVMM's cumulative rates
  do). The baseline is the first run, or ``baseline``; only shared episodes are paired.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from unilm_nav.errors import UserError

from .outcome import EpisodeOutcome
from .statistics import McNemarResult, mcnemar_paired


class CompareError(UserError, ValueError):
    """A folder given to ``eval compare`` holds no finished run (its ``metrics.json`` or
    ``predictions.jsonl`` is missing or broken)."""


class EpisodeSetError(CompareError):
    """Two runs given to ``eval compare`` were scored over different episodes."""


@dataclass(frozen=True)
class ScoredRun:
    """One finished run as compare reads it: its metrics, what defines its episodes, its outcomes by key."""

    folder: Path
    metrics: dict
    split: str | None
    split_version: int | None
    settings: dict | None  # config.json's resolved episode settings; None for a folder without one
    outcomes: dict[str, EpisodeOutcome]  # the scored episodes (the ones metrics.json counts), by key


def _read_json(path: Path, what: str):
    import json

    if not path.is_file():
        raise CompareError(
            f"{path} does not exist: {path.parent} is not a finished evaluation run "
            f"(still running, stopped, or not an --out folder of unilm-nav eval)"
            if what == "metrics"
            else f"{path} does not exist"
        )
    try:
        value = json.loads(path.read_text())
    except json.JSONDecodeError as error:
        raise CompareError(f"{path} is not valid JSON: {error}") from None
    if not isinstance(value, dict):
        raise CompareError(f"{path} holds {type(value).__name__}, not a {what} object")
    return value


def load_run(run_dir: str | Path) -> ScoredRun:
    """Read ``metrics.json`` (written last by a finished run), ``config.json`` and ``predictions.jsonl``."""
    from .predictions import read_outcomes

    folder = Path(run_dir)
    metrics = _read_json(folder / "metrics.json", "metrics")
    config = _read_json(folder / "config.json", "config") if (folder / "config.json").is_file() else {}
    resolved = config.get("resolved") or {}
    predictions = folder / "predictions.jsonl"
    if not predictions.is_file():
        raise CompareError(f"{predictions} does not exist: the paired comparison needs each run's episodes")
    try:
        rows = read_outcomes(predictions, repair=False)  # compare never writes into a run folder
    except (ValueError, TypeError) as error:
        raise CompareError(f"{predictions}: {error}") from None
    by_key: dict[str, EpisodeOutcome] = {}
    for outcome in rows:
        by_key.setdefault(outcome.key, outcome)  # the runner scores the first line of a key
    unavailable = set(metrics.get("unavailable") or [])
    keys = metrics.get("episode_keys")  # absent in runs written before it existed
    keys = [k for k in by_key if k not in unavailable] if keys is None else keys
    missing = [k for k in keys if k not in by_key]
    if missing:
        raise CompareError(
            f"{predictions} lacks {len(missing)} episode(s) that {folder / 'metrics.json'} scored, "
            f"e.g. {missing[0]!r}: the folder was changed after the run"
        )
    return ScoredRun(
        folder,
        metrics,
        metrics.get("split", resolved.get("split")),
        metrics.get("split_version", resolved.get("split_version")),
        resolved.get("settings"),
        {k: by_key[k] for k in keys},
    )


def _flat(value, prefix: str) -> dict:
    if not isinstance(value, dict):
        return {prefix: value}
    return {k: v for key, item in value.items() for k, v in _flat(item, f"{prefix}.{key}").items()}


@dataclass(frozen=True)
class EpisodeSetDifference:
    """How the episode sets of runs ``a`` and ``b`` differ: ``differing`` of ``total`` episodes (the
    union); ``same_ids_same_episodes`` is False when an id means another episode in each (another
    split version or episode settings), so nothing can be paired."""

    a: Path
    b: Path
    differing: int
    total: int
    why: str
    same_ids_same_episodes: bool

    def describe(self) -> str:
        return f"{self.a} and {self.b} were scored over different episodes: {self.differing} of {self.total} differ ({self.why})"


def episode_set_difference(a: ScoredRun, b: ScoredRun) -> EpisodeSetDifference | None:
    """None when ``a`` and ``b`` were scored over the same episodes."""
    keys_a, keys_b = set(a.outcomes), set(b.outcomes)
    union = len(keys_a | keys_b)
    reasons = []
    if (a.split, a.split_version) != (b.split, b.split_version):
        reasons.append(f"split {a.split} v{a.split_version} vs {b.split} v{b.split_version}")
    if a.settings is not None and b.settings is not None and a.settings != b.settings:
        fa, fb = _flat(a.settings, "settings"), _flat(b.settings, "settings")
        changed = [
            f"{k} {fa.get(k)!r} vs {fb.get(k)!r}" for k in sorted(set(fa) | set(fb)) if fa.get(k) != fb.get(k)
        ]
        reasons.append(
            "episode "
            + ", ".join(changed[:3])
            + (f" and {len(changed) - 3} more" if len(changed) > 3 else "")
        )
    if reasons:
        return EpisodeSetDifference(
            a.folder, b.folder, union, union, "; ".join(reasons) + ": the same ids are other episodes", False
        )
    if keys_a == keys_b:
        return None
    only_a, only_b = len(keys_a - keys_b), len(keys_b - keys_a)
    return EpisodeSetDifference(
        a.folder,
        b.folder,
        only_a + only_b,
        union,
        f"{only_a} only in {a.folder}, {only_b} only in {b.folder}",
        True,
    )


PAIRED_OUTCOMES = ("Overall (pick-and-place episodes)", "Success (all episodes)", "Pick legs", "Place legs")


def _trials(run: ScoredRun, keys: list[str]) -> dict[str, dict[str, bool]]:
    """Per paired outcome, trial id -> success, over the episodes ``keys``."""
    trials: dict[str, dict[str, bool]] = {name: {} for name in PAIRED_OUTCOMES}
    for key in keys:
        o = run.outcomes[key]
        if o.kind == "pick_and_place":
            trials[PAIRED_OUTCOMES[0]][key] = bool(o.success)
        trials[PAIRED_OUTCOMES[1]][key] = bool(o.success)
        for i, leg in enumerate(o.legs):
            name = PAIRED_OUTCOMES[2] if leg.get("kind") == "pick" else PAIRED_OUTCOMES[3]
            trials[name][leg.get("leg_id") or f"{key}/{i}"] = leg.get("success") is True  # not run: failed
    return trials


def paired_tests(baseline: ScoredRun, other: ScoredRun) -> dict[str, McNemarResult]:
    """McNemar's exact test per paired outcome, over the episodes both runs scored (outcomes with no
    shared trial, e.g. no pick-and-place episode, are left out)."""
    keys = [k for k in baseline.outcomes if k in other.outcomes]
    ta, tb = _trials(baseline, keys), _trials(other, keys)
    results = {}
    for name in PAIRED_OUTCOMES:
        ids = [t for t in ta[name] if t in tb[name]]
        if ids:
            results[name] = mcnemar_paired([ta[name][t] for t in ids], [tb[name][t] for t in ids])
    return results


def _p(value: float) -> str:
    return f"{value:.3g}"


def paired_table(pairs: list[tuple[str, str, dict[str, McNemarResult] | str]]) -> str:
    """Markdown: one row per (baseline, run, outcome); a pair that cannot be paired gets one row saying why."""
    lines = [
        "## Paired comparison on the same episodes (McNemar's exact test)",
        "",
        (
            "b: the baseline succeeded and the run failed; c: the run succeeded and the baseline failed. "
            "p: two-sided exact binomial test of b against c (with no real difference each discordant "
            "trial is a coin flip); p >= 0.05: not distinguishable on these episodes."
        ),
        "",
        "| Baseline | Run | Outcome | Pairs | Both succeed | b: baseline only | c: run only | Neither | p (two-sided) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for base, name, results in pairs:
        if isinstance(results, str):
            lines.append(f"| {base} | {name} | not paired: {results} | – | – | – | – | – | – |")
            continue
        lines += [
            f"| {base} | {name} | {outcome} | {r.pairs} | {r.both} | {r.b} | {r.c} | {r.neither} | {_p(r.p_value)} |"
            for outcome, r in results.items()
        ]
    return "\n".join(lines) + "\n"


def _same_folder(a: str | Path, b: str | Path) -> bool:
    return Path(a).resolve() == Path(b).resolve()


def compare_runs(
    run_dirs: list[str | Path],
    out: str | Path | None = None,
    folder_names: bool = False,
    baseline: str | Path | None = None,
    allow_different_episodes: bool = False,
) -> str:
    """One report (and, with ``out``, ``compare.md`` and the plots) for several runs: the rate table,
    the failure table and the paired tests of every run against ``baseline`` (default: the first).

    Rows are named by each run's method, or with ``folder_names`` by its folder: a method name comes
    from ``--model``, so two checkpoints passed as ``DIR/model`` (or one registry name that later
    pointed at another model) would read the same in a figure. Raises ``EpisodeSetError`` for runs
    over different episodes unless ``allow_different_episodes``."""
    from .report import (
        failure_table,
        latex_table,
        markdown_table,
        plot_failure_breakdown,
        plot_stage_rates,
        write_csv,
    )

    dirs = list(run_dirs)
    if baseline is not None and not any(_same_folder(baseline, d) for d in dirs):
        dirs.insert(0, baseline)
    loaded = [load_run(d) for d in dirs]
    names: list[str] = []
    for run in loaded:
        name = run.folder.name if folder_names else run.metrics.get("method") or run.folder.name
        names.append(name if name not in names else f"{name} ({run.folder.name})")
    base_index = 0 if baseline is None else next(i for i, d in enumerate(dirs) if _same_folder(baseline, d))
    base = loaded[base_index]
    differences, pairs = [], []
    for i, run in enumerate(loaded):
        if i == base_index:
            continue
        difference = episode_set_difference(base, run)
        if difference is not None and not allow_different_episodes:
            raise EpisodeSetError(
                difference.describe() + "; compare runs over the same split and episodes, "
                "or pass --allow-different-episodes"
            )
        if difference is not None:
            differences.append(difference)
        if difference is not None and not difference.same_ids_same_episodes:
            pairs.append((names[base_index], names[i], "different episodes under the same ids"))
        else:
            pairs.append((names[base_index], names[i], paired_tests(base, run) or "no shared episode"))
    runs = dict(zip(names, (r.metrics for r in loaded)))
    warning = ""
    if differences:
        warning = (
            "> **WARNING: these runs were scored over DIFFERENT EPISODES; their rates are not comparable.** "
            + " ".join(d.describe() + "." for d in differences)
            + " The paired tests use only the episodes both runs scored.\n\n"
        )
    report = warning + markdown_table(runs) + "\n" + failure_table(runs) + "\n" + paired_table(pairs)
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "compare.md").write_text(
            "# Benchmark comparison\n\n"
            + report
            + "\n![stage success rates](compare_stage_rates.png)\n"
            + "\n![failures by first wrong stage, % of episodes](compare_failure_breakdown.png)\n"
            + "\nThe same rates as `compare.csv` (one row per run and metric) and `compare.tex` (booktabs).\n"
        )
        plot_stage_rates(runs, out / "compare_stage_rates.png")
        plot_failure_breakdown(runs, out / "compare_failure_breakdown.png")
        write_csv(runs, out / "compare.csv")
        (out / "compare.tex").write_text(latex_table(runs))
    return report
