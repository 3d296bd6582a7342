"""The lab's probes run on the same record sets and thread setting as the tuning tests (tests/conftest.py)."""

from __future__ import annotations

import pytest


@pytest.fixture(scope="module", autouse=True)
def _one_thread(one_torch_thread):
    """``one_torch_thread`` (tests/conftest.py) for every module here."""
    yield


@pytest.fixture(scope="session")
def affordance_records(tmp_path_factory) -> str:
    """4 train affordance records (4 different objects), 2 val records (as tests/finetune's)."""
    from unilm_nav.finetune.synthetic import SyntheticConfig, write_synthetic_records

    return str(
        write_synthetic_records(
            tmp_path_factory.mktemp("records") / "affordance",
            SyntheticConfig(train=4, val=2, stages=("affordance",)),
        )
    )


@pytest.fixture(scope="session")
def memorise_records(affordance_records, tmp_path_factory) -> str:
    """The 4 train records as both train and val."""
    import shutil

    out = tmp_path_factory.mktemp("records") / "memorise"
    out.mkdir()
    shutil.copy(f"{affordance_records}/train-00000.parquet", out / "train-00000.parquet")
    shutil.copy(f"{affordance_records}/train-00000.parquet", out / "val-00000.parquet")
    return str(out)


@pytest.fixture(scope="session")
def mixed_records(tmp_path_factory) -> str:
    """All three stages (view selection with 3 images per record): 6 train, 3 val."""
    from unilm_nav.finetune.synthetic import SyntheticConfig, write_synthetic_records

    stages = ("affordance", "view_selection", "base_pose")
    return str(
        write_synthetic_records(
            tmp_path_factory.mktemp("records") / "mixed",
            SyntheticConfig(train=6, val=3, stages=stages, seed=1),
        )
    )


@pytest.fixture(scope="session")
def qwen3_view(tiny_qwen3_vl):
    """The engine's backend code around the tiny checkpoint's processor (no weights loaded)."""
    from unilm_nav.checkpoints.resolve import resolve_checkpoint
    from unilm_nav.finetune.engine_view import EngineView, load_processor

    checkpoint = resolve_checkpoint(tiny_qwen3_vl)
    return EngineView(checkpoint, load_processor(checkpoint))
