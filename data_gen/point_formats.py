"""Which engine grammar an affordance answer is written in, and the image geometry it needs.

The CLI speaks four names (``--format``): ``qwen3-vl`` (Qwen3-VL's JSON, 0-1000), ``robobrain2.5``
(tuples, 0-1000), ``normalized`` (the paper's ``{"u", "v"}``) and ``pixels`` (absolute pixels of the
image the vision encoder saw: Qwen2.5-VL's JSON, ``qwen2.5-vl``). Any engine grounding grammar name
(``robobrain2.0`` too) is accepted as is. Absolute-pixel grammars need the resized size: it comes
from ``engine.images.resized_size`` with the architecture and default pixel budget of the first
checkpoint registry entry speaking that grammar, exactly what a backend serving it would use.
"""

from __future__ import annotations

from unilm_nav.engine.formats import ImageGeometry, UnknownFormatError, get_format
from unilm_nav.engine.formats.conventions import CoordinateConvention

CLI_FORMATS = {
    "qwen3-vl": "qwen3-vl",
    "robobrain2.5": "robobrain2.5",
    "normalized": "normalized",
    "pixels": "qwen2.5-vl",
}


def grammar_of(name: str) -> str:
    """The engine grammar for a CLI format name or grammar name; a typo lists the valid names."""
    if name in CLI_FORMATS:
        return CLI_FORMATS[name]
    try:
        fmt = get_format(name)
    except UnknownFormatError:
        fmt = None
    if fmt is None or fmt.kind != "grounding":
        from unilm_nav.registry import nearest

        valid = sorted(CLI_FORMATS) + ["qwen2.5-vl", "robobrain2.0"]
        close = nearest(name, valid)
        hint = f" Did you mean {close!r}?" if close else ""
        raise ValueError(f"unknown point format {name!r}; valid: {', '.join(valid)}.{hint}")
    return fmt.name


def model_entry_for(grammar: str):
    """The first checkpoint registry entry that answers in ``grammar`` (its arch and pixel budget)."""
    from unilm_nav.checkpoints.registry import MODELS

    for entry in MODELS.values():
        if entry.grammar == grammar:
            return entry
    raise KeyError(f"no checkpoint registry entry speaks {grammar!r}")


def image_geometry(grammar: str, width: int, height: int) -> ImageGeometry:
    """``ImageGeometry`` for a ``width`` x ``height`` image answered in ``grammar``."""
    if get_format(grammar).convention is not CoordinateConvention.ABSOLUTE_RESIZED:
        return ImageGeometry(width, height)
    from unilm_nav.engine.images import PixelBudget, resized_size

    entry = model_entry_for(grammar)
    size = resized_size(width, height, entry.arch, PixelBudget(entry.min_pixels, entry.max_pixels))
    return ImageGeometry(width, height, size.width, size.height)


def replay_meta(grammar: str) -> dict:
    """The ``_meta`` line of a replay answers file for ``grammar`` (arch and budget for resizing)."""
    try:
        entry = model_entry_for(grammar)
    except KeyError:  # a resolution-free grammar no registry checkpoint speaks natively (normalized)
        return {"grammar": grammar}
    return {
        "grammar": grammar,
        "arch": entry.arch,
        "min_pixels": entry.min_pixels,
        "max_pixels": entry.max_pixels,
    }
