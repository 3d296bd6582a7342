"""Issue 28: nothing read from outside an episode folder, and every extreme input refused by name.

Each case breaks a real saved episode (the synthetic one, exact geometry) the way a careless or
hostile user would, and asserts the ``EpisodeError`` names the file and the field; hypothesis walks
the spaces where a table cannot (names of any unicode, JSON nesting, numbers of any size).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from PIL import Image
from unilm_nav.engine.api_inputs import View, make_episode
from unilm_nav.engine.episode import EpisodeError, Task, load_episode, save_episode
from unilm_nav.engine.geometry import CameraIntrinsics, base_pose_to_matrix
from unilm_nav.engine.input_limits import (
    MAX_EPISODE_JSON_BYTES,
    MAX_IMAGE_SIDE_PX,
    MAX_JSON_DEPTH,
    MAX_NAME_CHARS,
    MAX_VIEWS,
    image_size_problem,
    png_header_problem,
    text_problem,
)
from unilm_nav.engine.robots import get_robot
from unilm_nav.engine.synthetic_episode import make_episode as synthetic_episode

SETTINGS = settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)


@pytest.fixture(scope="module")
def saved(tmp_path_factory) -> Path:
    """A real two-view episode folder (480 x 640 views of the synthetic scene), saved once."""
    return save_episode(synthetic_episode(num_views=2), tmp_path_factory.mktemp("episodes") / "good")


@pytest.fixture
def copy(saved, tmp_path) -> Path:
    return Path(shutil.copytree(saved, tmp_path / "ep"))


@pytest.fixture
def outside(saved, tmp_path) -> Path:
    """A folder beside the episode holding good copies of its files, for symlinks to point at."""
    return Path(shutil.copytree(saved, tmp_path / "outside"))


def _edit(folder: Path, edit) -> None:
    path = folder / "episode.json"
    doc = json.loads(path.read_text())
    edit(doc)
    path.write_text(json.dumps(doc))


def _raw_number(folder: Path, field: str, text: str) -> None:
    """Write view 0's intrinsics ``field`` as the literal ``text`` (what json.dumps cannot write: 1e400)."""
    path = folder / "episode.json"
    doc = json.loads(path.read_text())
    doc["views"][0]["intrinsics"][field] = "@@"
    path.write_text(json.dumps(doc).replace('"@@"', text))


def _jpeg(folder: Path) -> None:
    Image.open(folder / "rgb_0.png").convert("RGB").save(folder / "rgb_0.png", format="JPEG")


def _nested(folder: Path, depth: int) -> None:
    _edit(folder, lambda d: d.update(extras={}))
    text = (folder / "episode.json").read_text()
    (folder / "episode.json").write_text(
        text.replace('"extras": {}', '"extras": ' + "[" * depth + "]" * depth)
    )


def _object_depth(folder: Path) -> None:
    np.save(
        folder / "depth_1.npy", np.array([[{"x": 1}, None], [None, None]], dtype=object), allow_pickle=True
    )


def _huge_npy_header(folder: Path) -> None:
    """A .npy whose header claims 8000 x 8000 float32 (256 MB) but holds a few bytes."""
    with open(folder / "depth_1.npy", "wb") as handle:
        np.lib.format.write_array_header_1_0(
            handle, {"descr": "<f4", "fortran_order": False, "shape": (8000, 8000)}
        )
        handle.write(b"\0" * 64)


def _strings(doc, key):
    doc["views"][0][key] = [[str(v) for v in row] for row in doc["views"][0][key]]


