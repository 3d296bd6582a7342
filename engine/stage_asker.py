"""Ask a backend one question per item, batched across items, with bounded retries and voting.

Every stage of the pipeline is "build a request per episode, parse each answer"; this module does
the part they share. All items of a round go to the backend in one ``generate`` call (so a batch of
episodes is one batch of model calls); an answer that fails to parse is asked again with a format
reminder, at most ``max_retries`` times, and then becomes a typed failure. With ``samples > 1``
each item is sampled that many times and ``aggregate`` picks the answer (self-consistency). A
request the backend could not serve (``Generation.error``: too long for the context, out of memory
alone) fails its item at once, and only its item.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

from .backends.base import Backend, BackendError
from .formats.errors import FormatParseError
from .types import Generation, Request


@dataclass(frozen=True)
class Question:
    """One item's request, how to read its answer, and what to add when asking again."""

    request: Request
    parse: Callable[[Generation], Any]  # raises FormatParseError (or ValueError) on a bad answer
    reminder: Callable[[str], str]  # error text -> text appended to the prompt on a retry
    notes: Callable[[Generation], list[str]] | None = None  # what to record of an answer that parsed


@dataclass
class AnswerRecord:
    """What happened to one question: the value (or the error), every raw text, counts and times."""

    value: Any = None
    ok: bool = False
    error: str = ""
    raw_texts: list[str] = field(default_factory=list)
    generations: list[Generation] = field(default_factory=list)
    retries: int = 0
    latency_s: float = 0.0
    model_time_s: float = 0.0
    notes: list[str] = field(default_factory=list)

    @property
    def sampling(self) -> dict:
        """The decoding settings the backend applied to the last answer (``Generation.sampling``)."""
        return dict(self.generations[-1].sampling) if self.generations else {}


def _sampled(request: Request, index: int, samples: int, temperature: float) -> Request:
    if samples == 1:
        return request
    sampling = dataclasses.replace(
        request.sampling, temperature=temperature, seed=request.sampling.seed + index
    )
    return dataclasses.replace(request, sampling=sampling, request_id=f"{request.request_id}#s{index}")


def _model_time(backend: Backend) -> float | None:
    value = getattr(backend, "model_time_s", None)
    return float(value) if isinstance(value, (int, float)) else None


def ask(
    backend: Backend,
    questions: Sequence[Question],
    max_retries: int,
    samples: int = 1,
    aggregate: Callable[[list[Any]], Any] | None = None,
    temperature: float = 0.7,
) -> list[AnswerRecord]:
    """Ask every question; returns one record per question, in order. Never raises on bad answers."""
    records = [AnswerRecord() for _ in questions]
    pending = list(range(len(questions)))
    extra_text = ["" for _ in questions]
    for attempt in range(max_retries + 1):
        if not pending:
            break
        batch, owners = [], []
        for index in pending:
            base = questions[index].request
            request = base.with_text(base.text + extra_text[index]) if extra_text[index] else base
            for sample in range(samples):
                batch.append(_sampled(request, sample, samples, temperature))
                owners.append(index)
        before = _model_time(backend)
        start = time.perf_counter()
        try:
            generations = backend.generate(batch)
        except BackendError as error:
            for index in pending:
                records[index].error = f"backend error: {error}"
            return records
        elapsed = time.perf_counter() - start
        after = _model_time(backend)
        model_time = (
            (after - before)
            if before is not None and after is not None
            else sum(g.model_time_s for g in {id(g): g for g in generations}.values())
        )
        values: dict[int, list[Any]] = {index: [] for index in pending}
        errors: dict[int, str] = {}
        unserved: dict[int, str] = {}  # the backend could not serve it: asking again would not help
        for index, generation in zip(owners, generations):
            record = records[index]
            record.raw_texts.append(generation.text)
            record.generations.append(generation)
            if generation.error:
                unserved[index] = f"backend error: {generation.error}"
                continue
            try:
                values[index].append(questions[index].parse(generation))
            except (FormatParseError, ValueError) as error:
                errors[index] = str(getattr(error, "reason", None) or error)
                continue
            if questions[index].notes is not None:
                record.notes += questions[index].notes(generation)
        still_pending = []
        for index in pending:
            record = records[index]
            record.latency_s += elapsed
            record.model_time_s += model_time
            record.retries = attempt
            if values[index]:
                record.ok = True
                record.error = ""
                record.value = aggregate(values[index]) if aggregate else values[index][0]
            elif index in unserved:
                record.error = unserved[index]
            else:
                record.error = errors.get(index, "no answer")
                extra_text[index] = questions[index].reminder(record.error)
                still_pending.append(index)
        pending = still_pending
    return records
