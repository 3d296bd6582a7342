"""A client of an OpenAI-compatible chat-completions server: ``unilm-nav serve`` or ``vllm serve``.

Why it is built this way:
- **Same pixels.** Images are resized here by ``engine.images`` (the model's architecture factor and
  pixel budget) and sent as lossless PNG data URLs at that size, so the server's own smart-resize
  leaves them as they are and ``Generation.resized_sizes`` is what its vision encoder saw. The rule
  comes from the server: ``unilm-nav serve`` lists it in ``/v1/models`` (``unilm_nav``: arch, pixel
  budget, answer grammar) and reports the sizes it saw in every answer, which are checked against
  ours. A plain ``vllm serve`` lists no rule: it is taken from our registry entry of the served
  model id (or ``extra arch=`` with ``--min-pixels/--max-pixels``), and is exact only when that
  server's processor budget contains it (``--mm-processor-kwargs``; docs/serve.md).
- **Same constraints.** A grammar goes as the EBNF the vLLM backend sends (``vllm_constraints``), in
  the field the server takes: ``structured_outputs`` (vLLM >= 0.10.2) or ``guided_grammar`` (older;
  removed in 0.12, where it is silently ignored). Every constrained answer is replayed through
  xgrammar here, so a server that ignored the field fails loudly instead of answering freely.
- **Failures are typed.** Each request has its own timeouts; 429, 5xx and lost connections are
  retried with exponential backoff (``max_retries`` times, honouring ``Retry-After``); anything
  else, or the last failure, is a :class:`ServerRequestError` naming the URL and HTTP status.
- **Bounded.** ``generate`` sends its requests concurrently, at most ``max_in_flight`` at a time
  (one pool per backend, shared by every caller), so the server can batch them.
"""

from __future__ import annotations

import base64
import io
import os
import random
import re
import time
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np

from ..images import PixelBudget, prepare_image
from ..types import Generation, ImageSize, Request
from .base import Backend, BackendConfig, BackendError
from .prompting import effective_sampling

THINK_CLOSE = "</think>"
# Request fields that carry an EBNF grammar, newest first; ``unilm-nav serve`` takes both.
STRUCTURED_OUTPUTS = "structured_outputs"
GUIDED_GRAMMAR = "guided_grammar"
GRAMMAR_FIELDS = (STRUCTURED_OUTPUTS, GUIDED_GRAMMAR)
STRUCTURED_OUTPUTS_SINCE = (0, 10, 2)  # vLLM's first release with ``structured_outputs``
RETRY_STATUSES = frozenset({429, 500, 502, 503, 504})
# Statuses that judge one request (too long for the context, a body the server cannot read), not the
# server: that request fails alone, as in the in-process backends; anything else stops the batch.
REQUEST_STATUSES = frozenset({400, 413, 422})
MAX_BACKOFF_S = 30.0


class ServerRequestError(BackendError):
    """A request to the server failed: ``url``, ``status`` (``None`` when no answer came) and ``attempts``."""

    def __init__(self, url: str, status: int | None, detail: str, attempts: int = 1):
        self.url, self.status, self.attempts = url, status, attempts
        said = f"HTTP {status}" if status is not None else "no answer"
        tries = f" after {attempts} attempts" if attempts > 1 else ""
        super().__init__(f"{url}: {said}{tries}: {detail}")


@dataclass(frozen=True)
class ResizeRule:
    """How the server's model resizes images, and where we learned it (``source``)."""

    arch: str
    budget: PixelBudget
    grammar: str | None
    thinking: bool
    generation_suffix: str
    source: str  # "server" (unilm-nav serve's /v1/models) | "registry" | "config"


def png_data_url(image: np.ndarray) -> str:
    """An H x W x 3 uint8 array as a ``data:image/png;base64,...`` URL (lossless)."""
    from PIL import Image

    buffer = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(image, dtype=np.uint8)).save(buffer, format="PNG", compress_level=1)
    return "data:image/png;base64," + base64.b64encode(buffer.getvalue()).decode("ascii")


def parse_version(text: str) -> tuple[int, ...]:
    """``"0.11.0rc1"`` -> ``(0, 11, 0)``: the leading numeric parts of a version string."""
    match = re.match(r"\d+(?:\.\d+)*", str(text).strip())
    return tuple(int(part) for part in match.group(0).split(".")) if match else ()


def grammar_field_for_version(version: str) -> str:
    return STRUCTURED_OUTPUTS if parse_version(version) >= STRUCTURED_OUTPUTS_SINCE else GUIDED_GRAMMAR


