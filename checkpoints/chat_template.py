"""The Qwen-style chat template our tiny checkpoints ship (and the reference for real ones).

It follows the Qwen3-VL template's behaviour that matters to us: several images per user turn,
each rendered as ``<|vision_start|><|image_pad|><|vision_end|>``, an optional ``Picture k:`` label
(``add_vision_id``), ``<|im_start|>role ... <|im_end|>`` turns, and for Thinking checkpoints a
generation prefix that opens ``<think>`` (the model writes the reasoning and closes it itself).
Real checkpoints keep their own template; the engine only relies on these behaviours.
"""

from __future__ import annotations

_TEMPLATE = r"""{%- set image_count = namespace(value=0) -%}
{%- for message in messages -%}
{{- '<|im_start|>' + message['role'] + '\n' -}}
{%- if message['content'] is string -%}
{{- message['content'] -}}
{%- else -%}
{%- for item in message['content'] -%}
{%- if item['type'] == 'image' or 'image' in item -%}
{%- set image_count.value = image_count.value + 1 -%}
{%- if add_vision_id -%}{{- 'Picture ' ~ image_count.value ~ ': ' -}}{%- endif -%}
{{- '<|vision_start|><|image_pad|><|vision_end|>' -}}
{%- elif item['type'] == 'text' -%}
{{- item['text'] -}}
{%- endif -%}
{%- endfor -%}
{%- endif -%}
{{- '<|im_end|>\n' -}}
{%- endfor -%}
{%- if add_generation_prompt -%}
{{- '<|im_start|>assistant\n' -}}
{%- if THINKING_PREFIX -%}{{- '<think>\n' -}}{%- endif -%}
{%- endif -%}"""


def qwen_chat_template(thinking: bool) -> str:
    """The Jinja chat template; ``thinking`` makes the generation prompt open a ``<think>`` block."""
    return _TEMPLATE.replace("THINKING_PREFIX", "true" if thinking else "false")
