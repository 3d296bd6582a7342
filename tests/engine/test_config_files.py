"""``engine.config_files`` on a small config of its own: keys, typed values, the errors that name the
file and key, safe loading, the merge order, the YAML round trip, help from docstrings, and the lazy
parser that keeps ``unilm-nav parse`` from importing jsonargparse."""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

import pytest
from unilm_nav.engine.config_files import (
    CONFIG_YAML,
    CommandParser,
    ConfigFileError,
    ConfigSchema,
    ConfigValues,
    add_config_options,
    build_config,
    config_dict,
    config_values,
    config_yaml,
    field_docs,
    file_stamp,
    read_config_file,
    run_then_write_config_yaml,
    write_config_yaml_if_run_wrote,
)

from unilm_nav.errors import UserError


@dataclass(frozen=True)
class Inner:
    """A section. ``names`` are the names it keeps; ``scale`` (``None``: unscaled) multiplies."""

    rank: int = 4
    """The rank, 1 or more (an attribute docstring)."""
    scale: float | None = None
    names: tuple[str, ...] = ("a",)
    pairs: tuple[tuple[str, float], ...] = ()

    def __post_init__(self) -> None:
        if self.rank < 1:
            raise ValueError(f"Inner.rank must be at least 1, got {self.rank}")


@dataclass(frozen=True)
class Outer:
    """The root config. ``flag`` turns it on."""

    name: str = "x"
    flag: bool = False
    count: int = field(default=2, metadata={"help": "how many (metadata help)"})
    inner: Inner = field(default_factory=Inner)
    written: str = ""


SCHEMA = ConfigSchema(
    command="toy", root=Outer, skip={"written": "the run writes it"}, flags={"name": "--name"}
)