def grammar_body(field_name: str, ebnf: str) -> dict:
    """The request fields that constrain the answer to ``ebnf`` under ``field_name``."""
    if field_name == STRUCTURED_OUTPUTS:
        return {STRUCTURED_OUTPUTS: {"grammar": ebnf}}
    if field_name == GUIDED_GRAMMAR:
        return {GUIDED_GRAMMAR: ebnf}
    raise BackendError(f"structured_output_field {field_name!r} is not one of {GRAMMAR_FIELDS}")


@lru_cache(maxsize=256)
def _text_matcher_grammar(ebnf: str):
    import xgrammar as xgr

    compiler = xgr.GrammarCompiler(xgr.TokenizerInfo([""]), cache_enabled=False)
    return compiler.compile_grammar(xgr.Grammar.from_ebnf(ebnf))


def grammar_allows(ebnf: str, text: str, complete: bool) -> bool:
    """Whether ``text`` is a string the grammar accepts (a prefix of one if not ``complete``)."""
    import xgrammar as xgr

    matcher = xgr.GrammarMatcher(_text_matcher_grammar(ebnf), terminate_without_stop_token=True)
    if text and not matcher.accept_string(text):
        return False
    return matcher.is_completed() or matcher.is_terminated() or not complete


def constrained_part(text: str) -> str:
    """The part of an answer a grammar constrains: after ``</think>`` and its blank line, if any."""
    if THINK_CLOSE not in text:
        return text
    after = text.split(THINK_CLOSE, 1)[1]
    return after.removeprefix("\n\n")


def _sizes(pairs: Any) -> tuple[ImageSize, ...] | None:
    if not isinstance(pairs, list):
        return None
    return tuple(ImageSize(int(w), int(h)) for w, h in pairs)


