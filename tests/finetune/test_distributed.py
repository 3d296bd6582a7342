"""Two CPU processes under torchrun really train as one DDP job (accelerate's MULTI_CPU, gloo)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys

import pytest
from unilm_nav.finetune.synthetic import write_synthetic_records


@pytest.mark.slow
def test_tune_runs_as_two_processes_under_torchrun(tmp_path, tiny_qwen3_vl):
    data = write_synthetic_records(tmp_path / "data")
    torchrun = shutil.which("torchrun", path=os.path.dirname(sys.executable))
    unilm_nav = shutil.which("unilm-nav", path=os.path.dirname(sys.executable))
    if torchrun is None or unilm_nav is None:
        pytest.skip("torchrun / unilm-nav not installed beside this interpreter")
    result = subprocess.run(
        [
            torchrun,
            "--nproc_per_node",
            "2",
            unilm_nav,
            "tune",
            "--data",
            str(data),
            "--model",
            tiny_qwen3_vl,
            "--preset",
            "full-tiny",
            "--max-steps",
            "2",
            "--out",
            str(tmp_path / "out"),
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    assert " x2" in result.stdout + result.stderr, "each process trained alone (no process group)"
    assert (tmp_path / "out" / "model").is_dir()
