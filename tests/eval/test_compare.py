"""Counts, intervals and ``eval compare``'s episode-set check and paired test, on real runs.

The oracle and the heuristic run on the eight smoke episodes (both robots: pick, place, relational
place, pick-and-place) and the oracle once more on two of them, at half resolution, once per
module; every expected number is derived from the runs' own ``predictions.jsonl``.
"""

from __future__ import annotations

import json
import shutil

import pytest
from unilm_nav.eval.statistics import mcnemar_exact, wilson_interval

SCALE = 0.5
PREVIOUS_KEYS = {
    "episodes",
    "success_rates",
    "chained",
    "diagnostics",
    "failure_breakdown",
    "latency_s",
    "method",
    "split",
    "split_version",
    "unavailable",
}


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    from unilm_nav.eval.episodes import EpisodeSettings
    from unilm_nav.eval.methods import MethodConfig
    from unilm_nav.eval.runner import EvalConfig, run

    root = tmp_path_factory.mktemp("compare")
    for name, baseline, episodes in (
        ("oracle", "oracle", None),
        ("heuristic", "heuristic", None),
        ("oracle2", "oracle", 2),
    ):
        run(
            EvalConfig(
                method=MethodConfig(baseline=baseline),
                out=str(root / name),
                split="smoke",
                episodes=episodes,
                batch=4,
                settings=EpisodeSettings(image_scale=SCALE),
                progress=False,
            )
        )
    return root


def _rows(folder) -> list[dict]:
    return [json.loads(line) for line in (folder / "predictions.jsonl").read_text().splitlines()]


def _cell(rate, count) -> str:
    return f"{100 * rate:.1f} ({count['successes']}/{count['n']}, {100 * count['low']:.1f}–{100 * count['high']:.1f})"


def test_metrics_json_keeps_its_keys_and_gains_a_count_and_interval_per_rate(runs):
    metrics = json.loads((runs / "heuristic" / "metrics.json").read_text())
    assert PREVIOUS_KEYS | {"intervals", "episode_keys"} <= set(metrics)
    rows = _rows(runs / "heuristic")
    assert metrics["episode_keys"] == [r["key"] for r in rows]
    chained = [r for r in rows if r["kind"] == "pick_and_place"]
    expected = {
        ("success_rates", "all"): (sum(r["success"] for r in rows), len(rows)),
        ("chained", "overall"): (sum(r["success"] for r in chained), len(chained)),
        ("success_rates", "place"): (
            sum(r["success"] for r in rows if r["kind"] == "place"),
            sum(r["kind"] == "place" for r in rows),
        ),
    }
    for (group, key), (k, n) in expected.items():
        count = metrics["intervals"][group][key]
        assert (count["successes"], count["n"]) == (k, n), (group, key)
    for group, counts in metrics["intervals"].items():
        for key, count in counts.items():
            rate = metrics[group][key]
            assert rate == count["successes"] / count["n"], (group, key)
            assert (count["low"], count["high"]) == wilson_interval(count["successes"], count["n"])
            assert count["low"] <= rate <= count["high"]
    assert "average" not in metrics["intervals"]["chained"]  # a mean of nested rates, not a proportion
    report = (runs / "heuristic" / "report.md").read_text()
    overall = _cell(metrics["chained"]["overall"], metrics["intervals"]["chained"]["overall"])
    assert (
        f"| heuristic | {_cell(metrics['chained']['find_obj'], metrics['intervals']['chained']['find_obj'])} |"
        in report
    )
    assert f" {overall} |" in report


def test_compare_pairs_every_run_with_the_baseline_on_the_same_episodes(runs, capsys):
    from unilm_nav.engine.cli import main

    oracle, heuristic = _rows(runs / "oracle"), _rows(runs / "heuristic")
    assert (
        main(["eval", "compare", str(runs / "oracle"), str(runs / "heuristic"), "--out", str(runs / "cmp")])
        == 0
    )
    table = capsys.readouterr().out
    assert "WARNING" not in table and "## Paired comparison" in table
    b = sum(o["success"] and not h["success"] for o, h in zip(oracle, heuristic))
    c = sum(h["success"] and not o["success"] for o, h in zip(oracle, heuristic))
    both = sum(o["success"] and h["success"] for o, h in zip(oracle, heuristic))
    row = f"| oracle | heuristic | Success (all episodes) | {len(oracle)} | {both} | {b} | {c} | {len(oracle) - both - b - c} |"
    assert row + f" {mcnemar_exact(b, c):.3g} |" in table
    pick_legs = [
        (o_leg["success"] is True, h_leg["success"] is True)
        for o, h in zip(oracle, heuristic)
        for o_leg, h_leg in zip(o["legs"], h["legs"])
        if o_leg["kind"] == "pick"
    ]
    b = sum(x and not y for x, y in pick_legs)
    c = sum(y and not x for x, y in pick_legs)
    assert f"| oracle | heuristic | Pick legs | {len(pick_legs)} |" in table
    assert f"| {b} | {c} |" in table.split("| Pick legs |")[1].splitlines()[0]
    heuristic_metrics = json.loads((runs / "heuristic" / "metrics.json").read_text())
    assert (
        _cell(
            heuristic_metrics["success_rates"]["place"],
            heuristic_metrics["intervals"]["success_rates"]["place"],
        )
        in table
    )
    assert "## Paired comparison" in (runs / "cmp" / "compare.md").read_text()
    # --baseline swaps the roles: the oracle's wins become the run's
    assert (
        main(
            [
                "eval",
                "compare",
                str(runs / "oracle"),
                str(runs / "heuristic"),
                "--baseline",
                str(runs / "heuristic"),
            ]
        )
        == 0
    )
    swapped = capsys.readouterr().out
    assert "| heuristic | oracle | Pick legs |" in swapped
    assert f"| {c} | {b} |" in swapped.split("| Pick legs |")[1].splitlines()[0]


