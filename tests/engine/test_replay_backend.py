"""The replay backend: recorded answers by request id or stage order, with resized sizes."""

from __future__ import annotations

import json

import numpy as np
import pytest
from unilm_nav.engine.backends import BackendConfig, BackendError, create_backend
from unilm_nav.engine.types import ImageSize, Request


def _write(path, lines):
    path.write_text("\n".join(json.dumps(line) for line in lines) + "\n")
    return str(path)


def test_answers_by_stage_order_and_request_id(tmp_path):
    answers = _write(
        tmp_path / "a.jsonl",
        [
            {"_meta": {"grammar": "robobrain2.0", "arch": "qwen2_5_vl"}},
            {"stage": "view_selection", "text": '{"ID": 1}'},
            {"stage": "view_selection", "text": '{"ID": 2}'},
            {"request_id": "special", "text": "[(10, 20)]"},
        ],
    )
    backend = create_backend("replay", BackendConfig(answers=answers))
    assert backend.coordinate_format == "robobrain2.0"
    image = np.zeros((640, 480, 3), dtype=np.uint8)
    first, special, second = backend.generate(
        [
            Request(text="q", stage="view_selection"),
            Request(text="q", stage="affordance", images=(image,), request_id="special"),
            Request(text="q", stage="view_selection"),
        ]
    )
    assert (first.text, second.text, special.text) == ('{"ID": 1}', '{"ID": 2}', "[(10, 20)]")
    assert special.original_sizes == (ImageSize(480, 640),)
    assert special.resized_sizes == (ImageSize(476, 644),)  # Qwen2.5-VL factor 28 on 480 x 640
    with pytest.raises(BackendError, match="no recorded answer left for stage 'view_selection'"):
        backend.generate_one(Request(text="q", stage="view_selection"))


def test_recorded_resized_sizes_win(tmp_path):
    answers = _write(
        tmp_path / "a.jsonl", [{"stage": "affordance", "text": "x", "resized_sizes": [[320, 448]]}]
    )
    backend = create_backend("replay", BackendConfig(answers=answers))
    generation = backend.generate_one(
        Request(text="q", stage="affordance", images=(np.zeros((640, 480, 3), np.uint8),))
    )
    assert generation.resized_sizes == (ImageSize(320, 448),)


@pytest.mark.parametrize(
    "content, message",
    [
        ("{not json\n", "a.jsonl:1: not valid JSON"),
        ('["a list"]\n', "must be a JSON object"),
        ('{"stage": "x", "text": 3}\n', "field 'text' must be a string"),
        ('{"text": "x"}\n', "needs 'stage' or 'request_id'"),
    ],
)
def test_bad_answer_files_name_the_line(tmp_path, content, message):
    path = tmp_path / "a.jsonl"
    path.write_text(content)
    with pytest.raises(BackendError, match=message):
        create_backend("replay", BackendConfig(answers=str(path)))


def test_missing_file_and_unknown_backend(tmp_path):
    with pytest.raises(BackendError, match="does not exist"):
        create_backend("replay", BackendConfig(answers=str(tmp_path / "none.jsonl")))
    with pytest.raises(KeyError, match="did you mean 'replay'"):
        create_backend("replya", BackendConfig())
