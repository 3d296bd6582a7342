"""An FSDP accelerate config on CPU processes: accelerate (1.16) applies FSDP only to GPU-like devices
and would quietly run plain DDP instead; the tuning loop must refuse, naming both, not train a
replicated model the user believes sharded. (FSDP itself needs a GPU: ``docs/finetune.md``.)"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys

import pytest
from unilm_nav.finetune.synthetic import write_synthetic_records

FSDP_CPU_CONFIG = """\
compute_environment: LOCAL_MACHINE
distributed_type: FSDP
use_cpu: true
num_machines: 1
num_processes: 2
mixed_precision: 'no'
fsdp_config:
  fsdp_version: 2
  fsdp_auto_wrap_policy: TRANSFORMER_BASED_WRAP
  fsdp_transformer_layer_cls_to_wrap: Qwen3VLTextDecoderLayer,Qwen3VLVisionBlock
  fsdp_state_dict_type: FULL_STATE_DICT
"""


def _tool(name: str) -> str:
    path = shutil.which(name, path=os.path.dirname(sys.executable))
    if path is None:
        pytest.skip(f"{name} is not installed beside this interpreter")
    return path


@pytest.mark.slow
def test_an_fsdp_config_that_accelerate_cannot_apply_is_refused(tmp_path, tiny_qwen3_vl):
    data = write_synthetic_records(tmp_path / "data")
    config = tmp_path / "fsdp_cpu.yaml"
    config.write_text(FSDP_CPU_CONFIG)
    result = subprocess.run(
        [
            _tool("accelerate"),
            "launch",
            "--config_file",
            str(config),
            _tool("unilm-nav"),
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
        env={**os.environ, "OMP_NUM_THREADS": "1"},
    )
    assert result.returncode != 0
    assert "asks for FSDP, but accelerate set up MULTI_CPU" in result.stderr, result.stderr[-3000:]
    assert not (tmp_path / "out" / "model").exists()
