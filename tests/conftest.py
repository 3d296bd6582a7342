"""Session fixtures: tiny real-architecture checkpoints, built once per test session."""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

from unilm_nav.engine.offscreen import prepare_offscreen_rendering  # noqa: E402

prepare_offscreen_rendering()  # MUJOCO_GL=egl and Triton before any GL context, for every test module
os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("TRANSFORMERS_OFFLINE", "1")
# xgrammar's tables and compiled grammars (engine.grammar_cache): one folder per test session, not ~/.cache
os.environ["UNILM_NAV_CACHE_DIR"] = tempfile.mkdtemp(prefix="unilm-nav-cache-")

import pytest  # noqa: E402
from hypothesis import settings  # noqa: E402

# The suite gates every merge, so its fuzz tests draw the same examples on every run ("ci", the default);
# HYPOTHESIS_PROFILE=explore draws fresh ones to hunt for new failures (docs/robustness.md).
settings.register_profile("ci", derandomize=True)
settings.register_profile("explore", derandomize=False)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))


@pytest.fixture(scope="session")
def tiny_qwen3_vl(tmp_path_factory) -> str:
    from unilm_nav.checkpoints.tiny import TinyConfig, make_tiny_checkpoint

    return str(
        make_tiny_checkpoint(tmp_path_factory.mktemp("tiny") / "qwen3_vl", TinyConfig(arch="qwen3_vl"))
    )


@pytest.fixture(scope="session")
def tiny_qwen2_5_vl(tmp_path_factory) -> str:
    from unilm_nav.checkpoints.tiny import TinyConfig, make_tiny_checkpoint

    return str(
        make_tiny_checkpoint(tmp_path_factory.mktemp("tiny") / "qwen2_5_vl", TinyConfig(arch="qwen2_5_vl"))
    )


@pytest.fixture(scope="session")
def tiny_qwen3_vl_thinking(tmp_path_factory) -> str:
    from unilm_nav.checkpoints.tiny import TinyConfig, make_tiny_checkpoint

    path = tmp_path_factory.mktemp("tiny") / "qwen3_vl_thinking"
    return str(make_tiny_checkpoint(path, TinyConfig(arch="qwen3_vl", thinking=True, seed=1)))


@pytest.fixture(scope="session")
def qwen3_backend(tiny_qwen3_vl):
    from unilm_nav.engine.backends import BackendConfig, create_backend

    return create_backend("transformers", BackendConfig(model=tiny_qwen3_vl, max_batch_size=8))


# -- the realistic tier: random weights shaped like the real checkpoints (tests/data/real_checkpoint_files) --
REAL_FILES = Path(__file__).parent / "data" / "real_checkpoint_files"
# Each real checkpoint as its files would come from `hf download ... --exclude "*.safetensors"`:
# the Qwen3 tokenizer (Qwen3-VL's, and the closest we hold to Qwen2.5-VL's) plus the model's own files.
REAL_CHECKPOINTS = {
    "Qwen3-VL-4B-Instruct": ("qwen3_vl_4b_instruct",),
    "Qwen3-VL-4B-Thinking": (
        "qwen3_vl_4b_instruct",
        "qwen3_vl_thinking",
    ),  # the Instruct config, Thinking template
    "Qwen2.5-VL-7B-Instruct": ("qwen2_5_vl_7b_instruct",),
}


def real_checkpoint_files(name: str, out: Path) -> Path:
    """``out`` holding checkpoint ``name``'s real non-weight files, as a user's download would."""
    out.mkdir(parents=True, exist_ok=True)
    for folder in ("qwen3_tokenizer",) + REAL_CHECKPOINTS[name]:
        for file in (REAL_FILES / folder).iterdir():
            if file.suffix in (".json", ".jinja") and "legacy" not in file.name:
                shutil.copyfile(file, out / file.name)
    return out


@pytest.fixture(scope="session")
def realistic_checkpoints(tmp_path_factory) -> dict[str, str]:
    """name -> a random-weight checkpoint folder named like the real one, built by ``make-tiny --like``."""
    from unilm_nav.checkpoints.tiny_like import make_tiny_like

    root = tmp_path_factory.mktemp("realistic")
    built = {}
    for name in REAL_CHECKPOINTS:
        source = real_checkpoint_files(name, root / "files" / name)
        built[name] = str(make_tiny_like(source, root / name))
    return built


@pytest.fixture
def real_files(tmp_path):
    """name -> a fresh folder with that real checkpoint's non-weight files (``real_checkpoint_files``)."""
    return lambda name: real_checkpoint_files(name, tmp_path / "files" / name)


# -- shared by tests/finetune and tests/lab ----------------------------------------------------------
@pytest.fixture(scope="module")
def one_torch_thread():
    """One intra-op thread while these tests run: on a shared 2-core machine, OpenMP threads that
    spin while another job holds a core make a tiny model's step ~10x slower; one thread does not."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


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
        labels.append(
            json.dumps(
                {
                    **label,
                    "region_bbox": [
                        max(0, int(u) - half),
                        max(0, int(v) - half),
                        int(u) + half,
                        int(v) + half,
                    ],
                }
            )
        )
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
    run(
        GenConfig(
            DatasetConfig(scenes=3, seed=7, shard_size=2, render=RenderConfig(image_scale=0.2)),
            str(out),
            progress=False,
        )
    )
    return str(out)


# Record sets and the tiny checkpoint's EngineView, shared by the tuning tests and lab's probes
# (written once per session in the data_gen record format, only when a test asks for them).
@pytest.fixture(scope="session")
def affordance_records(tmp_path_factory) -> str:
    """4 train affordance records (4 different objects), 2 val records."""
    from unilm_nav.finetune.synthetic import SyntheticConfig, write_synthetic_records

    return str(
        write_synthetic_records(
            tmp_path_factory.mktemp("records") / "affordance",
            SyntheticConfig(train=4, val=2, stages=("affordance",)),
        )
    )


@pytest.fixture(scope="session")
def memorise_records(affordance_records, tmp_path_factory) -> str:
    """The 4 train records as both train and val, so the run's own answer accuracy can reach 1."""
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
