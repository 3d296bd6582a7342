"""The language-model loss from the supervised positions only: logits where a label is, nowhere else.

Why: ``model(**batch)`` with ``labels`` makes transformers project *every* position onto the
vocabulary, upcast those logits to fp32 and keep them, their softmax and their gradient for the
backward pass. A tuning sample is a long multi-view prompt followed by an answer of a few dozen
tokens; only the answer carries labels. At a real checkpoint's vocabulary those prompt logits are
most of a sample's memory (docs/results.md, "Tuning memory at the real vocabulary"), all of it
multiplied by zero in the loss.

Here the model runs without labels and with ``logits_to_keep`` set to a boolean ``(batch, T)`` mask of
the positions whose *next* token has a label (the causal shift transformers applies): its forward
gathers the final hidden states at those positions before the LM head, so logits are ``(N, vocab)``
for the ``N`` supervised tokens of the batch. The loss is the mean cross-entropy over those ``N``
tokens in fp32, which is what ``ForCausalLMLoss`` computes (mean over labels != -100), so loss and
gradients equal the full computation's up to float rounding (``tests/finetune/test_supervised_loss.py``).

It goes through the model's own top-level ``forward`` (not ``model.model`` plus ``lm_head``) so that
every wrapper keeps working unchanged: peft's ``PeftModel`` forwards ``logits_to_keep``, DDP and
FSDP unshard and hook the root module's forward as usual, and ``output_attentions`` (for an auxiliary
loss on attention, ``finetune.aux_loss``) still returns the attention weights.

Not chosen: Liger-Kernel's fused linear cross-entropy (chunked head + loss in Triton). It would save
the ``N x vocab`` logits too, but with ``N`` only the answers' tokens those are small beside the rest
of a step, and Liger needs Triton on a GPU: it does not run on the CPU this kit trains and tests on
(docs/results.md, "Tuning memory at the real vocabulary").
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

IGNORE_INDEX = -100


@dataclass(frozen=True)
class SupervisedPositions:
    """Where the loss looks: ``keep`` ``(batch, T)`` bool, True at a position whose next token has a
    label; ``targets`` ``(N,)`` those next tokens, in ``keep``'s row-major order (the order in which
    ``hidden_states[keep]`` returns the positions)."""

    keep: Any
    targets: Any

    @property
    def count(self) -> int:
        return int(self.targets.numel())


def supervised_positions(labels) -> SupervisedPositions:
    """The shifted supervision of ``labels`` ``(batch, T)``: position ``t`` predicts token ``t + 1``."""
    import torch

    following = labels[:, 1:]
    labelled = following != IGNORE_INDEX
    keep = torch.zeros_like(labels, dtype=torch.bool)
    keep[:, :-1] = labelled
    return SupervisedPositions(keep=keep, targets=following[labelled])


def language_model_loss(model, batch: dict, logits: str = "supervised", **kwargs):
    """``(output, loss)`` with the LM head where ``logits`` says (``LoopConfig.loss_logits``):
    ``"supervised"`` (``supervised_forward``) or ``"all"`` (transformers' ``labels=`` loss, the reference)."""
    if logits == "all":
        output = model(**batch, **kwargs)
        return output, output.loss
    return supervised_forward(model, batch, **kwargs)


def supervised_forward(model, batch: dict, **kwargs):
    """``(output, loss)``: run ``model`` on ``batch`` (which holds ``labels``) with logits only at the
    supervised positions, and the mean next-token cross-entropy there.

    ``output.logits`` is ``(N, vocab)`` (one row per supervised token, batch-major), not
    ``(batch, T, vocab)``; the other fields (``attentions`` with ``output_attentions=True``) are as
    usual. ``kwargs`` go to the model's forward. A batch without any label gives a NaN loss, as
    transformers' mean over no tokens does.
    """
    import torch

    inputs = {k: v for k, v in batch.items() if k != "labels"}
    positions = supervised_positions(batch["labels"])
    output = model(**inputs, logits_to_keep=positions.keep, **kwargs)
    logits = output.logits
    if logits.dim() != 2 or logits.shape[0] != positions.count:
        raise RuntimeError(
            f"{type(model).__name__}.forward ignored the boolean logits_to_keep mask: logits of shape "
            f"{tuple(logits.shape)} for {positions.count} supervised positions (it needs a "
            "transformers release whose slice_logits_to_keep takes a (batch, T) bool mask)"
        )
    targets = positions.targets.to(logits.device)
    loss = torch.nn.functional.cross_entropy(
        logits.float(), targets, ignore_index=IGNORE_INDEX, reduction="mean"
    )
    return output, loss
