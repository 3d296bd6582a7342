"""In-process serving with Hugging Face transformers: CPU or GPU, batched, greedy or sampled.

Requests with equal sampling settings are batched together (left padding, one ``generate`` call per
batch); each row may carry its own output grammar. Images are resized once by ``engine.images`` and
the processor is told not to resize again. Thinking checkpoints with a constrained answer decode in
two phases: free reasoning up to ``</think>`` (capped by ``thinking_budget``), then the answer under
the grammar.
"""

from __future__ import annotations

import time
from typing import Sequence

from unilm_nav.checkpoints.registry import MODEL_CLASSES

from ..images import PixelBudget, resized_size
from ..types import Generation, ImageSize, Reading, Request, SamplingParams
from .base import Backend, BackendConfig, BackendError
from .prompting import (
    EncodedRequest,
    check_grammar,
    context_length,
    effective_sampling,
    encode_request,
    failed_generation,
    pixel_budget,
    prompt_token_count,
    stop_token_ids,
    too_long,
)

THINK_CLOSE = "</think>"


def pick_device_and_dtype(device: str, dtype: str):
    import torch

    if device == "auto":
        device = "cuda" if torch.cuda.is_available() else "cpu"
    if dtype == "auto":
        on_gpu = device.startswith("cuda")
        dtype = (
            "bfloat16" if on_gpu and torch.cuda.is_bf16_supported() else ("float16" if on_gpu else "float32")
        )
    if not hasattr(torch, dtype):
        raise BackendError(f"unknown dtype {dtype!r}; use float32, bfloat16 or float16")
    return device, getattr(torch, dtype)


