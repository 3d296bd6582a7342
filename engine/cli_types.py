"""argparse ``type=`` functions for numeric flags: a bad value is refused while parsing.

Why at parse time: a ``--batch-size 0`` that reaches the loop ends in a ``ZeroDivisionError`` and a
``--max-steps -1`` in an untrained export with exit status 0. argparse turns the
``ArgumentTypeError`` raised here into its usage line and ``error: argument --flag: <message>``
with exit status 2, so the message says only what the value must be (argparse names the flag).
Every float type refuses NaN and infinities, which no flag of ours means. Besides numbers: a device
name and folder paths, checked the same way (a file given as ``--out`` is then one line, not a
``FileExistsError`` once the work has started).
"""

from __future__ import annotations

import argparse
import math
import re
from pathlib import Path


def _integer(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None


def _finite(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return value


def positive_int(text: str) -> int:
    """An integer of 1 or more (a batch size, a step count)."""
    value = _integer(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be 1 or more, got {text!r}")
    return value


def port_number(text: str) -> int:
    """A TCP port, 0 to 65535 (0: the system picks a free one)."""
    value = _integer(text)
    if not 0 <= value <= 65535:
        raise argparse.ArgumentTypeError(f"must be a port from 0 to 65535, got {text!r}")
    return value


def non_negative_int(text: str) -> int:
    """An integer of 0 or more (0 usually means "off" or "at the end only": the flag's help says which)."""
    value = _integer(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be 0 or more, got {text!r}")
    return value


def positive_float(text: str) -> float:
    """A finite number above 0 (a learning rate, a number of epochs)."""
    value = _finite(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be above 0, got {text!r}")
    return value


def non_negative_float(text: str) -> float:
    """A finite number of 0 or more (a loss weight, a memory budget where 0 turns the check off)."""
    value = _finite(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be 0 or more, got {text!r}")
    return value


def unit_interval_float(text: str) -> float:
    """A finite number in [0, 1) (a dropout probability)."""
    value = _finite(text)
    if not 0 <= value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 0 and below 1, got {text!r}")
    return value


_DEVICE = re.compile(r"auto|cpu|mps|cuda(?::\d+)?")


def device_name(text: str) -> str:
    """``auto``, ``cpu``, ``mps``, ``cuda`` or ``cuda:N`` (else torch fails later with a RuntimeError)."""
    if not _DEVICE.fullmatch(text):
        raise argparse.ArgumentTypeError(f"expected auto, cpu, mps, cuda or cuda:N, got {text!r}")
    return text


def output_folder(text: str) -> str:
    """A folder to write into: it may not exist yet, but neither it nor a parent may be a file."""
    path = Path(text)
    for candidate in (path, *path.parents):
        if candidate.exists():
            if not candidate.is_dir():
                where = "is" if candidate == path else f"is inside {str(candidate)!r}, which is"
                raise argparse.ArgumentTypeError(f"{text!r} {where} a file, not a folder")
            break
    return text
