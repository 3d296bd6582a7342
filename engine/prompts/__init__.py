"""Prompts for every pipeline stage: pure functions, versioned, imported verbatim by data_gen and finetune.

``PROMPT_VERSION`` changes whenever any text changes, so a dataset or adapter records which prompts
it was made with. Answer-format sentences come from the format itself (``AnswerFormat.instruction``)
so that the prompt asks for exactly what the parser reads.
"""

from .stages import (
    PROMPT_VERSION,
    affordance_prompt,
    base_pose_prompt,
    floor_point_prompt,
    format_reminder,
    merged_view_affordance_prompt,
    pose_feedback,
    view_selection_prompt,
)

__all__ = [
    "PROMPT_VERSION",
    "affordance_prompt",
    "base_pose_prompt",
    "floor_point_prompt",
    "format_reminder",
    "merged_view_affordance_prompt",
    "pose_feedback",
    "view_selection_prompt",
]