def test_compare_refuses_runs_over_different_episodes_in_one_line(runs, capsys):
    from unilm_nav.engine.cli import main

    code = main(["eval", "compare", str(runs / "oracle"), str(runs / "oracle2")])
    captured = capsys.readouterr()
    assert code == 2 and captured.out == "" and "Traceback" not in captured.err
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1
    assert (
        f"{runs / 'oracle'} and {runs / 'oracle2'} were scored over different episodes: 6 of 8 differ"
        in lines[0]
    )
    assert "--allow-different-episodes" in lines[0]
    assert (
        main(["eval", "compare", str(runs / "oracle"), str(runs / "oracle2"), "--allow-different-episodes"])
        == 0
    )
    table = capsys.readouterr().out
    assert table.startswith("> **WARNING: these runs were scored over DIFFERENT EPISODES")
    assert (
        "| oracle | oracle (oracle2) | Success (all episodes) | 2 | 2 | 0 | 0 | 0 | 1 |" in table
    )  # the 2 shared episodes


def test_compare_refuses_another_split_version_or_other_episode_settings(runs, capsys):
    """A copy of the heuristic run relabelled as an older split version (as a run from before a
    ``SPLIT_VERSION`` change reads), and one as rendered at another image scale: same ids, other episodes."""
    from unilm_nav.engine.cli import main
    from unilm_nav.eval.splits import SPLIT_VERSION

    older, rescaled = runs / "older", runs / "rescaled"
    for folder in (older, rescaled):
        shutil.copytree(runs / "heuristic", folder, dirs_exist_ok=True)
    metrics = json.loads((older / "metrics.json").read_text())
    (older / "metrics.json").write_text(json.dumps({**metrics, "split_version": SPLIT_VERSION - 1}))
    config = json.loads((rescaled / "config.json").read_text())
    config["resolved"]["settings"]["image_scale"] = 1.0
    (rescaled / "config.json").write_text(json.dumps(config))
    assert main(["eval", "compare", str(runs / "oracle"), str(older)]) == 2
    err = capsys.readouterr().err
    assert f"8 of 8 differ (split smoke v{SPLIT_VERSION} vs smoke v{SPLIT_VERSION - 1}" in err
    assert main(["eval", "compare", str(runs / "oracle"), str(rescaled)]) == 2
    assert f"8 of 8 differ (episode settings.image_scale {SCALE} vs 1.0" in capsys.readouterr().err
    assert main(["eval", "compare", str(runs / "oracle"), str(older), "--allow-different-episodes"]) == 0
    assert (
        "| oracle | heuristic | not paired: different episodes under the same ids |"
        in capsys.readouterr().out
    )


def test_compare_writes_csv_latex_and_failure_shares_beside_the_markdown(runs, capsys):
    """Issue 29 item 4: relative failure shares, the failure plot in compare.md, a CSV and a LaTeX table."""
    import csv

    from unilm_nav.engine.cli import main

    out = runs / "cmp_files"
    assert main(["eval", "compare", str(runs / "oracle"), str(runs / "heuristic"), "--out", str(out)]) == 0
    capsys.readouterr()
    metrics = {
        name: json.loads((runs / name / "metrics.json").read_text()) for name in ("oracle", "heuristic")
    }

    rows = list(csv.DictReader((out / "compare.csv").open()))
    assert {r["method"] for r in rows} == {"oracle", "heuristic"}
    place = next(r for r in rows if r["method"] == "heuristic" and r["metric"] == "Place SR")
    count = metrics["heuristic"]["intervals"]["success_rates"]["place"]
    assert float(place["rate"]) == pytest.approx(metrics["heuristic"]["success_rates"]["place"])
    assert (int(place["successes"]), int(place["n"])) == (count["successes"], count["n"])
    assert float(place["low"]) == pytest.approx(count["low"]) and float(place["high"]) == pytest.approx(
        count["high"]
    )
    episodes = metrics["heuristic"]["episodes"]
    for stage, failed in metrics["heuristic"]["failure_breakdown"].items():
        row = next(r for r in rows if r["method"] == "heuristic" and r["metric"] == f"failed at {stage}")
        assert int(row["successes"]) == failed and float(row["rate"]) == pytest.approx(failed / episodes)

    tex = (out / "compare.tex").read_text()
    assert tex.startswith(r"\begin{tabular}") and tex.rstrip().endswith(r"\end{tabular}")
    body = [line for line in tex.splitlines() if line.startswith(("oracle &", "heuristic &"))]
    assert len(body) == 2 and all(line.count("&") == tex.splitlines()[2].count("&") for line in body)
    assert f"({count['successes']}/{count['n']}," in tex

    md = (out / "compare.md").read_text()
    assert (
        "](compare_failure_breakdown.png)" in md
        and (out / "compare_failure_breakdown.png").stat().st_size > 0
    )
    heuristic_row = next(
        line for line in md.splitlines() if line.startswith("| heuristic |") and "%)" in line
    )
    worst = max(metrics["heuristic"]["failure_breakdown"].items(), key=lambda kv: kv[1])
    assert f"{worst[1]} ({100 * worst[1] / episodes:.1f} %)" in heuristic_row


def test_latex_escapes_method_names():
    from unilm_nav.eval.report import latex_escape

    assert latex_escape("lora_4b & 50% #1") == r"lora\_4b \& 50\% \#1"