class OpenAIBackend(Backend):
    """``--backend openai --base-url URL [--api-key-env VAR]``; ``model`` is the served model's name
    (empty: the server's first). ``extra``: ``structured_output_field``, ``arch``, ``grammar``,
    ``retry_backoff_s`` (first backoff, doubled per retry; default 0.5)."""

    name = "openai"

    def __init__(self, config: BackendConfig):
        import httpx

        if not config.base_url:
            raise BackendError("the openai backend needs the server's URL (--base-url http://HOST:PORT)")
        if config.max_in_flight < 1 or config.max_retries < 0:
            raise BackendError(
                f"max_in_flight must be >= 1 and max_retries >= 0, got {config.max_in_flight}, "
                f"{config.max_retries}"
            )
        self.config = config
        self.extra = dict(config.extra)
        self.root = config.base_url.rstrip("/").removesuffix("/v1")
        headers = {}
        if config.api_key_env:
            key = os.environ.get(config.api_key_env)
            if not key:
                raise BackendError(
                    f"--api-key-env {config.api_key_env}: that environment variable is not set"
                )
            headers["Authorization"] = f"Bearer {key}"
        self.backoff_s = float(self.extra.get("retry_backoff_s", 0.5))
        self.http = httpx.Client(
            timeout=httpx.Timeout(config.request_timeout_s, connect=config.connect_timeout_s),
            headers=headers,
            limits=httpx.Limits(
                max_connections=config.max_in_flight, max_keepalive_connections=config.max_in_flight
            ),
        )
        self.pool = ThreadPoolExecutor(max_workers=config.max_in_flight, thread_name_prefix="openai-backend")
        models = self._get("/v1/models").get("data") or []
        if not models:
            raise BackendError(f"{self.root}/v1/models lists no model")
        served = next((m for m in models if m.get("id") == config.model), None) if config.model else models[0]
        if served is None:
            raise BackendError(f"{self.root} serves {[m.get('id') for m in models]}, not {config.model!r}")
        self.model_name = str(served["id"])
        own = served.get("unilm_nav")
        self.rule = self._rule(served, own)
        self.grammar_field = self._grammar_field(own)

    # -- what the server is ---------------------------------------------------------------------
    def _rule(self, served: dict, own: dict | None) -> ResizeRule:
        def budget_of(lo, hi) -> PixelBudget:
            return PixelBudget(int(self.config.min_pixels or lo), int(self.config.max_pixels or hi))

        if own:
            return ResizeRule(
                own["arch"],
                budget_of(own["min_pixels"], own["max_pixels"]),
                own.get("coordinate_format"),
                bool(own.get("thinking")),
                "",
                "server",
            )
        from unilm_nav.checkpoints.registry import MODELS, entry_by_hf_id, entry_by_repo_name

        names = [str(served.get("id", "")), str(served.get("root", ""))]
        entry = next(
            (
                e
                for n in names
                if n
                for e in (MODELS.get(n), entry_by_hf_id(n), entry_by_repo_name(n.rstrip("/").split("/")[-1]))
                if e
            ),
            None,
        )
        arch = self.extra.get("arch") or (entry.arch if entry else None)
        if arch is None:
            raise BackendError(
                f"{self.root} does not say how its model resizes images and {names[0]!r} is not in our registry: pass "
                "extra arch=qwen3_vl (or qwen2_5_vl) and --min-pixels/--max-pixels as the server's processor has them"
            )
        from unilm_nav.checkpoints.registry import DEFAULT_GRAMMAR_BY_ARCH, DEFAULT_PIXELS_BY_ARCH

        pixels = (
            {"min_pixels": entry.min_pixels, "max_pixels": entry.max_pixels}
            if entry
            else DEFAULT_PIXELS_BY_ARCH[arch]
        )
        grammar = self.extra.get("grammar") or (entry.grammar if entry else DEFAULT_GRAMMAR_BY_ARCH.get(arch))
        return ResizeRule(
            arch,
            budget_of(pixels["min_pixels"], pixels["max_pixels"]),
            grammar,
            bool(entry.thinking) if entry else False,
            entry.generation_suffix if entry else "",
            "registry" if entry and not self.extra.get("arch") else "config",
        )

    def _grammar_field(self, own: dict | None) -> str:
        chosen = self.extra.get("structured_output_field")
        if chosen:
            grammar_body(chosen, "")  # refuses an unknown name
            return chosen
        if own:
            fields = own.get("grammar_fields") or GRAMMAR_FIELDS
            return next(f for f in GRAMMAR_FIELDS if f in fields)
        try:
            version = self._get("/version").get("version")
        except ServerRequestError:
            version = (
                None  # not vLLM: the current field, and the answer check catches a server that ignores it
            )
        return grammar_field_for_version(version) if version else STRUCTURED_OUTPUTS

    @property
    def coordinate_format(self) -> str | None:
        return self.rule.grammar

    @property
    def thinking(self) -> bool:
        return self.rule.thinking

    def resized_size(self, width: int, height: int) -> ImageSize:
        from ..images import resized_size

        return resized_size(width, height, self.rule.arch, self.rule.budget)

    # -- HTTP -----------------------------------------------------------------------------------
    def _get(self, path: str) -> dict:
        return self._send("GET", path, None)

    def _send(self, method: str, path: str, body: dict | None) -> dict:
        """One call with bounded retries on 429 / 5xx / lost connections; the JSON answer or a typed error."""
        import httpx

        url = self.root + path
        attempts = self.config.max_retries + 1
        for attempt in range(1, attempts + 1):
            wait = min(MAX_BACKOFF_S, self.backoff_s * 2 ** (attempt - 1)) * (1.0 + 0.25 * random.random())
            try:
                response = self.http.request(method, url, json=body)
            except httpx.HTTPError as error:
                if attempt == attempts:
                    raise ServerRequestError(url, None, f"{type(error).__name__}: {error}", attempt) from None
                time.sleep(wait)
                continue
            if response.status_code == 200:
                try:
                    return response.json()
                except ValueError:
                    raise ServerRequestError(
                        url, 200, f"not JSON: {response.text[:200]!r}", attempt
                    ) from None
            if response.status_code in RETRY_STATUSES and attempt < attempts:
                after = response.headers.get("retry-after", "")
                time.sleep(min(MAX_BACKOFF_S, float(after)) if after.replace(".", "", 1).isdigit() else wait)
                continue
            raise ServerRequestError(url, response.status_code, _error_text(response), attempt)
        raise AssertionError("unreachable")

    # -- generation -----------------------------------------------------------------------------
    def body(self, request: Request) -> tuple[dict, tuple, tuple, str | None]:
        """The chat-completions body of ``request``, its original and resized sizes, and its EBNF."""
        prepared = [prepare_image(image, self.rule.arch, self.rule.budget) for image in request.images]
        content: list[dict] = [
            {"type": "image_url", "image_url": {"url": png_data_url(np.asarray(p.image))}} for p in prepared
        ]
        content.append({"type": "text", "text": request.text})
        messages = [{"role": "system", "content": request.system}] if request.system else []
        messages.append({"role": "user", "content": content})
        sampling = request.sampling
        own_server = self.rule.source == "server"
        extra_thinking = (
            self.rule.thinking and not own_server
        )  # our server adds the budget itself, as in-process
        settings = effective_sampling(
            sampling, sampling.max_new_tokens + (sampling.thinking_budget if extra_thinking else 0)
        )
        body: dict[str, Any] = {
            "model": self.model_name,
            "messages": messages,
            "max_tokens": settings["max_new_tokens"],
            "temperature": settings["temperature"],
            "top_p": settings["top_p"],
            "top_k": settings["top_k"] or -1,
            "repetition_penalty": settings["repetition_penalty"],
            "n": 1,
            "stream": False,
        }
        if settings["seed"] is not None:
            body["seed"] = settings["seed"]
        if own_server:
            body.update(
                thinking_budget=sampling.thinking_budget, stage=request.stage, request_id=request.request_id
            )
        if (
            self.rule.generation_suffix
        ):  # text after the generation prompt, as the model's own inference sends it
            messages.append({"role": "assistant", "content": self.rule.generation_suffix})
            body.update(add_generation_prompt=False, continue_final_message=True)
        ebnf = None
        if request.grammar is not None:
            from .vllm_constraints import grammar_to_ebnf

            ebnf = grammar_to_ebnf(request.grammar)
            body.update(grammar_body(self.grammar_field, ebnf))
        return body, tuple(p.original for p in prepared), tuple(p.resized for p in prepared), ebnf

    def _one(self, request: Request) -> Generation:
        start = time.perf_counter()
        body, original, resized, ebnf = self.body(request)
        answer = self._send("POST", "/v1/chat/completions", body)
        url = self.root + "/v1/chat/completions"
        try:
            choice = answer["choices"][0]
            message = choice["message"]
            text = message.get("content") or ""
            usage = answer.get("usage") or {}
        except (KeyError, IndexError, TypeError):
            raise ServerRequestError(url, 200, f"no choices[0].message in {str(answer)[:200]}") from None
        finish = "length" if choice.get("finish_reason") == "length" else "stop"
        own = answer.get("unilm_nav") or {}
        seen = _sizes(own.get("resized_sizes"))
        if seen is not None and seen != resized:
            raise ServerRequestError(
                url,
                200,
                f"the server's model saw images at {seen}, not the {resized} sent; "
                "its resize rule differs from the one it listed in /v1/models",
            )
        if ebnf is not None and not grammar_allows(ebnf, constrained_part(text), complete=finish == "stop"):
            raise ServerRequestError(
                url,
                200,
                f"answer {text[:120]!r} breaks the grammar sent in {self.grammar_field!r}: the server did not "
                "apply it (an older vLLM takes guided_grammar: extra structured_output_field=guided_grammar)",
            )
        reasoning = message.get("reasoning_content") or message.get("reasoning") or ""
        if not reasoning and THINK_CLOSE in text:
            reasoning = text.split(THINK_CLOSE)[0].replace("<think>", "").strip()
        extra = {"reading": _reading(own["reading"])} if own.get("reading") else {}
        return Generation(
            text=text,
            prompt_tokens=int(usage.get("prompt_tokens") or 0),
            completion_tokens=int(usage.get("completion_tokens") or 0),
            original_sizes=original,
            resized_sizes=resized,
            finish_reason=finish,
            latency_s=time.perf_counter() - start,
            model_time_s=float(own.get("model_time_s") or 0.0),
            reasoning=reasoning,
            sampling=own.get("sampling") or effective_sampling(request.sampling, body["max_tokens"]),
            **extra,
        )

    def _one_alone(self, request: Request) -> Generation:
        """``_one``, with a refusal of this request alone (``REQUEST_STATUSES``) as its failed answer."""
        try:
            return self._one(request)
        except ServerRequestError as error:
            if error.status not in REQUEST_STATUSES:
                raise
            from .prompting import failed_generation

            return failed_generation(None, 0, str(error))

    def generate(self, requests: Sequence[Request]) -> list[Generation]:
        """Every request at once, at most ``max_in_flight`` in flight. A request the server refuses on
        its own merits (400/413/422: past the context, too large) fails alone with ``error`` set;
        any other failure (server down, 401, 404, 5xx after the retries) is raised."""
        return list(self.pool.map(self._one_alone, requests))

    def close(self) -> None:
        self.pool.shutdown(wait=False, cancel_futures=True)
        self.http.close()


def _reading(read: dict):
    """The server backend's ``Reading`` (a pointer head's point or view), as it sent it."""
    from ..types import Reading

    point = read.get("point")
    return Reading(
        point=tuple(float(v) for v in point) if point else None,
        view=read.get("view"),
        source=str(read.get("source", "")),
    )


def _error_text(response) -> str:
    try:
        payload = response.json()
        error = payload.get("error", payload) if isinstance(payload, dict) else payload
        message = error.get("message", error) if isinstance(error, dict) else error
        return str(message)[:300]
    except ValueError:
        return response.text[:300] or response.reason_phrase
