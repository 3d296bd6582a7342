"""Tuning kit: LoRA / full fine-tuning of the engine's backends on data_gen supervision records.

Start at ``train.run`` (the loop) and ``samples`` (how a record becomes a sample); the file map and
the commands are in ``docs/finetune.md``.
"""
