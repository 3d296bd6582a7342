"""Find the answer inside a model's text: drop reasoning, pick fenced or tool-call regions.

Reasoning models repeat candidate coordinates while they think (RoboBrain 2.0's thinking lists every
point again in prose), so coordinates are read only from the answer part:

- text after the last ``</think>``; a lone ``</think>`` with no ``<think>`` (Qwen3 Thinking chat
  templates put the opening tag in the prompt) still means "everything before it is reasoning";
- a ``<think>`` that is never closed means the model ran out of tokens while thinking: no answer;
- inside that, the last ``<answer>...</answer>`` block when there is one (RoboBrain).

Within the answer, ```` ``` ```` fences and ``<tool_call>`` bodies are where a structured answer lives;
``preferred_regions`` returns them so that prose around them is not mined for numbers.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

_THINK_OPEN = re.compile(r"<\s*think\s*>", re.IGNORECASE)
_THINK_CLOSE = re.compile(r"<\s*/\s*think\s*>", re.IGNORECASE)
_ANSWER_OPEN = re.compile(r"<\s*answer\s*>", re.IGNORECASE)
_ANSWER_CLOSE = re.compile(r"<\s*/\s*answer\s*>", re.IGNORECASE)
_FENCE = re.compile(r"```[ \t]*[A-Za-z0-9_+-]*[ \t]*\n?(.*?)(?:```|\Z)", re.DOTALL)
_TOOL_CALL = re.compile(r"<\s*tool_call\s*>(.*?)(?:<\s*/\s*tool_call\s*>|\Z)", re.DOTALL | re.IGNORECASE)


@dataclass(frozen=True)
class AnswerSplit:
    """``reasoning`` and ``answer`` parts of a model text.

    ``reasoning_closed`` is False when a ``<think>`` was opened and never closed (truncated output).
    """

    reasoning: str
    answer: str
    reasoning_closed: bool = True


def _last_match(pattern: re.Pattern[str], text: str) -> re.Match[str] | None:
    match = None
    for match in pattern.finditer(text):
        pass
    return match


def split_reasoning(text: str) -> AnswerSplit:
    """Split ``text`` into reasoning and answer (see the module docstring for the rules)."""
    text = text.replace("\r\n", "\n").lstrip("\ufeff")
    reasoning = ""
    close = _last_match(_THINK_CLOSE, text)
    if close is not None:
        reasoning, answer = text[: close.start()], text[close.end() :]
        reasoning = _THINK_OPEN.sub("", reasoning, count=1)
    else:
        opening = _THINK_OPEN.search(text)
        if opening is not None:
            return AnswerSplit(reasoning=text[opening.end() :], answer="", reasoning_closed=False)
        answer = text
    opening = _last_match(_ANSWER_OPEN, answer)
    if opening is not None:
        before, inside = answer[: opening.start()], answer[opening.end() :]
        closing = _ANSWER_CLOSE.search(inside)
        reasoning = (reasoning + "\n" + before).strip("\n") if reasoning else before
        answer = inside[: closing.start()] if closing else inside
    else:
        closing = _ANSWER_CLOSE.search(answer)
        if closing is not None:  # missing <answer>: the text before </answer> is the answer
            answer = answer[: closing.start()]
    return AnswerSplit(reasoning=reasoning, answer=answer)


def preferred_regions(answer: str) -> list[tuple[int, str]]:
    """``(offset, text)`` of each fenced block and ``<tool_call>`` body, in order; ``[]`` if none.

    An unterminated fence or tool call (truncated output) runs to the end of the text.
    """
    regions = [(m.start(1), m.group(1)) for m in _FENCE.finditer(answer)]
    regions += [(m.start(1), m.group(1)) for m in _TOOL_CALL.finditer(answer)]
    regions.sort(key=lambda region: region[0])
    return regions


def blank_spans(text: str, spans: list[tuple[int, int]]) -> str:
    """``text`` with each ``(start, end)`` span replaced by spaces, so later offsets stay valid."""
    if not spans:
        return text
    chars = list(text)
    for start, end in spans:
        chars[start:end] = " " * (end - start)
    return "".join(chars)
