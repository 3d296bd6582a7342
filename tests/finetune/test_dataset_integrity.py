"""Issue 28: a dataset is read only from inside its folder, and only shards that match their manifest.

Real datasets: ``scene_records`` (``unilm-nav gen`` on 3 MuJoCo scenes, manifest layout) and
``affordance_records`` (synthetic records, plain ``split-*.parquet`` layout), copied into
``tmp_path`` and broken the ways issue 28 lists; every refusal is a ``DataError`` (a ``UserError``)
naming the shard file or manifest.
"""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from unilm_nav.data_gen.records import record_schema
from unilm_nav.data_gen.shards import MANIFEST_VERSION, load_records, record_files
from unilm_nav.finetune.data import DataError, data_manifest, load_split, split_files

from unilm_nav.errors import UserError


@pytest.fixture
def dataset(scene_records, tmp_path) -> Path:
    return Path(shutil.copytree(scene_records, tmp_path / "ds"))


def _shard(folder: Path, split: str = "train") -> tuple[Path, Path]:
    """(manifest, parquet file) of the first shard that has a ``split`` file."""
    for manifest in sorted((folder / "manifests").glob("shard-*.json")):
        entry = json.loads(manifest.read_text())["files"].get(split)
        if entry:
            return manifest, folder / entry["path"]
    raise AssertionError(f"no {split} shard in {folder}")


def _edit_manifest(manifest: Path, edit) -> None:
    doc = json.loads(manifest.read_text())
    edit(doc)
    manifest.write_text(json.dumps(doc))


def _restamp(manifest: Path, parquet: Path, split: str = "train") -> None:
    """Make the manifest agree with the file's current bytes and rows (as a careless hand edit would)."""

    def edit(doc):
        doc["files"][split]["sha256"] = hashlib.sha256(parquet.read_bytes()).hexdigest()
        doc["files"][split]["rows"] = pq.read_metadata(parquet).num_rows

    _edit_manifest(manifest, edit)


def _rewrite_rows(parquet: Path, edit) -> None:
    """Rewrite the shard with ``edit(rows)`` applied to its rows as Python dicts, schema unchanged."""
    table = pq.read_table(parquet)
    rows = table.to_pylist()
    edit(rows)
    pq.write_table(pa.Table.from_pylist(rows, schema=table.schema), parquet)


def _refused(folder: Path, split: str = "train") -> DataError:
    with pytest.raises(DataError) as info:
        load_split(folder, split)
    assert isinstance(info.value, UserError) and "\n" not in str(info.value)
    return info.value


def test_the_writer_records_version_schema_rows_and_sha256(scene_records):
    folder = Path(scene_records)
    for manifest in sorted((folder / "manifests").glob("shard-*.json")):
        doc = json.loads(manifest.read_text())
        assert doc["manifest_version"] == MANIFEST_VERSION and doc["record_schema"] == record_schema()
        for entry in doc["files"].values():
            path = folder / entry["path"]
            assert entry["sha256"] == hashlib.sha256(path.read_bytes()).hexdigest()
            assert entry["rows"] == pq.read_metadata(path).num_rows > 0
    assert len(load_split(folder, "train")) == sum(
        json.loads(m.read_text())["files"].get("train", {}).get("rows", 0)
        for m in (folder / "manifests").glob("shard-*.json")
    )


@pytest.mark.parametrize("where", ["../../../outside/x.parquet", "../outside.parquet", "ABSOLUTE"])
def test_a_manifest_path_outside_the_dataset_is_refused(dataset, tmp_path, where):
    manifest, parquet = _shard(dataset)
    outside = tmp_path / "outside" / "x.parquet"
    outside.parent.mkdir()
    shutil.copy(parquet, outside)
    shutil.copy(parquet, tmp_path / "outside.parquet")
    where = str(outside) if where == "ABSOLUTE" else where
    _edit_manifest(manifest, lambda d: d["files"]["train"].update(path=where))
    error = _refused(dataset)
    assert str(error).startswith(f"{manifest}: files.train.path: {where!r} resolves to ")
    assert "outside the dataset folder" in str(error)
    with pytest.raises(DataError, match="outside the dataset folder"):
        load_records(dataset, "train")


def test_a_shard_symlinked_from_outside_is_refused(dataset, tmp_path):
    _, parquet = _shard(dataset)
    shutil.move(parquet, tmp_path / "elsewhere.parquet")
    parquet.symlink_to(tmp_path / "elsewhere.parquet")
    assert "outside the dataset folder" in str(_refused(dataset))