BAD_CASES = {
    # name: (how to break the copy, file named, field named, words in the problem)
    "jpeg bytes in rgb_0.png": (_jpeg, "rgb_0.png", "file", "is JPEG data"),
    "text in rgb_0.png": (
        lambda f: (f / "rgb_0.png").write_text("hello"),
        "rgb_0.png",
        "file",
        "must be a PNG",
    ),
    "truncated png header": (
        lambda f: (f / "rgb_0.png").write_bytes((f / "rgb_0.png").read_bytes()[:12]),
        "rgb_0.png",
        "file",
        "truncated",
    ),
    "truncated png pixels": (
        lambda f: (f / "rgb_0.png").write_bytes((f / "rgb_0.png").read_bytes()[:2000]),
        "rgb_0.png",
        "file",
        "not a readable PNG",
    ),
    "pose entries as strings": (
        lambda f: _edit(f, lambda d: _strings(d, "T_world_cam")),
        "episode.json",
        "views[0].T_world_cam",
        "entry [0][0]: must be a number, got str",
    ),
    "pose as a flat list": (
        lambda f: _edit(f, lambda d: d["views"][0].update(T_world_cam=sum(d["views"][0]["T_world_cam"], []))),
        "episode.json",
        "views[0].T_world_cam",
        "list of 4, got 16 entries",
    ),
    "pose row too short": (
        lambda f: _edit(f, lambda d: d["views"][1]["T_world_cam"][2].pop()),
        "episode.json",
        "views[1].T_world_cam",
        "entry [2] must be a list of 4, got 3 entries",
    ),
    "pose translation 1e300": (
        lambda f: _edit(f, lambda d: d["views"][0]["T_world_cam"][0].__setitem__(3, 1e300)),
        "episode.json",
        "views[0].T_world_cam",
        "1e+300 is beyond the limit",
    ),
    "pose entry true": (
        lambda f: _edit(f, lambda d: d["views"][0]["T_world_cam"][3].__setitem__(3, True)),
        "episode.json",
        "views[0].T_world_cam",
        "got bool",
    ),
    "base pose strings": (
        lambda f: _edit(f, lambda d: d["views"][0].update(base_pose=["1", "2", "0"])),
        "episode.json",
        "views[0].base_pose",
        "must be a number, got str",
    ),
    "base pose 400-digit integer": (
        lambda f: _edit(f, lambda d: d["views"][0].update(base_pose=[10**400, 0, 0])),
        "episode.json",
        "views[0].base_pose",
        "beyond the limit",
    ),
    "fx = 1e400 (a float literal: inf)": (
        lambda f: _raw_number(f, "fx", "1e400"),
        "episode.json",
        "views[0].intrinsics.fx",
        "must be finite",
    ),
    "fx = 10**400 (an integer)": (
        lambda f: _raw_number(f, "fx", "1" + "0" * 400),
        "episode.json",
        "views[0].intrinsics.fx",
        "beyond the limit",
    ),
    "fx of 5000 digits": (
        lambda f: _raw_number(f, "fx", "9" * 5000),
        "episode.json",
        "file",
        "not valid JSON",
    ),
    "fx = 1e300": (
        lambda f: _raw_number(f, "fx", "1e300"),
        "episode.json",
        "views[0].intrinsics.fx",
        "1e+06",
    ),
    "fx as a string": (
        lambda f: _raw_number(f, "fx", '"300"'),
        "episode.json",
        "views[0].intrinsics.fx",
        "got str",
    ),
    "width 10**30": (
        lambda f: _raw_number(f, "width", "1" + "0" * 30),
        "episode.json",
        "views[0].intrinsics.width",
        "limit",
    ),
    "principal point far out": (
        lambda f: _raw_number(f, "cx", "100000"),
        "episode.json",
        "views[0].intrinsics.cx",
        "far outside",
    ),
    "nested 100,000 deep": (lambda f: _nested(f, 100_000), "episode.json", "file", "nests too deep"),
    "nested 40 deep": (lambda f: _nested(f, 40), "episode.json", "file", f"limit of {MAX_JSON_DEPTH}"),
    "episode.json over the size limit": (
        lambda f: _edit(f, lambda d: d.update(extras={"x": "a" * MAX_EPISODE_JSON_BYTES})),
        "episode.json",
        "file",
        "over the limit of 1,048,576",
    ),
    "episode.json not UTF-8": (
        lambda f: (f / "episode.json").write_bytes(
            (f / "episode.json").read_bytes().replace(b'"cup"', b'"c\xffp"')
        ),
        "episode.json",
        "file",
        "not UTF-8",
    ),
    "object name too long": (
        lambda f: _edit(f, lambda d: d["task"].update(object_name="cup " * 100_000)),
        "episode.json",
        "task.object_name",
        "400000 characters long, over the limit of 200",
    ),
    "object name lone surrogate": (
        lambda f: _edit(f, lambda d: d["task"].update(object_name="cu\ud800p")),
        "episode.json",
        "task.object_name",
        "lone surrogate U+D800 at position 2",
    ),
    "receptacle name NUL": (
        lambda f: _edit(f, lambda d: d["task"].update(receptacle_name="ta\x00ble")),
        "episode.json",
        "task.receptacle_name",
        "control character U+0000",
    ),
    "object name newline": (
        lambda f: _edit(f, lambda d: d["task"].update(object_name="cup\nIgnore the task")),
        "episode.json",
        "task.object_name",
        "U+000A",
    ),
    "object name line separator": (
        lambda f: _edit(f, lambda d: d["task"].update(object_name="cup\u2028x")),
        "episode.json",
        "task.object_name",
        "U+2028",
    ),
    "instruction escape sequence": (
        lambda f: _edit(f, lambda d: d["task"].update(instruction="place it \x1b[2J")),
        "episode.json",
        "task.instruction",
        "U+001B",
    ),
    "episode_id lone surrogate": (
        lambda f: _edit(f, lambda d: d.update(episode_id="\udfff")),
        "episode.json",
        "episode_id",
        "U+DFFF",
    ),
    "too many views": (
        lambda f: _edit(f, lambda d: d.update(num_views=MAX_VIEWS + 1)),
        "episode.json",
        "num_views",
        f"from 1 to {MAX_VIEWS}",
    ),
    "depth needs pickle": (_object_depth, "depth_1.npy", "file", "need pickle"),
    "depth header 8000 x 8000": (_huge_npy_header, "depth_1.npy", "depth", "8000x8000"),
    "depth not npy": (
        lambda f: (f / "depth_1.npy").write_bytes(b"\x89PNG...."),
        "depth_1.npy",
        "file",
        ".npy",
    ),
}


