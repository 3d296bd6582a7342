"""Set up the process for offscreen MuJoCo rendering next to PyTorch. Call before importing mujoco.

Two facts of this stack, both seen on our machines:
- MuJoCo chooses its GL backend when first imported, from ``MUJOCO_GL``; headless machines need
  ``egl`` (Mesa), so we default it here rather than asking users to export it.
- Importing Triton (which ``torch._dynamo`` does, and transformers imports that) *after* Mesa's
  llvmpipe EGL context exists crashes the process with a segmentation fault; importing it *before*
  the first GL context is safe. So Triton, when installed, is loaded here first.
"""

from __future__ import annotations

import os

_prepared = False


def prepare_offscreen_rendering() -> None:
    """Idempotent: default ``MUJOCO_GL=egl`` and preload Triton if it is installed."""
    global _prepared
    if _prepared:
        return
    os.environ.setdefault("MUJOCO_GL", "egl")
    try:
        import triton  # noqa: F401
    except Exception:  # noqa: BLE001 - no Triton (CPU-only torch) or a broken one: nothing to preload
        pass
    _prepared = True
