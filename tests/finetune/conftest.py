"""Record sets for the tuning tests, written once per session in the data_gen record format."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest


@pytest.fixture(scope="module", autouse=True)
def one_torch_thread():
    """One intra-op thread while these tests run: on a shared 2-core machine, OpenMP threads that
    spin while another job holds a core make a tiny model's step ~10x slower; one thread does not."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="session")
def affordance_records(tmp_path_factory) -> str:
    """4 train affordance records (4 different objects), 2 val records."""
    from unilm_nav.finetune.synthetic import SyntheticConfig, write_synthetic_records

    return str(write_synthetic_records(tmp_path_factory.mktemp("records") / "affordance",
                                       SyntheticConfig(train=4, val=2, stages=("affordance",))))


@pytest.fixture(scope="session")
def memorise_records(affordance_records, tmp_path_factory) -> str:
    """The 4 train records as both train and val, so the run's own answer accuracy can reach 1."""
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
    return str(write_synthetic_records(tmp_path_factory.mktemp("records") / "mixed",
                                       SyntheticConfig(train=6, val=3, stages=stages, seed=1)))


@pytest.fixture(scope="session")
def qwen3_view(tiny_qwen3_vl):
    """The engine's backend code around the tiny checkpoint's processor (no weights loaded)."""
    from unilm_nav.checkpoints.resolve import resolve_checkpoint
    from unilm_nav.finetune.engine_view import EngineView, load_processor

    checkpoint = resolve_checkpoint(tiny_qwen3_vl)
    return EngineView(checkpoint, load_processor(checkpoint))


def with_region_boxes(src: Path, dst: Path, split: str, half: int) -> Path:
    """A copy of ``src``'s ``split`` shard whose labels carry a region box of ``half`` px around the
    label pixel, as data_gen's labels do (the rows otherwise the same): synthetic records have none."""
    import json

    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pq.read_table(next(Path(src).glob(f"{split}*.parquet")))
    labels = []
    for text in table.column("label").to_pylist():
        label = json.loads(text)
        u, v = label["pixel"]
        labels.append(json.dumps({**label, "region_bbox": [max(0, int(u) - half), max(0, int(v) - half),
                                                          int(u) + half, int(v) + half]}))
    Path(dst).mkdir(parents=True)
    table = table.set_column(table.schema.get_field_index("label"), "label", pa.array(labels))
    pq.write_table(table, Path(dst) / f"{split}-00000.parquet")
    return Path(dst)


@pytest.fixture(scope="session")
def region_boxed():
    """``with_region_boxes``, for tests (test modules are not a package, so they cannot import it)."""
    return with_region_boxes


@pytest.fixture(scope="session")
def scene_records(tmp_path_factory) -> str:
    """Real data_gen records of 3 MuJoCo scenes (all three stages, 0.2 image scale)."""
    pytest.importorskip("mujoco")
    from unilm_nav.data_gen.config import DatasetConfig, GenConfig
    from unilm_nav.data_gen.episodes import RenderConfig
    from unilm_nav.data_gen.gen import run

    out = tmp_path_factory.mktemp("gen") / "scenes"
    run(GenConfig(DatasetConfig(scenes=3, seed=7, shard_size=2, render=RenderConfig(image_scale=0.2)), str(out),
                  progress=False))
    return str(out)