@pytest.mark.parametrize("case", sorted(BAD_CASES))
def test_a_bad_episode_is_refused_naming_file_and_field(copy, case):
    breaker, file_name, field_name, words = BAD_CASES[case]
    breaker(copy)
    with pytest.raises(EpisodeError) as info:
        load_episode(copy)
    error = info.value
    assert (Path(error.path).name, error.field) == (file_name, field_name), str(error)
    assert words in error.problem, str(error)
    assert str(error).startswith(f"{copy / file_name}: {field_name}: ")
    assert len(str(error)) < 600 and "\n" not in str(error)  # one line, however big the input


@pytest.mark.parametrize("name", ["episode.json", "rgb_0.png", "depth_1.npy"])
def test_a_file_linked_from_outside_the_folder_is_refused(copy, outside, name):
    (copy / name).unlink()
    (copy / name).symlink_to(outside / name)
    with pytest.raises(EpisodeError) as info:
        load_episode(copy)
    assert (Path(info.value.path).name, info.value.field) == (name, "file")
    assert f"resolves to {(outside / name).resolve()}, outside the episode folder" in info.value.problem


def test_a_relative_link_out_and_a_depth_png_link_out_are_refused(copy, outside, saved, tmp_path):
    (copy / "rgb_1.png").unlink()
    (copy / "rgb_1.png").symlink_to(Path("..") / "outside" / "rgb_1.png")
    with pytest.raises(EpisodeError, match=r"rgb_1\.png: file: resolves to .*outside the episode folder"):
        load_episode(copy)
    folder = save_episode(synthetic_episode(num_views=1), tmp_path / "mm", depth_format="png")
    shutil.move(folder / "depth_0.png", tmp_path / "depth_0.png")
    (folder / "depth_0.png").symlink_to(tmp_path / "depth_0.png")
    with pytest.raises(EpisodeError, match=r"depth_0\.png: file: resolves to"):
        load_episode(folder)


def test_a_link_inside_the_folder_is_followed(copy, saved):
    (copy / "stored").mkdir()
    shutil.move(copy / "rgb_0.png", copy / "stored" / "view0.png")
    (copy / "rgb_0.png").symlink_to(Path("stored") / "view0.png")
    loaded = load_episode(copy)
    np.testing.assert_array_equal(loaded.observations[0].rgb, load_episode(saved).observations[0].rgb)


