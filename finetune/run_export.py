"""The end of a finished run: its export folder, the run record beside it, and the model card.

``OUT/adapter`` (LoRA) or ``OUT/model`` (full tuning) gets the weights (``export``), ``tune_config.json``
(the run record: resolved config, base, steps, samples, val set, the last and best evaluation),
``data_manifest.json`` and ``README.md`` filled from those two (``model_cards``). Kept out of
``train`` so the loop reads as a loop.
"""

from __future__ import annotations

from pathlib import Path

from .aux_loss import model_metadata
from .export import base_facts, save_adapter, write_card, write_checkpoint_dir, write_run_files


def _model_metadata(cfg, checkpoint) -> dict:
    """What the auxiliary losses add to ``unilm_nav.json`` (``AuxiliaryLoss.model_metadata``), over the
    base's ``pointer_head`` if it names one. Why the base's: the engine's pointer readout reads the head
    a checkpoint names, and a run without the loss that trained it (a base-pose drill, say) would
    otherwise drop it, so ``--backend transformers-pointer`` would refuse the result."""
    from unilm_nav.engine.backends.pointer_readout import pointer_head_in

    try:
        inherited = pointer_head_in(checkpoint.path)
    except ValueError:  # a base file that is not JSON: the run's export must not be lost over a note
        inherited = None
    kept = {"pointer_head": {"layer": inherited.layer, "head": inherited.head}} if inherited else {}
    return {**kept, **model_metadata(cfg.aux_losses)}


def _evaluation_record(evals: list) -> dict:
    """The val losses a run record (and so a model card) carries: the last and the best evaluation."""
    losses = [(step, m["eval_loss"]) for step, m in evals if m.get("eval_loss") is not None]
    if not losses:
        return {}
    best, final = min(losses, key=lambda pair: pair[1]), losses[-1]
    return {
        "final_eval_loss": final[1],
        "final_eval_step": final[0],
        "best_eval_loss": best[1],
        "best_eval_step": best[0],
        "answer_accuracy": evals[-1][1].get("answer_accuracy"),
    }


def export_run(cfg, accelerator, model, checkpoint, processor, data, progress, total_steps: int) -> Path:
    """Write ``OUT/adapter`` (LoRA) or ``OUT/model`` (full) with the run record, the data manifest and
    the card; every process joins (the state dict is gathered), the main one writes."""
    state = accelerator.get_state_dict(model)  # every process: gathers FSDP / ZeRO-3 shards
    folder = Path(cfg.out) / ("adapter" if cfg.adapter.method == "lora" else "model")
    if accelerator.is_main_process:
        unwrapped = accelerator.unwrap_model(model)
        if cfg.adapter.method == "lora":
            save_adapter(unwrapped, folder, state_dict=state)
        else:
            extra = {
                "tuned_from": {
                    "base": str(checkpoint.path),
                    "base_registry_name": checkpoint.entry.name if checkpoint.entry else None,
                    "method": "full",
                },
                **_model_metadata(cfg, checkpoint),
            }
            write_checkpoint_dir(unwrapped, processor, checkpoint, folder, extra, state_dict=state)
        record = {
            "tune": cfg.to_dict(),
            **base_facts(checkpoint),
            "arch": checkpoint.arch,
            "grammar": checkpoint.grammar,
            "step": progress.step,
            "total_steps": total_steps,
            "samples_seen": progress.samples_seen,
            "val": data.val_source,
            "evaluation": _evaluation_record(progress.evals),
            "model_metadata": model_metadata(cfg.aux_losses),  # a merge writes it into unilm_nav.json
        }
        write_run_files(folder, record, data.manifest)
        write_card(folder)  # replaces peft's unfilled template (finetune.model_cards)
    accelerator.wait_for_everyone()
    return folder
