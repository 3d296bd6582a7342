"""In-process serving with vLLM (``vllm.LLM``): the same requests, prompts and pixels as transformers.

Why it is built this way:
- **Same pixels.** Images are resized once by ``engine.images`` (the architecture's factor, the
  pixel budget) and the resized PIL images go to vLLM; its Qwen-VL processor is given the same
  budget (``mm_processor_kwargs`` size), so its own smart-resize leaves on-grid images as they are
  and memory profiling assumes our largest image, not the processor's 16-megapixel default.
- **Same prompt.** The checkpoint's chat template is rendered with the Hugging Face processor, as the
  transformers backend renders it, and vLLM gets the text; answers are decoded from token ids with
  the same tokenizer, so equal tokens give equal text.
- **Same constraints.** Grammars go to vLLM as the EBNF our transformers backend compiles
  (``vllm_constraints``), and every constrained answer is replayed through xgrammar afterwards.
- **One batch.** All requests of a ``generate`` call go to one ``LLM.generate`` (per-request
  sampling and grammars; vLLM schedules them); Thinking checkpoints with a constrained answer take
  two calls: reasoning up to ``</think>`` capped by ``thinking_budget``, then the constrained answer.

vLLM is imported inside ``__init__`` only, so ``import unilm_nav.engine`` never imports it.
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from pathlib import Path

from ..images import PixelBudget, resized_size
from ..types import Generation, ImageSize, Request
from .base import Backend, BackendConfig, BackendError
from .prompting import (
    EncodedRequest,
    check_grammar,
    effective_sampling,
    encode_request,
    failed_generation,
    pixel_budget,
    prompt_token_count,
    stop_token_ids,
    too_long,
)
from .vllm_options import backend_options, check_llm_kwargs, default_llm_kwargs

THINK_CLOSE = "</think>"


class VLLMBackend(Backend):
    name = "vllm"

    def __init__(self, config: BackendConfig, grammar: str | None = None):
        from transformers import AutoProcessor
        from unilm_nav.checkpoints.resolve import check_preprocessor, resolve_checkpoint

        from .transformers_backend import pick_device_and_dtype
        from .vllm_compat import detect_api

        self.api = detect_api()  # raises a BackendError that says how to install vLLM
        self.config = config
        self.checkpoint = resolve_checkpoint(config.model, config.allow_pickle_weights, grammar=grammar)
        path = str(self.checkpoint.path)
        check_preprocessor(self.checkpoint.path)
        check_grammar(self.checkpoint)
        own, overrides = backend_options(config)
        self._check_weights(own["weights_check"])
        self.processor = AutoProcessor.from_pretrained(
            path, local_files_only=True, trust_remote_code=config.trust_remote_code
        )
        self.tokenizer = self.processor.tokenizer
        self.budget = self._pixel_budget()
        self.stop_token_ids = self._stop_token_ids(path)
        self.think_close_id = self.tokenizer.convert_tokens_to_ids(THINK_CLOSE)
        self.device, torch_dtype = pick_device_and_dtype(config.device, config.dtype)
        self.max_images = int(own["max_images"])
        kwargs = default_llm_kwargs(self.device.startswith("cuda"), config.max_batch_size)
        kwargs.update(
            model=path,
            tokenizer=path,
            dtype=str(torch_dtype).removeprefix("torch."),
            trust_remote_code=config.trust_remote_code,
            limit_mm_per_prompt={"image": self.max_images, "video": 0},
            mm_processor_kwargs={
                "size": {"shortest_edge": self.budget.min_pixels, "longest_edge": self.budget.max_pixels}
            },
            **self.api.constraint_llm_kwargs(),
        )
        if "generation_config" in self.api.llm_kwargs:
            # vLLM's own defaults, not the checkpoint's generation_config.json: every setting comes
            # from prompting.effective_sampling, as in the transformers backend.
            kwargs["generation_config"] = "vllm"
        self.lora_request = None
        if config.adapter:
            kwargs.update(self._lora_kwargs(config.adapter))
        kwargs.update(overrides)
        check_llm_kwargs(kwargs, self.api.llm_kwargs)
        self.llm_kwargs = kwargs
        from vllm import LLM

        self.llm = LLM(**kwargs)
        self._checker = None
        self.model_time_s = 0.0

    # -- set-up ---------------------------------------------------------------------------------
    def _check_weights(self, mode: str) -> None:
        """Refuse a broken checkpoint by name before vLLM's engine starts (vLLM's loader would load a
        file of NaNs, or a model missing tensors, and answer garbage). ``"full"`` (the default) reads
        every tensor once, as ``unilm-nav tune`` does: missing tensors (against the index) and
        non-finite values are named, ``allow_partial`` lets them through with a warning; it costs one
        read of the weights, which also warms the page cache vLLM's own load then reads from.
        ``"headers"`` (``extra weights_check=headers``, for a large model on a trusted disk) opens
        each file's header only: a truncated download is still named."""
        import warnings

        from unilm_nav.checkpoints.weights_check import check_weight_files, check_weight_headers

        files = [f for f in self.checkpoint.weight_files if f.endswith(".safetensors")]
        if not files:  # pickle weights the user allowed (--allow-pickle-weights): nothing to open safely
            return
        if mode == "headers":
            check_weight_headers(self.checkpoint.path, files)
            return
        report = check_weight_files(self.checkpoint.path, files, allow_partial=self.config.allow_partial)
        if report.missing or report.non_finite:
            warnings.warn(f"allow_partial: {report.describe()}", stacklevel=3)

    @property
    def coordinate_format(self) -> str:
        return self.checkpoint.grammar

    @property
    def thinking(self) -> bool:
        return self.checkpoint.thinking

    def resized_size(self, width: int, height: int) -> ImageSize:
        return resized_size(width, height, self.checkpoint.arch, self.budget)

    def _pixel_budget(self) -> PixelBudget:
        """The transformers backend's rule (``prompting.pixel_budget``)."""
        return pixel_budget(self.checkpoint, self.config, self.processor)

    def _stop_token_ids(self, path: str) -> list[int]:
        """``<|im_end|>`` first, then generation_config.json's end-of-sequence ids (as transformers)."""
        from transformers import GenerationConfig

        try:
            ids = GenerationConfig.from_pretrained(path, local_files_only=True).eos_token_id
        except OSError:
            ids = json.loads((Path(path) / "config.json").read_text()).get("eos_token_id")
        return stop_token_ids(self.tokenizer, ids, path)

    def _lora_kwargs(self, adapter: str) -> dict:
        from vllm.lora.request import LoRARequest

        from .vllm_lora import check_servable, inspect_adapter, lora_rank_slot

        info = inspect_adapter(adapter)
        vision = info.touches_vision and self.api.vision_lora_supported(self.checkpoint.arch)
        check_servable(info, vision_lora_supported=vision)
        self.lora_request = LoRARequest("adapter", 1, str(info.path.resolve()))
        kwargs = {
            "enable_lora": True,
            "max_lora_rank": lora_rank_slot(info.rank, self.api.lora_ranks),
            "max_loras": 1,
        }
        if vision:
            kwargs["enable_tower_connector_lora"] = True
        return kwargs

    @property
    def checker(self):
        if self._checker is None:
            from .vllm_constraints import ConstraintChecker

            config = json.loads((self.checkpoint.path / "config.json").read_text())
            vocab = int(config.get("text_config", config).get("vocab_size") or len(self.tokenizer))
            self._checker = ConstraintChecker(self.tokenizer, vocab, self.stop_token_ids)
        return self._checker

    # -- prompt rendering (as TransformersBackend.encode) ----------------------------------------
    def encode(self, request: Request) -> EncodedRequest:
        return encode_request(
            self.processor, self.checkpoint.arch, self.budget, request, self.checkpoint.generation_suffix
        )

    def _prompt(self, text: str, images: tuple) -> dict:
        return {"prompt": text, "multi_modal_data": {"image": list(images)}} if images else {"prompt": text}

    # -- generation -------------------------------------------------------------------------------
    def _sampling(
        self, request: Request, max_tokens: int, extra_stop: Sequence[int] = (), ebnf: str | None = None
    ):
        from vllm import SamplingParams

        settings = effective_sampling(request.sampling, max_tokens)
        constraint = self.api.constraint_sampling_kwargs(ebnf) if ebnf is not None else {}
        return SamplingParams(
            temperature=settings["temperature"],
            top_p=settings["top_p"],
            top_k=settings["top_k"] or -1,
            repetition_penalty=settings["repetition_penalty"],
            seed=settings["seed"],
            max_tokens=settings["max_new_tokens"],
            stop_token_ids=list(self.stop_token_ids) + list(extra_stop),
            **constraint,
        )

    def _run(self, prompts: list[dict], params: list) -> list[tuple[list[int], int, str]]:
        """One ``LLM.generate``: per prompt (tokens up to and including a stop token, prompt length, finish)."""
        start = time.perf_counter()
        try:
            outputs = self.llm.generate(prompts, params, use_tqdm=False, lora_request=self.lora_request)
        except ValueError as error:  # prompt too long, too many images, ...: say which knob to turn
            raise BackendError(
                f"vLLM rejected a request: {error} (extra: max_model_len, max_images)"
            ) from error
        self.model_time_s += time.perf_counter() - start
        rows = []
        for output, param in zip(outputs, params):
            completion = output.outputs[0]
            tokens = list(completion.token_ids)
            stops = set(param.stop_token_ids or ()) | set(self.stop_token_ids)
            if completion.finish_reason not in ("stop", "length"):
                raise BackendError(f"vLLM ended a request with finish_reason={completion.finish_reason!r}")
            stopped_on = completion.stop_reason if completion.finish_reason == "stop" else None
            if isinstance(stopped_on, int) and (not tokens or tokens[-1] != stopped_on):
                tokens.append(stopped_on)  # keep the stop token, as transformers' output does
            end = next((k + 1 for k, t in enumerate(tokens) if t in stops), len(tokens))
            rows.append((tokens[:end], len(output.prompt_token_ids), completion.finish_reason))
        return rows

    def _decode(self, token_ids: Sequence[int]) -> str:
        return self.tokenizer.decode(list(token_ids), skip_special_tokens=True)

    def generate(self, requests: Sequence[Request]) -> list[Generation]:
        """Answer every request in one vLLM batch (two for Thinking checkpoints with a grammar). A
        request with too many images or too long for ``max_model_len`` fails alone before the batch
        (vLLM would refuse the whole batch for it), and a batch vLLM refuses is split in halves until
        the request it refuses stands alone (``Generation.error``)."""
        served: list[Generation | None] = [None] * len(requests)
        fitting, encoded = [], {}
        context = getattr(
            getattr(getattr(self.llm, "llm_engine", None), "model_config", None), "max_model_len", None
        )
        for index, request in enumerate(requests):
            if len(request.images) > self.max_images:
                served[index] = failed_generation(
                    None,
                    0,
                    f"{len(request.images)} images; this backend was started for at "
                    f"most {self.max_images} (extra max_images)",
                )
                continue
            encoded[index] = self.encode(request)
            tokens = prompt_token_count(self.tokenizer, self.processor.image_processor, encoded[index])
            budget = request.sampling.max_new_tokens + (
                request.sampling.thinking_budget if self.thinking else 0
            )
            problem = too_long(tokens, budget, context, "max_model_len")
            if problem:
                served[index] = failed_generation(encoded[index], tokens, problem)
            else:
                fitting.append(index)
        for index, generation in zip(
            fitting, self._isolating([requests[i] for i in fitting], [encoded[i] for i in fitting])
        ):
            served[index] = generation
        return served  # type: ignore[return-value]

    def _isolating(self, requests: Sequence[Request], encoded: Sequence[EncodedRequest]) -> list[Generation]:
        if not requests:
            return []
        try:
            return self._generate_batch(requests, encoded)
        except BackendError as error:
            if len(requests) == 1:
                return [failed_generation(encoded[0], 0, str(error))]
            half = len(requests) // 2
            return self._isolating(requests[:half], encoded[:half]) + self._isolating(
                requests[half:], encoded[half:]
            )

    def _generate_batch(
        self, requests: Sequence[Request], encoded: Sequence[EncodedRequest]
    ) -> list[Generation]:
        start = time.perf_counter()
        model_time_before = self.model_time_s
        prompts = [e.prompt for e in encoded]
        two_phase = [self.thinking and r.grammar is not None for r in requests]
        reasoning = [[] for _ in requests]
        first_prompt_tokens = [0] * len(requests)  # two-phase rows report the original prompt's length
        thinking_rows = [i for i, flag in enumerate(two_phase) if flag]
        if thinking_rows:
            params = [
                self._sampling(requests[i], requests[i].sampling.thinking_budget, [self.think_close_id])
                for i in thinking_rows
            ]
            rows = self._run([self._prompt(prompts[i], encoded[i].images) for i in thinking_rows], params)
            for i, (tokens, prompt_tokens, _) in zip(thinking_rows, rows):
                reasoning[i], first_prompt_tokens[i] = tokens, prompt_tokens
                thought = self._decode([t for t in tokens if t not in self.stop_token_ids])
                if THINK_CLOSE not in thought:
                    thought = thought + "\n" + THINK_CLOSE
                prompts[i] = prompts[i] + thought + "\n\n"
        budgets = [
            r.sampling.max_new_tokens + (r.sampling.thinking_budget if self.thinking and not two else 0)
            for r, two in zip(requests, two_phase)
        ]
        ebnf = [None] * len(requests)
        if any(r.grammar is not None for r in requests):
            from .vllm_constraints import grammar_to_ebnf

            ebnf = [grammar_to_ebnf(r.grammar) if r.grammar is not None else None for r in requests]
        params = [self._sampling(r, b, ebnf=g) for r, b, g in zip(requests, budgets, ebnf)]
        rows = self._run([self._prompt(p, e.images) for p, e in zip(prompts, encoded)], params)
        latency = time.perf_counter() - start
        model_time = self.model_time_s - model_time_before
        results = []
        for i, (tokens, prompt_tokens, finish) in enumerate(rows):
            if ebnf[i] is not None:
                self.checker.check(
                    ebnf[i], tokens, finished=finish == "stop", where=f"request {i} ({requests[i].stage})"
                )
            thought = prompts[i][len(encoded[i].prompt) :] if two_phase[i] else ""
            full = thought + self._decode(tokens)
            think = full.split(THINK_CLOSE)[0] if THINK_CLOSE in full else ""
            results.append(
                Generation(
                    text=full,
                    prompt_tokens=first_prompt_tokens[i] if two_phase[i] else prompt_tokens,
                    completion_tokens=len(tokens) + len(reasoning[i]),
                    original_sizes=encoded[i].original_sizes,
                    resized_sizes=encoded[i].resized_sizes,
                    finish_reason="length" if finish == "length" else "stop",
                    latency_s=latency,
                    model_time_s=model_time,
                    reasoning=think.replace("<think>", "").strip(),
                    token_ids=tuple(reasoning[i] + tokens),
                    sampling=effective_sampling(requests[i].sampling, budgets[i]),
                )
            )
        return results

    def close(self) -> None:
        """Stop vLLM's engine processes now rather than at interpreter exit."""
        llm, self.llm = getattr(self, "llm", None), None
        core = getattr(getattr(llm, "llm_engine", None), "engine_core", None)
        if core is not None and hasattr(core, "shutdown"):
            core.shutdown()