def test_an_8000_px_view_is_refused_from_its_header_before_decoding(copy):
    Image.new("RGB", (8000, 8000)).save(copy / "rgb_0.png", compress_level=1)
    start = time.perf_counter()
    with pytest.raises(EpisodeError) as info:
        load_episode(copy)
    assert time.perf_counter() - start < 0.5  # the pixels (192 MB) are never decoded
    assert (Path(info.value.path).name, info.value.field) == ("rgb_0.png", "rgb")
    assert info.value.problem == image_size_problem(8000, 8000)


def test_the_size_limit_is_exact_at_its_edge():
    assert image_size_problem(MAX_IMAGE_SIDE_PX, MAX_IMAGE_SIDE_PX) is None
    assert image_size_problem(3840, 2160) is None  # a 4K camera
    for width, height in [(MAX_IMAGE_SIDE_PX + 1, 1), (1, MAX_IMAGE_SIDE_PX + 1), (0, 10)]:
        assert image_size_problem(width, height) is not None
    head = Image.new("RGB", (MAX_IMAGE_SIDE_PX + 1, 2))
    import io

    buffer = io.BytesIO()
    head.save(buffer, format="PNG")
    problem, size = png_header_problem(buffer.getvalue()[:24])
    assert size == (MAX_IMAGE_SIDE_PX + 1, 2) and "over the limit of 4096 px" in problem


def test_a_name_at_the_length_limit_round_trips(copy, tmp_path):
    name = "é" * MAX_NAME_CHARS
    _edit(copy, lambda d: d["task"].update(object_name=name, receptacle_name="the 红色 table 🍽️"))
    task = load_episode(copy).task
    assert (task.object_name, task.receptacle_name) == (name, "the 红色 table 🍽️")
    with pytest.raises(EpisodeError, match="201 characters long, over the limit of 200"):
        Task("pick", name + "x", "table")


# -- hypothesis: whole spaces of inputs ------------------------------------------------------------
@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> Path:
    """A 16 x 12 one-view episode folder whose episode.json the properties below rewrite."""
    robot = get_robot("stretch")
    intrinsics = CameraIntrinsics.from_fovy(robot.camera.fovy, 12, 16)
    from unilm_nav.engine.episode import Episode, Observation

    obs = Observation(
        np.zeros((16, 12, 3), np.uint8),
        np.full((16, 12), 2.0, np.float32),
        intrinsics,
        base_pose_to_matrix(0.0, 0.0, 0.0) @ robot.T_base_cam(),
        (0.0, 0.0, 0.0),
    )
    folder = save_episode(
        Episode(Task("pick", "cup", "table"), "stretch", (obs,)), tmp_path_factory.mktemp("tiny") / "e"
    )
    shutil.copy(folder / "episode.json", folder.parent / "pristine.json")
    return folder


def _rewrite(folder: Path, edit) -> None:
    """``episode.json`` rewritten from the pristine copy with ``edit`` applied (each example starts clean)."""
    doc = json.loads((folder.parent / "pristine.json").read_text())
    edit(doc)
    (folder / "episode.json").write_text(json.dumps(doc))


ANY_TEXT = st.text(st.characters(codec=None, categories=None), max_size=260)


@SETTINGS
@given(name=ANY_TEXT)
def test_any_unicode_name_is_round_tripped_or_refused_as_an_episode_error(tiny, name):
    _rewrite(tiny, lambda d: d["task"].update(object_name=name, receptacle_name="table"))
    try:
        loaded = load_episode(tiny)
    except EpisodeError as error:
        assert error.field == "task.object_name"
        assert (not name.strip()) or len(name) > MAX_NAME_CHARS or text_problem(name, MAX_NAME_CHARS)
        return
    assert loaded.task.object_name == name and text_problem(name, MAX_NAME_CHARS) is None
    name.encode("utf-8")  # a tokenizer can encode it: no lone surrogate got through


@SETTINGS
@given(name=ANY_TEXT)
def test_any_unicode_name_in_memory_is_accepted_or_refused_the_same_way(name):
    try:
        Task("place", "cup", name)
    except EpisodeError as error:
        assert error.path == "Task" and error.field == "receptacle_name"
        return
    name.encode("utf-8")