class TransformersBackend(Backend):
    name = "transformers"

    def __init__(self, config: BackendConfig, grammar: str | None = None):
        import transformers
        from transformers import AutoProcessor
        from unilm_nav.checkpoints.resolve import check_preprocessor, resolve_checkpoint

        self.config = config
        self.checkpoint = resolve_checkpoint(config.model, config.allow_pickle_weights, grammar=grammar)
        self.device, self.torch_dtype = pick_device_and_dtype(config.device, config.dtype)
        path = str(self.checkpoint.path)
        check_preprocessor(self.checkpoint.path)
        check_grammar(self.checkpoint)
        self.processor = AutoProcessor.from_pretrained(
            path, local_files_only=True, trust_remote_code=config.trust_remote_code
        )
        self.tokenizer = self.processor.tokenizer
        self.tokenizer.padding_side = "left"
        model_class = getattr(transformers, MODEL_CLASSES[self.checkpoint.arch])
        self.model = self._load_verified(model_class, path)
        if config.adapter:
            from unilm_nav.engine.adapters import attach_adapter

            self.model = attach_adapter(self.model, config.adapter)
        self.model.to(self.device).eval()
        self.budget = self._pixel_budget()
        self.stop_token_ids = self._stop_token_ids()
        self.pad_token_id = (
            self.tokenizer.pad_token_id if self.tokenizer.pad_token_id is not None else self.stop_token_ids[0]
        )
        self.checkpoint_generation_config = self._neutral_generation_config()
        self.think_close_id = self.tokenizer.convert_tokens_to_ids(THINK_CLOSE)
        self._grammar_compiler = None
        self.model_time_s = 0.0

    @property
    def coordinate_format(self) -> str:
        return self.checkpoint.grammar

    @property
    def thinking(self) -> bool:
        return self.checkpoint.thinking

    def resized_size(self, width: int, height: int) -> ImageSize:
        return resized_size(width, height, self.checkpoint.arch, self.budget)

    def _pixel_budget(self) -> PixelBudget:
        return pixel_budget(self.checkpoint, self.config, self.processor)

    def _load_verified(self, model_class, path: str):
        """The model, refused by name when its files are truncated or it loads with missing or
        non-finite tensors (``checkpoints.weights_check``): transformers would fill a missing tensor
        with random init and warn only. ``BackendConfig.allow_partial`` loads it with a warning."""
        import warnings

        from unilm_nav.checkpoints.weights_check import (
            check_loaded_weights,
            check_weight_headers,
            own_load_report,
        )

        check_weight_headers(
            self.checkpoint.path, [f for f in self.checkpoint.weight_files if f.endswith(".safetensors")]
        )
        with own_load_report():
            model, loading_info = model_class.from_pretrained(
                path,
                dtype=self.torch_dtype,
                attn_implementation=self.attention_implementation(),
                local_files_only=True,
                trust_remote_code=self.config.trust_remote_code,
                use_safetensors=not self.config.allow_pickle_weights or None,
                output_loading_info=True,
            )
        report = check_loaded_weights(
            model, loading_info, self.checkpoint.path, allow_partial=self.config.allow_partial
        )
        if not report.complete:
            warnings.warn(f"allow_partial: {report.describe()}", stacklevel=3)
        return model

    # -- hooks for plug-ins built on this backend (transformers_pointer.py) ----------------------
    keeps_last_batch = False  # True: ``_generate_batch`` keeps its inputs and output ids for ``readings``

    def attention_implementation(self) -> str:
        """The attention kernel to load the model with; called once the checkpoint is resolved and
        before its weights load, so a plug-in can refuse a checkpoint early or ask for eager attention."""
        return self.config.attn_implementation

    def readings(self, requests: Sequence[Request], encoded: Sequence[EncodedRequest]) -> dict[int, Reading]:
        """``{batch row: Reading}``: what the model says besides its text, for the last batch (kept when
        ``keeps_last_batch``). The plain backend reads nothing; its answers are its text."""
        return {}

    def _neutral_generation_config(self) -> dict:
        """Replace the checkpoint's generation defaults with none, and return what they were.

        Why: ``generate`` fills every setting the call leaves at its global default from the model's
        ``generation_config.json`` (Qwen2.5-VL's ``repetition_penalty`` 1.05 would creep into greedy
        decoding); the engine states all of them itself (``prompting.effective_sampling``)."""
        from transformers import GenerationConfig

        own = self.model.generation_config.to_diff_dict()
        self.model.generation_config = GenerationConfig(
            eos_token_id=list(self.stop_token_ids), pad_token_id=self.pad_token_id
        )
        return own

    def _stop_token_ids(self) -> list[int]:
        return stop_token_ids(
            self.tokenizer, self.model.generation_config.eos_token_id, str(self.checkpoint.path)
        )

    @property
    def grammar_compiler(self):
        if self._grammar_compiler is None:
            from ..constrained import GrammarCompiler

            vocab = self.model.get_output_embeddings().weight.shape[0]
            self._grammar_compiler = GrammarCompiler(self.tokenizer, vocab, self.stop_token_ids)
        return self._grammar_compiler

    # -- prompt rendering ---------------------------------------------------------------------
    def encode(self, request: Request) -> EncodedRequest:
        return encode_request(
            self.processor, self.checkpoint.arch, self.budget, request, self.checkpoint.generation_suffix
        )

    def model_inputs(self, prompts: Sequence[str], images: Sequence):
        """Tokenize a batch (left padded) with its images, without a second resize."""
        flat = [image for row in images for image in row]
        inputs = self.processor(
            text=list(prompts), images=flat or None, padding=True, return_tensors="pt", do_resize=False
        )
        return inputs.to(self.device)

    # -- generation ---------------------------------------------------------------------------
    def _generate_batch(
        self, prompts, images, sampling: SamplingParams, grammars, max_new_tokens, extra_stop=()
    ):
        import torch
        from transformers import GenerationConfig, LogitsProcessorList

        inputs = self.model_inputs(prompts, images)
        processors = LogitsProcessorList()
        if any(g is not None for g in grammars):
            from ..constrained import BatchGrammarLogitsProcessor

            compiled = [self.grammar_compiler.compile(g) if g is not None else None for g in grammars]
            processors.append(BatchGrammarLogitsProcessor(compiled, self.grammar_compiler.vocab_size))
        settings = effective_sampling(sampling, max_new_tokens)
        generation = GenerationConfig(
            max_new_tokens=settings["max_new_tokens"],
            do_sample=settings["do_sample"],
            temperature=settings["temperature"] if settings["do_sample"] else None,
            top_p=settings["top_p"] if settings["do_sample"] else None,
            top_k=(settings["top_k"] or None) if settings["do_sample"] else None,
            repetition_penalty=settings["repetition_penalty"],
            eos_token_id=list(self.stop_token_ids) + list(extra_stop),
            pad_token_id=self.pad_token_id,
        )
        if settings["do_sample"]:
            torch.manual_seed(settings["seed"])
        start = time.perf_counter()
        output = self.model.generate(**inputs, generation_config=generation, logits_processor=processors)
        elapsed = time.perf_counter() - start
        self.model_time_s += elapsed
        prompt_len = inputs["input_ids"].shape[1]
        prompt_tokens = inputs["attention_mask"].sum(dim=1).tolist()
        rows = []
        for i in range(output.shape[0]):
            completion = output[i, prompt_len:].tolist()
            stops = set(self.stop_token_ids) | set(extra_stop)
            end = next((k + 1 for k, t in enumerate(completion) if t in stops), len(completion))
            rows.append((completion[:end], int(prompt_tokens[i])))
        if self.keeps_last_batch:
            self.last_batch = (inputs, output, prompt_len)
        return rows, elapsed

    def _decode(self, token_ids: list[int]) -> str:
        return self.tokenizer.decode(token_ids, skip_special_tokens=True)

    def _finish(self, tokens: list[int], limit: int) -> str:
        return (
            "stop"
            if tokens and tokens[-1] in self.stop_token_ids
            else ("length" if len(tokens) >= limit else "stop")
        )

    def _run_group(self, requests: Sequence[Request], encoded: Sequence[EncodedRequest]) -> list[Generation]:
        start = time.perf_counter()
        sampling = requests[0].sampling
        grammars = [r.grammar for r in requests]
        prompts = [e.prompt for e in encoded]
        images = [e.images for e in encoded]
        reasoning_tokens = [[] for _ in requests]
        first_prompt_tokens: list[int] = []
        model_time = 0.0
        two_phase = self.thinking and any(g is not None for g in grammars)
        if two_phase:
            rows, elapsed = self._generate_batch(
                prompts,
                images,
                sampling,
                [None] * len(requests),
                sampling.thinking_budget,
                [self.think_close_id],
            )
            model_time += elapsed
            first_prompt_tokens = [prompt_tokens for _, prompt_tokens in rows]
            for i, (tokens, _) in enumerate(rows):
                reasoning_tokens[i] = tokens
                thought = self._decode([t for t in tokens if t not in self.stop_token_ids])
                if THINK_CLOSE not in thought:
                    thought = thought + "\n" + THINK_CLOSE
                prompts[i] = prompts[i] + thought + "\n\n"
            budget = sampling.max_new_tokens
        else:
            budget = sampling.max_new_tokens + (sampling.thinking_budget if self.thinking else 0)
        rows, elapsed = self._generate_batch(prompts, images, sampling, grammars, budget)
        # a thinking model's answer follows a free reasoning prefix: nothing but its text is read
        tic = time.perf_counter()
        read = {} if two_phase else self.readings(requests, encoded)
        model_time += elapsed + (time.perf_counter() - tic if read else 0.0)
        latency = time.perf_counter() - start
        results = []
        for i, (tokens, prompt_tokens) in enumerate(rows):
            answer = self._decode(tokens)
            thought = prompts[i][len(encoded[i].prompt) :] if two_phase else ""
            full = thought + answer
            reasoning = full.split(THINK_CLOSE)[0] if THINK_CLOSE in full else ""
            results.append(
                Generation(
                    text=full,
                    prompt_tokens=first_prompt_tokens[i] if two_phase else prompt_tokens,
                    completion_tokens=len(tokens) + len(reasoning_tokens[i]),
                    original_sizes=encoded[i].original_sizes,
                    resized_sizes=encoded[i].resized_sizes,
                    finish_reason=self._finish(tokens, budget),
                    latency_s=latency,
                    model_time_s=model_time,
                    reasoning=reasoning.replace("<think>", "").strip(),
                    token_ids=tuple(reasoning_tokens[i] + tokens),
                    reading=read.get(i),
                    sampling=effective_sampling(sampling, budget),
                )
            )
        return results

    def generate(self, requests: Sequence[Request]) -> list[Generation]:
        """Answer every request; equal sampling settings share batches of ``max_batch_size``. A request
        that cannot be served comes back alone as a failed ``Generation`` (``error``), never costing the
        others their answers."""
        results: list[Generation | None] = [None] * len(requests)
        groups: dict[SamplingParams, list[int]] = {}
        for index, request in enumerate(requests):
            groups.setdefault(request.sampling, []).append(index)
        for indices in groups.values():
            for start in range(0, len(indices), max(1, self.config.max_batch_size)):
                chunk = indices[start : start + self.config.max_batch_size]
                for index, generation in zip(chunk, self._serve([requests[i] for i in chunk])):
                    results[index] = generation
        return results  # type: ignore[return-value]

    # -- one bad request fails alone -----------------------------------------------------------
    def _serve(self, requests: Sequence[Request]) -> list[Generation]:
        """The batch's answers: a request longer than the model's context is failed before batching
        (it would pad every row to its length), and a batch that raises is split in halves until
        the request that fails stands alone."""
        served: list[Generation | None] = [None] * len(requests)
        fitting, encoded = [], {}
        context = context_length(self.model.config)
        for i, request in enumerate(requests):
            try:
                encoded[i] = self.encode(request)
            except (ValueError, BackendError) as error:
                served[i] = failed_generation(None, 0, f"the request could not be prepared: {error}")
                continue
            tokens = prompt_token_count(self.tokenizer, self.processor.image_processor, encoded[i])
            problem = too_long(tokens, self._new_token_budget(request.sampling), context)
            if problem:
                served[i] = failed_generation(encoded[i], tokens, problem)
            else:
                fitting.append(i)
        answers = self._run_isolating([requests[i] for i in fitting], [encoded[i] for i in fitting])
        for i, generation in zip(fitting, answers):
            served[i] = generation
        return served  # type: ignore[return-value]

    def _run_isolating(
        self, requests: Sequence[Request], encoded: Sequence[EncodedRequest]
    ) -> list[Generation]:
        if not requests:
            return []
        try:
            return self._run_group(requests, encoded)
        except (RuntimeError, ValueError, BackendError) as error:  # out of memory is a RuntimeError
            self._release_cached_memory()
            if len(requests) == 1:
                return [failed_generation(encoded[0], 0, f"{type(error).__name__}: {error}")]
            half = len(requests) // 2
            return self._run_isolating(requests[:half], encoded[:half]) + self._run_isolating(
                requests[half:], encoded[half:]
            )

    def _new_token_budget(self, sampling: SamplingParams) -> int:
        """The most tokens a request may add: its answer, and a Thinking model's reasoning before it."""
        return sampling.max_new_tokens + (sampling.thinking_budget if self.thinking else 0)

    def _release_cached_memory(self) -> None:
        if str(self.device).startswith("cuda"):
            import torch

            torch.cuda.empty_cache()

    def close(self) -> None:
        self.model = None
        self.processor = None
