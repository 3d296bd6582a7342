"""One image path: our resized sizes equal qwen-vl-utils' for the right architecture factor."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from PIL import Image
from unilm_nav.engine.images import PixelBudget, prepare_image, resized_size

BUDGET = PixelBudget(4 * 32 * 32, 640 * 32 * 32)


@settings(max_examples=60, deadline=None)
@given(width=st.integers(40, 2000), height=st.integers(40, 2000))
def test_sizes_equal_qwen_vl_utils(width, height):
    from qwen_vl_utils import fetch_image

    image = Image.new("RGB", (width, height))
    for arch, patch in (("qwen3_vl", 16), ("qwen2_5_vl", 14)):
        factor = 2 * patch
        budget = PixelBudget(4 * factor * factor, 640 * factor * factor)
        ours = resized_size(width, height, arch, budget)
        reference = fetch_image(
            {"image": image, "min_pixels": budget.min_pixels, "max_pixels": budget.max_pixels},
            image_patch_size=patch,
        )
        assert (ours.width, ours.height) == reference.size
        assert ours.width % factor == 0 and ours.height % factor == 0


@settings(max_examples=200, deadline=None)
@given(
    width=st.integers(1, 5000),
    height=st.integers(1, 5000),
    factor=st.sampled_from([28, 32]),
    lo=st.integers(1, 2000),
    span=st.integers(0, 20000),
)
def test_our_smart_resize_is_qwen_vl_utils_step_for_step(width, height, factor, lo, span):
    """Our copy of the rule (no torch import) against the installed qwen-vl-utils', values and refusals."""
    from qwen_vl_utils import smart_resize as reference
    from unilm_nav.engine.images import smart_resize

    min_pixels, max_pixels = lo * 16, (lo + span) * 16
    try:
        expected = reference(height, width, factor=factor, min_pixels=min_pixels, max_pixels=max_pixels)
    except ValueError as error:
        with pytest.raises(ValueError, match="aspect ratio"):
            smart_resize(height, width, factor, min_pixels, max_pixels)
        assert "aspect ratio" in str(error)
        return
    assert smart_resize(height, width, factor, min_pixels, max_pixels) == expected


def test_the_image_path_imports_no_torch():
    """A client that only resizes (the openai backend, a replay run) must not pay torch's import."""
    import subprocess
    import sys

    code = (
        "import sys; from unilm_nav.engine.images import PixelBudget, resized_size; "
        "resized_size(640, 480, 'qwen3_vl', PixelBudget(1024, 1 << 20)); "
        "print(sorted(m for m in ('torch', 'torchvision', 'qwen_vl_utils') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_prepare_image_resizes_once_and_keeps_both_sizes():
    array = np.random.default_rng(0).integers(0, 256, (640, 480, 3), dtype=np.uint8)
    prepared = prepare_image(array, "qwen3_vl", PixelBudget(1024, 200 * 1024))
    assert (prepared.original.width, prepared.original.height) == (480, 640)
    assert prepared.image.size == (prepared.resized.width, prepared.resized.height)
    assert prepared.resized.width * prepared.resized.height <= 200 * 1024


def test_image_already_on_the_grid_is_untouched():
    array = np.random.default_rng(1).integers(0, 256, (640, 480, 3), dtype=np.uint8)
    prepared = prepare_image(array, "qwen3_vl", BUDGET)
    assert np.array_equal(np.asarray(prepared.image), array)