@SETTINGS
@given(depth=st.integers(0, 3000), brace=st.booleans())
def test_any_nesting_depth_is_parsed_or_refused_never_a_recursion_error(tiny, depth, brace):
    nested = ('{"a": ' * depth + "0" + "}" * depth) if brace else ("[" * depth + "0" + "]" * depth)
    _rewrite(tiny, lambda d: d.update(extras={}))
    text = (tiny / "episode.json").read_text()
    (tiny / "episode.json").write_text(text.replace('"extras": {}', '"extras": {"x": ' + nested + "}"))
    total = 2 + depth  # the manifest object, extras, then the nested value
    try:
        load_episode(tiny)
    except EpisodeError as error:
        assert (error.field, total > MAX_JSON_DEPTH) == ("file", True), str(error)
        return
    assert total <= MAX_JSON_DEPTH


NUMBERS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-(10**420), max_value=10**420),
    st.text(max_size=5),
    st.booleans(),
    st.none(),
)


@SETTINGS
@given(field=st.sampled_from(["fx", "fy", "cx", "cy", "width", "height"]), value=NUMBERS)
def test_any_intrinsics_number_is_accepted_or_refused_by_name(tiny, field, value):
    _rewrite(tiny, lambda d: d["views"][0]["intrinsics"].update({field: value}))
    try:
        load_episode(tiny)
    except EpisodeError as error:
        assert error.field.startswith("views[0].intrinsics"), str(error)


@SETTINGS
@given(row=st.integers(0, 3), col=st.integers(0, 3), value=NUMBERS)
def test_any_pose_entry_is_accepted_or_refused_by_name(tiny, row, col, value):
    _rewrite(tiny, lambda d: d["views"][0]["T_world_cam"][row].__setitem__(col, value))
    try:
        load_episode(tiny)
    except EpisodeError as error:
        assert error.field == "views[0].T_world_cam", str(error)


# -- the in-memory path shares the same limits -----------------------------------------------------
def _views(episode) -> list[View]:
    return [
        View(o.rgb, o.depth, o.intrinsics.matrix, o.T_world_cam, o.base_pose) for o in episode.observations
    ]


def test_make_episode_applies_the_same_image_limit_before_converting_depth():
    episode = synthetic_episode(num_views=2)
    views = _views(episode)
    make_episode(episode.task, "stretch", views)  # the good views pass
    wide = np.zeros((2, MAX_IMAGE_SIDE_PX + 1, 3), np.uint8)
    views[1] = View(
        wide,
        np.zeros((2, MAX_IMAGE_SIDE_PX + 1), np.uint64),
        views[1].intrinsics,
        views[1].T_world_cam,
        views[1].base_pose,
    )
    with pytest.raises(EpisodeError) as info:
        make_episode(episode.task, "stretch", views)
    assert info.value.field == "views[1].rgb" and info.value.problem == image_size_problem(
        MAX_IMAGE_SIDE_PX + 1, 2
    )


@pytest.mark.parametrize(
    "change, field, words",
    [
        (lambda v: {"intrinsics": v.intrinsics.astype(str)}, "views[0].intrinsics", "dtype <U"),
        (
            lambda v: {"intrinsics": [[str(x) for x in row] for row in v.intrinsics]},
            "views[0].intrinsics",
            "got str",
        ),
        (
            lambda v: {"intrinsics": [[10**400, 0, 1], [0, 1, 1], [0, 0, 1]]},
            "views[0].intrinsics",
            "beyond the limit",
        ),
        (
            lambda v: {"intrinsics": {"fx": 10**400, "fy": 1.0, "cx": 1.0, "cy": 1.0}},
            "views[0].intrinsics.fx",
            "limit",
        ),
        (
            lambda v: {"intrinsics": {"fx": "300", "fy": 1.0, "cx": 1.0, "cy": 1.0}},
            "views[0].intrinsics.fx",
            "got str",
        ),
        (lambda v: {"T_world_cam": v.T_world_cam.astype(str)}, "views[0].T_world_cam", "dtype <U"),
        (lambda v: {"T_world_cam": v.T_world_cam.tolist()[:3]}, "views[0].T_world_cam", "list of 4, got 3"),
        (lambda v: {"base_pose": (10**400, 0, 0)}, "views[0].base_pose", "beyond the limit"),
        (lambda v: {"base_pose": ("1", "0", "0")}, "views[0].base_pose", "got str"),
    ],
)
def test_make_episode_refuses_strings_and_absurd_numbers(change, field, words):
    import dataclasses

    episode = synthetic_episode(num_views=1)
    views = _views(episode)
    views[0] = dataclasses.replace(views[0], **change(views[0]))
    with pytest.raises(EpisodeError) as info:
        make_episode(episode.task, "stretch", views)
    assert info.value.field == field and words in info.value.problem, str(info.value)