def _file(tmp_path: Path, text: str, name: str = "c.yaml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def test_the_keys_are_the_leaf_fields_and_the_sections_the_nested_dataclasses():
    assert list(SCHEMA.leaves) == [
        "name",
        "flag",
        "count",
        "inner.rank",
        "inner.scale",
        "inner.names",
        "inner.pairs",
    ]
    assert SCHEMA.sections == {"": Outer, "inner": Inner}


def test_a_file_is_read_into_typed_values_by_dotted_key(tmp_path):
    path = _file(
        tmp_path,
        "name: y\nflag: true\ninner:\n  rank: 8\n  scale: 1e-3\n  names: [b, c]\n  pairs: [[p, 2]]\n",
    )
    assert read_config_file(SCHEMA, path) == {
        "name": "y",
        "flag": True,
        "inner.rank": 8,
        "inner.scale": 0.001,  # jsonargparse's loader reads 1e-3 as a float (YAML 1.1 would not)
        "inner.names": ("b", "c"),
        "inner.pairs": (("p", 2.0),),
    }
    assert read_config_file(SCHEMA, _file(tmp_path, "# nothing\n", "empty.yaml")) == {}


@pytest.mark.parametrize(
    ("text", "named"),
    [
        ("inner:\n  rnak: 3\n", ("unknown key 'inner.rnak'", "did you mean 'inner.rank'")),
        ("nmae: y\n", ("unknown key 'nmae'", "did you mean 'name'")),
        ("inner: 3\n", ("'inner' is a section (Inner)",)),
        ("written: y\n", ("'written' cannot be set in a config file: the run writes it",)),
        ("inner:\n  rank: eight\n", ("inner.rank: expected int, got 'eight'",)),
        ("inner:\n  rank: 2.5\n", ("inner.rank:",)),
        ("flag: maybe\n", ("flag:",)),
        ("inner:\n  names: b\n", ("inner.names:",)),
        ("inner:\n  pairs: [[p, x]]\n", ("inner.pairs:",)),
        ("- 1\n- 2\n", ("a config file is a mapping of keys", "got a list")),
        ("name: [unclosed\n", ("not YAML",)),
        ("name: a\nname: b\n", ("line 2: key 'name' given twice",)),
        ("name: !!python/name:os.system\n", ("line 1: the tag '!!python/name:os.system' is refused",)),
        ("name: !local x\n", ("the tag '!local' is refused",)),
    ],
)
def test_a_bad_file_is_one_line_naming_the_file_and_the_key(tmp_path, text, named):
    path = _file(tmp_path, text)
    with pytest.raises(ConfigFileError) as refused:
        read_config_file(SCHEMA, path)
    message = str(refused.value)
    assert message.startswith(f"{path}: ") and "\n" not in message, message
    for part in named:
        assert part in message, (part, message)


def test_a_python_tag_is_refused_before_anything_is_constructed(tmp_path):
    marker = tmp_path / "ran"
    for text in (
        f"name: !!python/object/apply:os.system ['touch {marker}']\n",
        f"inner:\n  names: !!python/object/new:subprocess.check_call [[touch, '{marker}']]\n",
    ):
        with pytest.raises(ConfigFileError, match="is refused"):
            read_config_file(SCHEMA, _file(tmp_path, text))
    assert not marker.exists()


def test_an_alias_bomb_deep_nesting_and_a_missing_file_are_refused(tmp_path):
    rows = ['a: &a ["x","x","x","x","x","x","x","x","x","x"]']
    rows += [f"{b}: &{b} [{', '.join(['*' + a] * 10)}]" for a, b in zip("abcd", "bcde")]
    with pytest.raises(ConfigFileError, match="more than 10000 values once its aliases are expanded"):
        read_config_file(SCHEMA, _file(tmp_path, "\n".join(rows) + "\n"))
    with pytest.raises(ConfigFileError, match="nested deeper than 32 levels"):
        read_config_file(SCHEMA, _file(tmp_path, "name: " + "[" * 40 + "]" * 40 + "\n"))
    with pytest.raises(ConfigFileError, match=r"--config .*nope\.yaml: does not exist"):
        read_config_file(SCHEMA, tmp_path / "nope.yaml")
    with pytest.raises(ConfigFileError, match="is a folder, not a file"):
        read_config_file(SCHEMA, tmp_path)


def _args(**values) -> argparse.Namespace:
    return argparse.Namespace(**values)


def test_later_files_win_then_dotted_flags_then_the_commands_own_flags(tmp_path):
    first = _file(tmp_path, "name: one\ninner: {rank: 3, scale: 2}\n", "a.yaml")
    second = _file(tmp_path, "inner: {rank: 5}\n", "b.yaml")
    args = _args(config=[str(first), str(second)], **{"config_override:inner.scale": "0.5"})
    found = config_values(SCHEMA, args)
    assert found.values == {"name": "one", "inner.rank": 5, "inner.scale": 0.5}
    assert found.sources == {"name": str(first), "inner.rank": str(second), "inner.scale": "--inner.scale"}
    found.merge_flags({"name": "flagged"}, SCHEMA.flags)
    config = build_config(SCHEMA, found)
    assert config == Outer(name="flagged", inner=Inner(rank=5, scale=0.5))
    with pytest.raises(ConfigFileError, match=r"--name 'z' and --inner.scale 0.5 both set"):
        found.merge_flags({"inner.scale": "z"}, {"inner.scale": "--name"})


def test_a_value_the_dataclass_refuses_names_the_file_and_key_and_a_flags_error_stays_its_own(tmp_path):
    path = _file(tmp_path, "inner:\n  rank: 0\n")
    found = config_values(SCHEMA, _args(config=[str(path)]))
    with pytest.raises(ConfigFileError) as refused:
        build_config(SCHEMA, found)
    assert str(refused.value) == f"Inner.rank must be at least 1, got 0 (set by {path}: inner.rank)"
    flags_only = ConfigValues()
    flags_only.merge_flags({"inner.rank": 0}, {"inner.rank": "--rank"})
    with pytest.raises(ValueError, match="Inner.rank must be at least 1") as plain:
        build_config(SCHEMA, flags_only)
    assert not isinstance(plain.value, ConfigFileError)
    with pytest.raises(ConfigFileError, match=r"got -1 \(set by --inner.rank: inner.rank\)$"):
        build_config(SCHEMA, config_values(SCHEMA, _args(**{"config_override:inner.rank": "-1"})))


def test_a_base_keeps_what_no_file_sets_and_the_yaml_reads_back_to_the_same_config(tmp_path):
    base = Outer(name="base", count=7, inner=Inner(rank=9, names=("q",)))
    found = config_values(SCHEMA, _args(config=[str(_file(tmp_path, "inner: {scale: 3}\n"))]))
    config = build_config(SCHEMA, found, base=base, fixed={"written": "by the run"})
    assert config == Outer(
        name="base", count=7, inner=Inner(rank=9, scale=3.0, names=("q",)), written="by the run"
    )
    text = config_yaml(SCHEMA, config)
    assert text.startswith("# unilm-nav toy: the resolved config") and "written" not in text
    back = config_values(SCHEMA, _args(config=[str(_file(tmp_path, text, "back.yaml"))]))
    assert build_config(SCHEMA, back, fixed={"written": "by the run"}) == config
    assert config_dict(SCHEMA, config)["inner"] == {"rank": 9, "scale": 3.0, "names": ["q"], "pairs": []}


def test_help_comes_from_metadata_attribute_docstrings_and_the_class_docstring():
    assert field_docs(Inner) == {
        "rank": "The rank, 1 or more (an attribute docstring).",
        "names": "names are the names it keeps.",
        "scale": "scale (None: unscaled) multiplies.",
    }
    assert field_docs(Outer) == {"count": "how many (metadata help)", "flag": "flag turns it on."}


def _parser() -> argparse.ArgumentParser:
    top = argparse.ArgumentParser(prog="unilm-nav")
    commands = top.add_subparsers(dest="command", parser_class=CommandParser)
    toy = commands.add_parser("toy")
    toy.add_argument("--name", help="the name flag")
    add_config_options(toy, lambda: SCHEMA)
    return top


def test_the_dotted_flags_are_added_only_when_used_or_asked_for(capsys):
    top = _parser()
    toy = top._subparsers._group_actions[0].choices["toy"]
    assert "--inner.rank" not in toy._option_string_actions
    assert not vars(top.parse_args(["toy", "--name", "n"])).get("config_override:inner.rank")
    args = top.parse_args(["toy", "--inner.rank", "3", "--inner.names=[b]"])
    assert (getattr(args, "config_override:inner.rank"), getattr(args, "config_override:inner.names")) == (
        "3",
        "[b]",
    )
    assert toy._option_string_actions["--name"].help == "the name flag"  # a key with a flag keeps the flag
    assert "--flag" in toy._option_string_actions and "--written" not in toy._option_string_actions
    with pytest.raises(SystemExit) as stopped:
        top.parse_args(["toy", "--inner.rnak", "3"])
    assert stopped.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].endswith(
        "unknown config key --inner.rnak; did you mean --inner.rank? (--help lists them; docs/config.md)"
    )
    assert "--inner.rank" not in " ".join(err[:-1]), "the usage line leaves the dotted flags to --help"
    help_text = toy.format_help()
    assert "The rank, 1 or more (an attribute docstring)." in help_text and "inner keys (Inner" in help_text
    assert "A section." in help_text  # the section's first sentence heads its group


