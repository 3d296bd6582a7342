"""A small byte-level BPE tokenizer trained locally, with Qwen's pre-tokenizer and special tokens.

Real Qwen vocabularies cannot be downloaded here, so tiny checkpoints carry a tokenizer of our own
that behaves like Qwen's where the engine depends on it: the same byte-level BPE with single-digit
splitting (coordinates tokenize digit by digit, as in Qwen), the same special tokens as *added*
tokens (``<think>``/``</think>`` and ``<tool_call>`` are not "special", so decoding keeps them), and
the ``Qwen2Tokenizer`` class so ``AutoTokenizer`` loads it as it loads a real checkpoint.
"""

from __future__ import annotations

import itertools
import json

from tokenizers import Regex, Tokenizer, decoders, models, normalizers, pre_tokenizers, trainers

# Qwen2.5-VL / Qwen3-VL special tokens, in their real order. The first group is special (skipped
# when decoding with skip_special_tokens); the second is added but not special, as in Qwen3.
SPECIAL_TOKENS = (
    "<|endoftext|>",
    "<|im_start|>",
    "<|im_end|>",
    "<|object_ref_start|>",
    "<|object_ref_end|>",
    "<|box_start|>",
    "<|box_end|>",
    "<|quad_start|>",
    "<|quad_end|>",
    "<|vision_start|>",
    "<|vision_end|>",
    "<|vision_pad|>",
    "<|image_pad|>",
    "<|video_pad|>",
)
ADDED_TOKENS = (
    "<tool_call>",
    "</tool_call>",
    "<|fim_prefix|>",
    "<|fim_middle|>",
    "<|fim_suffix|>",
    "<|fim_pad|>",
    "<|repo_name|>",
    "<|file_sep|>",
    "<tool_response>",
    "</tool_response>",
    "<think>",
    "</think>",
)
QWEN_PRETOKENIZE_REGEX = r"""(?i:'s|'t|'re|'ve|'m|'ll|'d)|[^\r\n\p{L}\p{N}]?\p{L}+|\p{N}| ?[^\s\p{L}\p{N}]+[\r\n]*|\s*[\r\n]+|\s+(?!\S)|\s+"""  # noqa: E501 - verbatim

_WORDS = (
    "the a an of to in on at for with from and or not is are be this that it its you your robot "
    "image images view views picture point points pixel coordinate coordinates object objects target "
    "receptacle table counter shelf cabinet sofa bed chair stool bin floor wall room kitchen living "
    "cup mug bottle can bowl plate cake box book apple orange banana toy remote phone vase jar sponge "
    "monitor lamp teapot cereal tin pick place grasp graspable put release surface top free flat "
    "stable safe interior edge edges corner left right front behind near far above below between "
    "visible clearly occluded blocked obstacle clutter approach reach reachable arm lift gripper base "
    "pose heading theta forward sideways meters metres radians degrees frame camera depth height "
    "width answer json only exactly one choose select return output format best guess task "
    "instruction step think reasoning because therefore first then so navigation last mile mobile "
    "manipulator move turn face facing distance maximum minimum percent red dot marked label id"
)


def _training_corpus() -> list[str]:
    """Text in the shape of our prompts and answers: words, JSON, tuples and numbers."""
    words = _WORDS.split()
    lines = [" ".join(words[i : i + 12]) for i in range(0, len(words), 12)]
    lines += [w.capitalize() + "." for w in words]
    for x, y in itertools.islice(zip(range(0, 1001, 37), range(1000, -1, -29)), 40):
        lines.append(f'```json\n[{{"point_2d": [{x}, {y}], "label": "cup"}}]\n```')
        lines.append(f'[{{"bbox_2d": [{x}, {y}, {x + 50}, {y + 40}], "label": "table"}}]')
        lines.append(f"[({x}, {y})]")
        lines.append(f'{{"u": 0.{x:03d}, "v": 0.{y:03d}}}')
        lines.append(f'{{"ID": {x % 5}}}')
        lines.append(
            f'{{"x": {x / 1000:.3f}, "y": -{y / 1000:.3f}, "theta": 1.571, "arm_reach": 0.4, "arm_lift": 0.8}}'
        )
    return lines * 4


def train_tiny_tokenizer(vocab_size: int = 2048):
    """Train the BPE and wrap it as a ``Qwen2Tokenizer`` with the real special tokens."""
    from transformers import AddedToken, Qwen2Tokenizer

    bpe = Tokenizer(models.BPE(unk_token=None, fuse_unk=False, byte_fallback=False))
    bpe.normalizer = normalizers.NFC()
    bpe.pre_tokenizer = pre_tokenizers.Sequence(
        [
            pre_tokenizers.Split(Regex(QWEN_PRETOKENIZE_REGEX), behavior="isolated", invert=False),
            pre_tokenizers.ByteLevel(add_prefix_space=False, use_regex=False),
        ]
    )
    bpe.decoder = decoders.ByteLevel()
    trainer = trainers.BpeTrainer(
        vocab_size=vocab_size,
        min_frequency=2,
        show_progress=False,
        initial_alphabet=pre_tokenizers.ByteLevel.alphabet(),
        special_tokens=[],
    )
    bpe.train_from_iterator(_training_corpus(), trainer=trainer)
    vocab = bpe.get_vocab()
    merges = [
        tuple(m.split(" ")) if isinstance(m, str) else tuple(m)
        for m in json.loads(bpe.to_str())["model"]["merges"]
    ]
    tokenizer = Qwen2Tokenizer(
        vocab=vocab,
        merges=merges,
        unk_token=None,
        eos_token="<|im_end|>",
        pad_token="<|endoftext|>",
        errors="replace",
    )
    tokenizer.add_tokens(
        [AddedToken(t, special=True, normalized=False) for t in SPECIAL_TOKENS], special_tokens=True
    )
    tokenizer.add_tokens([AddedToken(t, special=False, normalized=False) for t in ADDED_TOKENS])
    return tokenizer
