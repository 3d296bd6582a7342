"""The engine's transformers backend around a model and processor we already hold.

Training must see exactly what inference sees: the same chat template and generation prefix, the
same single resize (``engine.images``) inside the same pixel budget, the same processor call with
``do_resize=False``. Rather than re-implement that, ``EngineView`` *is* a ``TransformersBackend``
whose constructor skips loading: ``encode``/``model_inputs`` build training samples, and
``generate`` (the engine's batching, stop tokens and decoding) measures point accuracy on the model
being trained. Unlike the backend's own constructor it leaves autograd switched on.
"""

from __future__ import annotations

from unilm_nav.checkpoints.registry import MODEL_CLASSES
from unilm_nav.engine.backends.base import BackendConfig
from unilm_nav.engine.backends.transformers_backend import THINK_CLOSE, TransformersBackend


class EngineView(TransformersBackend):
    """A ``TransformersBackend`` over ``processor`` (and optionally ``model``), built without loading.

    ``checkpoint`` is a ``ResolvedCheckpoint``; ``config`` carries the pixel-budget overrides the
    engine would get (none by default, so training uses the budget serving uses).
    """

    def __init__(
        self, checkpoint, processor, model=None, device: str = "cpu", config: BackendConfig | None = None
    ):
        self.config = config or BackendConfig(model=str(checkpoint.path), device=device)
        self.checkpoint = checkpoint
        self.device = device
        self.processor = processor
        self.tokenizer = processor.tokenizer
        self.tokenizer.padding_side = "left"
        self.model = model
        self.budget = self._pixel_budget()
        self.think_close_id = self.tokenizer.convert_tokens_to_ids(THINK_CLOSE)
        self._grammar_compiler = None
        self.model_time_s = 0.0
        if model is not None:
            self.stop_token_ids = self._stop_token_ids()
            pad = self.tokenizer.pad_token_id
            self.pad_token_id = pad if pad is not None else self.stop_token_ids[0]

    def close(self) -> None:
        """Drop references only: the model belongs to the training loop."""
        self.model = None


def model_class_for(arch: str):
    """The transformers class the engine loads for ``arch`` (so adapter keys carry ``language_model``)."""
    import transformers

    return getattr(transformers, MODEL_CLASSES[arch])


def load_processor(checkpoint):
    from transformers import AutoProcessor

    return AutoProcessor.from_pretrained(str(checkpoint.path), local_files_only=True)
