"""Answer scoring: the record's own answer is a hit in every stage, a far or broken one is not."""

from __future__ import annotations

import json

from unilm_nav.engine.types import Generation, ImageSize
from unilm_nav.finetune.data import load_split
from unilm_nav.finetune.evaluate import _score, merge_counts


def _generation(row, text):
    sizes = tuple(ImageSize(image.width, image.height) for image in row["images"])
    return Generation(
        text=text, prompt_tokens=1, completion_tokens=1, original_sizes=sizes, resized_sizes=sizes
    )


def test_the_stored_answer_scores_as_a_hit_in_every_stage(mixed_records):
    rows = list(load_split(mixed_records, "train"))
    assert {r["stage"] for r in rows} == {"affordance", "view_selection", "base_pose"}
    for row in rows:
        assert _score(row, _generation(row, row["answer"]), (10.0, 0.1)) == (True, True), row["stage"]
        assert _score(row, _generation(row, "no idea"), (10.0, 0.1)) == (False, False)


def test_a_point_beyond_the_tolerance_is_a_parsed_miss(affordance_records):
    row = next(iter(load_split(affordance_records, "train")))
    (entry,) = json.loads(row["answer"])
    x, y = entry["point_2d"]
    shifted = json.dumps(
        [{"point_2d": [min(1000, x + 200), y], "label": entry["label"]}]
    )  # 25.6 px at 128 px
    assert _score(row, _generation(row, shifted), (10.0, 0.1)) == (True, False)
    assert _score(row, _generation(row, shifted), (30.0, 0.1)) == (True, True)


def test_counts_merge_across_processes():
    parts = [
        {"affordance": {"n": 2, "parsed": 2, "hits": 1}},
        {"affordance": {"n": 2, "parsed": 1, "hits": 1}},
    ]
    assert merge_counts(parts)["affordance"] == {"n": 4, "parsed": 3, "hits": 2, "accuracy": 0.5}