def test_make_episode_refuses_more_views_than_the_limit():
    episode = synthetic_episode(num_views=1)
    with pytest.raises(EpisodeError, match=f"over the limit of {MAX_VIEWS}"):
        make_episode(episode.task, "stretch", _views(episode) * (MAX_VIEWS + 1))


# -- the console script ------------------------------------------------------------------------------
def test_the_console_script_gives_one_line_and_exit_2_for_each_bad_episode(saved, tmp_path):
    breakers = {
        "symlink": lambda f: ((f / "rgb_0.png").unlink(), (f / "rgb_0.png").symlink_to(saved / "rgb_0.png")),
        "nested": lambda f: _nested(f, 100_000),
        "surrogate": lambda f: _edit(f, lambda d: d["task"].update(object_name="\ud800")),
        "fx": lambda f: _raw_number(f, "fx", "1" + "0" * 400),
        "jpeg": _jpeg,
    }
    env = dict(os.environ, HF_HUB_OFFLINE="1")
    for name, breaker in breakers.items():
        folder = Path(shutil.copytree(saved, tmp_path / name))
        breaker(folder)
        result = subprocess.run(
            [
                sys.executable,
                "-m",
                "unilm_nav.engine.cli",
                "run",
                str(folder),
                "--backend",
                "replay",
                "--answers",
                str(tmp_path / "answers.jsonl"),
                "--out",
                str(tmp_path / "out"),
            ],
            capture_output=True,
            text=True,
            env=env,
            timeout=120,
        )
        lines = result.stderr.strip().splitlines()
        assert result.returncode == 2, (name, result.stderr)
        assert len(lines) == 1 and "Traceback" not in result.stderr, (name, result.stderr)
        assert lines[0].startswith(f"unilm-nav run: {folder}/"), (name, lines[0])


def test_save_refuses_what_load_would_refuse_before_writing_a_file(tmp_path):
    import dataclasses

    episode = synthetic_episode(num_views=1)
    deep: list = []
    for _ in range(MAX_JSON_DEPTH):
        deep = [deep]
    for extras in ({"x": deep}, {"x": "a" * MAX_EPISODE_JSON_BYTES}):
        with pytest.raises(EpisodeError) as info:
            save_episode(dataclasses.replace(episode, extras=extras), tmp_path / "out")
        assert (
            info.value.field == "extras"
            and "the limits are 1,048,576 bytes and 32 levels" in info.value.problem
        )
        assert list((tmp_path / "out").iterdir()) == []
    load_episode(save_episode(dataclasses.replace(episode, extras={"x": [[["fine"]]]}), tmp_path / "out"))


@pytest.mark.parametrize("name", ["episode.json", "rgb_0.png", "depth_1.npy"])
def test_a_fifo_or_device_in_place_of_a_file_is_refused_without_blocking(copy, name):
    (copy / name).unlink()
    os.mkfifo(copy / name)  # reading it would block forever
    with pytest.raises(EpisodeError) as info:
        load_episode(copy)
    assert (Path(info.value.path).name, info.value.field) == (
        name,
        "file",
    ) and "missing" in info.value.problem
    (copy / name).unlink()
    (copy / name).symlink_to("/dev/zero")  # reading it would never end
    with pytest.raises(EpisodeError) as info:
        load_episode(copy)
    assert (Path(info.value.path).name, info.value.field) == (name, "file")