def test_a_truncated_shard_is_refused_by_its_sha256(dataset):
    _, parquet = _shard(dataset)
    parquet.write_bytes(parquet.read_bytes()[: parquet.stat().st_size // 2])
    error = _refused(dataset)
    assert str(error).startswith(f"{parquet}: sha256: ") and "changed or replaced" in str(error)


def test_a_truncated_shard_with_a_matching_manifest_is_refused_as_unreadable(dataset):
    manifest, parquet = _shard(dataset)
    parquet.write_bytes(parquet.read_bytes()[: parquet.stat().st_size // 2])
    _edit_manifest(
        manifest,
        lambda d: d["files"]["train"].update(sha256=hashlib.sha256(parquet.read_bytes()).hexdigest()),
    )
    assert str(_refused(dataset)).startswith(f"{parquet}: file: is not a readable Parquet file")


def test_a_shard_swapped_under_a_stale_manifest_is_refused(dataset):
    manifests = sorted((dataset / "manifests").glob("shard-*.json"))
    files = [
        dataset / entry["path"] for m in manifests for entry in json.loads(m.read_text())["files"].values()
    ]
    assert len(files) >= 2
    shutil.copy(files[1], files[0])  # a real record shard, just not the one the manifest describes
    split = files[0].parent.name
    assert str(_refused(dataset, split)).startswith(f"{files[0]}: sha256: ")


def test_a_wrong_row_count_is_refused(dataset):
    manifest, parquet = _shard(dataset)
    _edit_manifest(manifest, lambda d: d["files"]["train"].update(rows=d["files"]["train"]["rows"] + 1))
    assert str(_refused(dataset)).startswith(f"{parquet}: rows: holds ")


@pytest.mark.parametrize(
    "change, field, words",
    [
        (lambda t: t.drop_columns(["answer"]), "schema", "missing ['answer']"),
        (lambda t: t.append_column("secret", pa.array(["x"] * len(t))), "schema", "unexpected ['secret']"),
        (
            lambda t: t.set_column(
                t.schema.get_field_index("scene_seed"),
                "scene_seed",
                pa.array([str(v) for v in t["scene_seed"].to_pylist()]),
            ),
            "schema",
            "column 'scene_seed' is string, expected int64",
        ),
    ],
)
def test_a_wrong_schema_shard_is_refused_naming_the_column(dataset, change, field, words):
    manifest, parquet = _shard(dataset)
    pq.write_table(change(pq.read_table(parquet)), parquet)
    _restamp(manifest, parquet)
    error = _refused(dataset)
    assert str(error).startswith(f"{parquet}: {field}: ") and words in str(error), str(error)


def _no_images(rows):
    rows[1]["images"] = []


def _empty_answer(rows):
    rows[0]["answer"] = "  \n"


def _unknown_stage(rows):
    rows[2]["stage"] = "pointing"


def _image_by_path(rows):
    rows[1]["images"][0] = {"bytes": None, "path": "/etc/passwd"}


@pytest.mark.parametrize(
    "edit, field, words",
    [
        (_no_images, "images", "row 1 (episode_id "),
        (_empty_answer, "answer", "row 0 (episode_id "),
        (_unknown_stage, "stage", "has stage 'pointing'"),
        (_image_by_path, "images", "without bytes (a path only"),
    ],
)
def test_rows_that_are_not_records_are_refused_naming_the_shard_and_row(dataset, edit, field, words):
    manifest, parquet = _shard(dataset)
    _rewrite_rows(parquet, edit)
    _restamp(manifest, parquet)
    error = _refused(dataset)
    assert str(error).startswith(f"{parquet}: {field}: ") and words in str(error), str(error)


def test_a_manifest_of_another_schema_or_a_newer_version_is_refused(dataset):
    manifest, _ = _shard(dataset)
    _edit_manifest(manifest, lambda d: d["record_schema"].update(answer="large_string"))
    assert str(_refused(dataset)).startswith(
        f"{manifest}: record_schema: differs from this version's in ['answer']"
    )
    _edit_manifest(manifest, lambda d: d.update(manifest_version=MANIFEST_VERSION + 1))
    assert "manifest_version: 3 is not readable here" in str(_refused(dataset))


def test_a_version_1_manifest_is_still_read_with_its_sha256_and_rows_checked(dataset):
    manifest, parquet = _shard(dataset)
    expected = len(load_split(dataset, "train"))

    def as_version_1(doc):
        del doc["manifest_version"], doc["record_schema"]

    for path in (dataset / "manifests").glob("shard-*.json"):
        _edit_manifest(path, as_version_1)
    assert len(load_split(dataset, "train")) == expected  # the documented fallback: schema read from the file
    _rewrite_rows(parquet, _empty_answer)
    assert str(_refused(dataset)).startswith(f"{parquet}: sha256: ")
    _edit_manifest(manifest, lambda d: d["files"]["train"].pop("sha256"))
    assert "files.train.sha256: must be the file's 64-digit hex sha256" in str(_refused(dataset))


@pytest.mark.parametrize(
    "text, words",
    [
        ("{not json", "not valid JSON"),
        ("[" * 50_000 + "]" * 50_000, "nests too deep"),
        ('{"files": "x"}', "files: must be an object"),
        ('{"files": {"train": {"path": 7}}}', "files.train.path: must be a file path"),
    ],
)
def test_an_unreadable_manifest_is_refused_by_name(dataset, text, words):
    manifest, _ = _shard(dataset)
    manifest.write_text(text)
    error = _refused(dataset)
    assert str(error).startswith(f"{manifest}: ") and words in str(error), str(error)


def test_a_deeply_nested_dataset_summary_is_refused_by_name(dataset):
    train = load_split(dataset, "train")
    (dataset / "dataset.json").write_text("[" * 50_000 + "]" * 50_000)
    with pytest.raises(DataError, match=r"dataset\.json: file: nests too deep"):
        data_manifest(dataset, {"train": train})


def test_record_files_verifies_before_handing_out_paths(dataset):
    _, parquet = _shard(dataset)
    assert str(parquet) in record_files(dataset, "train")
    parquet.write_bytes(parquet.read_bytes() + b"\0")
    with pytest.raises(DataError, match="sha256"):
        record_files(dataset, "train")


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    where=st.one_of(
        st.text(st.characters(codec="utf-8"), max_size=40),
        st.lists(st.sampled_from(["..", ".", "data", "train", "x\0", "/", "~"]), max_size=6).map("/".join),
    )
)
def test_any_manifest_path_is_read_or_refused_as_a_data_error(dataset, where):
    manifest, parquet = _shard(dataset)
    original = manifest.read_text()
    _edit_manifest(manifest, lambda d: d["files"]["train"].update(path=where))
    try:
        files = split_files(dataset, "train")
    except DataError as error:
        assert str(error).startswith(
            (f"{manifest}: files.train.path: ", f"{dataset}: a shard manifest lists")
        )
    else:  # read only if it names a file inside the folder
        assert all(f.resolve().is_relative_to(dataset.resolve()) for f in files)
    finally:
        manifest.write_text(original)


def test_a_nul_byte_in_a_manifest_path_is_refused_by_name(dataset):
    manifest, _ = _shard(dataset)
    _edit_manifest(manifest, lambda d: d["files"]["train"].update(path="data/train/x\0.parquet"))
    assert str(_refused(dataset)).startswith(f"{manifest}: files.train.path: ")


# -- the plain layout (no manifests): paths and records still checked -----------------------------
@pytest.fixture
def plain(affordance_records, tmp_path) -> Path:
    return Path(shutil.copytree(affordance_records, tmp_path / "plain"))


def test_a_plain_layout_shard_linked_from_outside_is_refused(plain, tmp_path):
    shard = plain / "train-00000.parquet"
    shutil.move(shard, tmp_path / "train-00000.parquet")
    shard.symlink_to(tmp_path / "train-00000.parquet")
    with pytest.raises(
        DataError, match=r"train-00000\.parquet: file: resolves to .*outside the dataset directory"
    ):
        split_files(plain, "train")


@pytest.mark.parametrize(
    "breaker, words",
    [
        (lambda p: p.write_bytes(p.read_bytes()[:300]), "file: is not a readable Parquet file"),
        (lambda p: pq.write_table(pq.read_table(p).drop_columns(["images"]), p), "schema: columns"),
        (lambda p: _rewrite_rows(p, _empty_answer), "answer: row 0"),
        (lambda p: _rewrite_rows(p, _no_images), "images: row 1"),
    ],
)
def test_a_bad_plain_layout_shard_is_refused_naming_it(plain, breaker, words):
    shard = plain / "train-00000.parquet"
    breaker(shard)
    error = _refused(plain)
    assert str(error).startswith(f"{shard}: ") and words in str(error), str(error)