def test_the_yaml_is_written_only_once_the_run_wrote_its_config_json(tmp_path):
    config = Outer()
    assert write_config_yaml_if_run_wrote(SCHEMA, config, tmp_path, None) is None  # no config.json
    (tmp_path / "config.json").write_text("{}")
    before = file_stamp(tmp_path / "config.json")
    assert write_config_yaml_if_run_wrote(SCHEMA, config, tmp_path, before) is None  # not rewritten: refused
    assert not (tmp_path / CONFIG_YAML).exists()

    def failing_run():
        (tmp_path / "config.json").unlink()
        (tmp_path / "config.json").write_text(json.dumps({"run": 2}))
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_then_write_config_yaml(SCHEMA, config, tmp_path, failing_run)
    assert (tmp_path / CONFIG_YAML).read_text() == config_yaml(SCHEMA, config)
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


def test_config_file_error_is_a_user_error():
    assert issubclass(ConfigFileError, UserError) and issubclass(ConfigFileError, ValueError)


def test_parse_and_help_import_neither_jsonargparse_nor_a_commands_config():
    """The console script's quick paths stay quick: no config machinery until a config is used."""
    code = (
        "import sys, contextlib, io\n"
        "from unilm_nav.engine.cli import main\n"
        "with contextlib.redirect_stdout(io.StringIO()):\n"
        "    main(['parse', '--format', 'qwen3-vl', '--width', '480', '--height', '640'])\n"
        "    try:\n"
        "        main(['--help'])\n"
        "    except SystemExit:\n"
        "        pass\n"
        "print(sorted(m for m in ('jsonargparse', 'unilm_nav.eval.runner', 'torch') if m in sys.modules))\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", code],
        input='[{"point_2d": [512, 300]}]',
        capture_output=True,
        text=True,
        timeout=300,
        env=dict(os.environ),
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip().splitlines()[-1] == "[]"
