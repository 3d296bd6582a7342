"""Run issue 28's bad-input corpus (``tests/test_bad_input_corpus.py``) outside pytest and print its
counts: clean / traceback / silently accepted / hang / unclear, one line per case that is not clean.

    python scripts/bad_input_report.py [--only SUBSTRING] [--verbose] [--keep DIR] [--code DIR]

``--code DIR`` runs the commands from another ``unilm_nav`` package (DIR/unilm_nav, e.g. an older
commit laid out as the install maps it: see docs/robustness.md), the inputs still built by this one.

The cases and their verdicts are the test module's own (``CASES``, ``classify``), so these counts are
what the tests assert; docs/robustness.md ("Bad-input corpus") reports them.
"""

from __future__ import annotations

import argparse
import importlib.util
import sys
import tempfile
from pathlib import Path

CORPUS = Path(__file__).resolve().parents[1] / "tests" / "test_bad_input_corpus.py"


def load_corpus():
    spec = importlib.util.spec_from_file_location("bad_input_corpus", CORPUS)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up while the class is built
    spec.loader.exec_module(module)
    return module


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", help="run only the cases whose id contains this")
    parser.add_argument("--verbose", action="store_true", help="print every case's line, clean ones too")
    parser.add_argument("--keep", help="build the inputs here and keep them (default: a temporary folder)")
    parser.add_argument("--code", help="run the commands from DIR/unilm_nav instead of the installed package")
    args = parser.parse_args(argv)
    code = Path(args.code).resolve() if args.code else None
    from unilm_nav.engine.offscreen import prepare_offscreen_rendering

    prepare_offscreen_rendering()
    corpus = load_corpus()
    if args.keep:
        counts = corpus.report(Path(args.keep), only=args.only, verbose=args.verbose, code=code)
    else:
        with tempfile.TemporaryDirectory(prefix="bad-input-corpus-") as root:
            counts = corpus.report(Path(root), only=args.only, verbose=args.verbose, code=code)
    return 0 if set(counts) <= {"clean"} else 1


if __name__ == "__main__":
    sys.exit(main())
