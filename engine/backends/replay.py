"""A backend that answers from a file of recorded outputs.

Users re-run the geometry and base-pose logic on logged model answers without loading a model;
tests drive every pipeline stage to exact numbers with it. The file is JSON Lines:

    {"_meta": {"grammar": "qwen3-vl", "arch": "qwen3_vl"}}      (optional first line)
    {"stage": "view_selection", "text": "{\"ID\": 3}"}
    {"stage": "affordance", "text": "[{\"point_2d\": [512, 610]}]", "request_id": "ep7/affordance"}

A request takes the answer recorded for its ``request_id`` if one is, else the next unused answer
of its stage. Resized sizes, needed by absolute-pixel grammars, come from the line
(``"resized_sizes": [[w, h], ...]``) or are recomputed with the recorded architecture's rule.
A call that fails (a request with no answer left) takes no answer at all, so the server's batcher,
which retries a failed batch one request at a time, hands every other request its own answer.
"""

from __future__ import annotations

import json
from collections import defaultdict, deque
from pathlib import Path
from typing import Sequence

from ..images import PixelBudget, resized_size
from ..types import Generation, ImageSize, Request
from .base import Backend, BackendConfig, BackendError

DEFAULT_BUDGET = PixelBudget(64 * 32 * 32, 1280 * 32 * 32)


def _read_answers(path: Path) -> tuple[dict, list[dict]]:
    if not path.exists():
        raise BackendError(f"replay answers file {path} does not exist")
    meta: dict = {}
    answers: list[dict] = []
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as error:
        raise BackendError(
            f"{path}: not UTF-8 text (byte {error.start}); the answers file is JSON lines"
        ) from None
    for number, line in enumerate(text.splitlines(), start=1):
        if not line.strip():
            continue
        try:
            record = json.loads(line)
        except json.JSONDecodeError as error:
            raise BackendError(f"{path}:{number}: not valid JSON ({error.msg})") from None
        if not isinstance(record, dict):
            raise BackendError(
                f"{path}:{number}: each line must be a JSON object, got {type(record).__name__}"
            )
        if "_meta" in record:
            meta = dict(record["_meta"])
            continue
        if not isinstance(record.get("text"), str):
            raise BackendError(f"{path}:{number}: field 'text' must be a string")
        if "stage" not in record and "request_id" not in record:
            raise BackendError(f"{path}:{number}: a line needs 'stage' or 'request_id'")
        answers.append(record)
    return meta, answers


class ReplayBackend(Backend):
    name = "replay"

    def __init__(self, config: BackendConfig):
        if not config.answers:
            raise BackendError("the replay backend needs an answers file (--answers FILE)")
        self.path = Path(config.answers)
        self.meta, answers = _read_answers(self.path)
        extra = dict(config.extra)
        self.grammar = extra.get("grammar") or self.meta.get("grammar")
        self.arch = extra.get("arch") or self.meta.get("arch", "qwen3_vl")
        self.budget = PixelBudget(
            config.min_pixels or self.meta.get("min_pixels", DEFAULT_BUDGET.min_pixels),
            config.max_pixels or self.meta.get("max_pixels", DEFAULT_BUDGET.max_pixels),
        )
        self._by_id = {a["request_id"]: a for a in answers if "request_id" in a}
        self._by_stage: dict[str, deque] = defaultdict(deque)
        for answer in answers:
            if "request_id" not in answer:
                self._by_stage[answer["stage"]].append(answer)
        self.calls: list[Request] = []

    @property
    def coordinate_format(self) -> str | None:
        return self.grammar

    def _answer_for(self, request: Request) -> dict:
        if request.request_id and request.request_id in self._by_id:
            return self._by_id.pop(request.request_id)
        queue = self._by_stage.get(request.stage)
        if not queue:
            raise BackendError(
                f"{self.path}: no recorded answer left for stage {request.stage!r}"
                + (f" (request_id {request.request_id!r})" if request.request_id else "")
            )
        return queue.popleft()

    def _put_back(self, taken: list[dict]) -> None:
        """Return answers taken by a call that failed, so they are handed out again, in the same order."""
        for answer in reversed(taken):
            if "request_id" in answer:
                self._by_id[answer["request_id"]] = answer
            else:
                self._by_stage[answer["stage"]].appendleft(answer)

    def generate(self, requests: Sequence[Request]) -> list[Generation]:
        """All of ``requests`` answered or none: a call that raises consumes no answer, so a caller that
        retries a failed batch one request at a time (the server's batcher) gets the same answers."""
        self.calls.extend(requests)
        taken: list[dict] = []
        try:
            for request in requests:
                taken.append(self._answer_for(request))
            return [self._generation(request, answer) for request, answer in zip(requests, taken)]
        except BaseException:
            self._put_back(taken)
            raise

    def _generation(self, request: Request, answer: dict) -> Generation:
        original = tuple(ImageSize(int(i.shape[1]), int(i.shape[0])) for i in request.images)
        if "resized_sizes" in answer:
            resized = tuple(ImageSize(int(w), int(h)) for w, h in answer["resized_sizes"])
        else:
            resized = tuple(resized_size(s.width, s.height, self.arch, self.budget) for s in original)
        text = answer["text"]
        return Generation(
            text=text,
            prompt_tokens=0,
            completion_tokens=len(text.split()),
            original_sizes=original,
            resized_sizes=resized,
            reasoning=text.split("</think>")[0].replace("<think>", "").strip() if "</think>" in text else "",
        )
