"""Config files for a command whose config is a dataclass: ``--config FILE.yaml``, dotted overrides
(``--adapter.r 16``), ``--print-config``, and the resolved config as YAML in the run folder.

What a command gives: a :class:`ConfigSchema` (its config dataclass, the keys a file may not set, and
which of its older flags sets which key) and ``add_config_options(parser, schema)`` in its
``register``. What it gets: every leaf field of the dataclass, nested sections included, is a key
of the file (``adapter: {r: 16}``) and a dotted flag (``--adapter.r 16``); ``config_values(args)``
reads both, typed and checked against the field's type hint by jsonargparse (docs/config.md says why
that library); the command merges its older flags over them (a flag wins over the file) and builds
its config with :func:`build_config`. ``config_yaml`` is the resolved config as a file that
``--config`` reads back to the same config.

Safety: YAML is read with a safe loader (jsonargparse's, PyYAML's ``SafeLoader`` with its limit on
alias expansion), and before that every node's tag is checked: a ``!!python/...`` or any other tag
beyond YAML's plain types is refused naming the file and line, so no config file can construct an
object or run code. Every error is a :class:`ConfigFileError` (a ``UserError``: one line, exit 2)
naming the file (or flag) and the key.

Cheap to import: the command's config dataclass loads only when a config file, a dotted flag,
``--print-config`` or the command's ``--help`` is used (:class:`CommandParser`), jsonargparse only for
a file or a dotted flag, so ``unilm-nav parse`` starts as fast as before.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import functools
import json
import os
import re
import tempfile
import typing
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from unilm_nav.errors import UserError
from unilm_nav.registry import nearest

CONFIG_YAML = "config.yaml"  # the resolved config beside a run folder's config.json
OVERRIDE_PREFIX = "config_override:"  # argparse dest of a dotted flag: OVERRIDE_PREFIX + key
MAX_DEPTH = 32  # nesting levels a config file may use (ours use 3)
MAX_VALUES = 10_000  # values a config file may hold once its aliases are expanded (ours hold ~80)
YAML_TAGS = "tag:yaml.org,2002:"  # YAML's own types; within them ``python/...`` is PyYAML's code-running kind


class ConfigFileError(UserError, ValueError):
    """A config file, or a dotted flag, that does not fit the command's config; names file and key."""


@dataclass(frozen=True)
class Leaf:
    """One settable field: its dotted ``key``, resolved type ``hint``, and the dataclass ``owner``
    that declares it under ``name``."""

    key: str
    hint: Any
    owner: type
    name: str


@dataclass(frozen=True, eq=False)  # compared and hashed by identity: one schema per command
class ConfigSchema:
    """What ``command``'s config files hold: the leaf fields of the dataclass ``root``, nested
    dataclass fields as sections. ``skip``: dotted keys (fields or whole sections) a file may not set,
    each with the reason (written by the run, derived from another key, fixed by the benchmark).
    ``flags``: dotted key -> the older flag that sets the same field (help text and conflicts)."""

    command: str
    root: type
    skip: Mapping[str, str] = field(default_factory=dict)
    flags: Mapping[str, str] = field(default_factory=dict)

    @functools.cached_property
    def leaves(self) -> dict[str, Leaf]:
        found: dict[str, Leaf] = {}
        for cls, prefix in self._sections():
            hints = typing.get_type_hints(cls)
            for f in dataclasses.fields(cls):
                key = prefix + f.name
                if key not in self.skip and not _is_section(hints[f.name]):
                    found[key] = Leaf(key, hints[f.name], cls, f.name)
        return found

    @functools.cached_property
    def sections(self) -> dict[str, type]:
        """Dotted section name (``""``: the root) -> its dataclass."""
        return {prefix.rstrip("."): cls for cls, prefix in self._sections()}

    def _sections(self, cls: type | None = None, prefix: str = ""):
        cls = cls or self.root
        yield cls, prefix
        hints = typing.get_type_hints(cls)
        for f in dataclasses.fields(cls):
            key = prefix + f.name
            if key not in self.skip and _is_section(hints[f.name]):
                yield from self._sections(hints[f.name], key + ".")


def _is_section(hint: Any) -> bool:
    return isinstance(hint, type) and dataclasses.is_dataclass(hint)


SchemaFactory = Callable[[], ConfigSchema]


# --- the command line ---------------------------------------------------------------------------------


class CommandParser(argparse.ArgumentParser):
    """A subcommand's parser (``engine.cli`` makes every subcommand one). With a config schema
    (``add_config_options``) its dotted flags are added when first needed: when the arguments hold one
    (``--x.y``), or when help is printed; otherwise it is a plain ``ArgumentParser``."""

    config_schema: SchemaFactory | None = None
    _dotted_flags_added = False

    def parse_known_args(self, args=None, namespace=None):
        dotted = [a.partition("=")[0] for a in args or () if _is_dotted_option(a)]
        if self.config_schema is not None and dotted:
            add_dotted_flags(self)
            known = [o for o in self._option_string_actions if "." in o]
            for option in dotted:
                if option not in known:  # exact only: a config key is never abbreviated
                    near = nearest(option, known)
                    hint = f"; did you mean {near}?" if near else ""
                    self.error(f"unknown config key {option}{hint} (--help lists them; docs/config.md)")
        return super().parse_known_args(args, namespace)

    def format_help(self) -> str:
        if self.config_schema is not None:
            add_dotted_flags(self, docs=True)
        return super().format_help()


def _is_dotted_option(arg: str) -> bool:
    return arg.startswith("--") and "." in arg.partition("=")[0]


class _UsageWithoutConfigKeys(argparse.HelpFormatter):
    """The usage line without the dozens of dotted flags (``--help`` lists them in their groups)."""

    def add_usage(self, usage, actions, groups, prefix=None):
        shown = [a for a in actions if not getattr(a, "config_key", None)]
        super().add_usage(usage, shown, groups, prefix)


def add_config_options(parser: argparse.ArgumentParser, schema: SchemaFactory) -> None:
    """``--config FILE.yaml`` (repeatable: later files win), ``--print-config`` and the dotted flags of
    ``schema`` (a function returning the ``ConfigSchema``, called only when needed) on ``parser``."""
    group = parser.add_argument_group("config file (docs/config.md)")
    group.add_argument(
        "--config",
        action="append",
        metavar="FILE.yaml",
        help="read options from a YAML file of the config's keys (those of --print-config); flags and "
        "--SECTION.KEY overrides win over it; repeatable, a later file wins",
    )
    group.add_argument(
        "--print-config",
        action="store_true",
        help="print the resolved config as YAML and stop (nothing runs): a config file to start from",
    )
    parser.config_schema = schema
    if not isinstance(parser, CommandParser):  # a plain parser (built by hand) has no lazy hook: add them now
        add_dotted_flags(parser)


def add_dotted_flags(parser: argparse.ArgumentParser, docs: bool = False) -> None:
    """One ``--KEY`` flag per leaf (``--adapter.r``; a top-level key only where no older flag sets it),
    grouped by section, values parsed later by :func:`config_values`. ``docs``: fill in their help from
    the dataclasses' docstrings (read only for ``--help``)."""
    schema = parser.config_schema()
    if not getattr(parser, "_dotted_flags_added", False):
        parser.formatter_class = type(
            "ConfigHelpFormatter", (_UsageWithoutConfigKeys, parser.formatter_class), {}
        )
        groups: dict[str, argparse._ArgumentGroup] = {}
        for leaf in schema.leaves.values():
            section = leaf.key.rpartition(".")[0]
            option = f"--{leaf.key}"
            if (not section and leaf.key in schema.flags) or option in parser._option_string_actions:
                continue
            if section not in groups:
                owner = schema.sections[section]
                title = f"{section or 'top-level'} keys ({owner.__name__}; in a config file: {section or 'top level'})"
                groups[section] = parser.add_argument_group(title, _first_sentence(owner))
            action = groups[section].add_argument(
                option,
                dest=OVERRIDE_PREFIX + leaf.key,
                default=argparse.SUPPRESS,
                metavar=_metavar(leaf.hint),
            )
            action.config_key = leaf.key
        parser._dotted_flags_added = True
    if docs:
        for action in parser._actions:
            key = getattr(action, "config_key", None)
            if key and action.help is None:
                action.help = _leaf_help(schema, schema.leaves[key], parser)


def _metavar(hint: Any) -> str:
    names = {int: "INT", float: "FLOAT", str: "STR", bool: "true|false"}
    args = typing.get_args(hint)
    if hint in names:
        return names[hint]
    if type(None) in args and len(args) == 2:
        other = next(a for a in args if a is not type(None))
        return f"{_metavar(other)}|null"
    if typing.get_origin(hint) in (tuple, list):
        return "[...]"
    return "VALUE"


def _leaf_help(schema: ConfigSchema, leaf: Leaf, parser: argparse.ArgumentParser) -> str:
    """The field's docs (``field_docs``); without any, the help of the older flag that sets it."""
    flag = schema.flags.get(leaf.key)
    doc = field_docs(leaf.owner).get(leaf.name, "").replace("%", "%%")
    if not doc and flag in parser._option_string_actions:
        doc = parser._option_string_actions[flag].help or ""
    return f"{doc} (flag: {flag})".strip() if flag else doc


# --- help from the dataclasses' docstrings ------------------------------------------------------------


@functools.lru_cache(maxsize=None)
def field_docs(cls: type) -> dict[str, str]:
    """Field name -> its documentation, from (in this order) ``field(metadata={"help": ...})``, an
    attribute docstring (a string right below the field, as jsonargparse and tyro read them), or the
    clauses of the class docstring that name the field as ````name```` outside parentheses (a clause
    naming more than two fields summarises the class and is left to its group's heading)."""
    import ast
    import inspect
    import textwrap

    docs = {f.name: f.metadata["help"] for f in dataclasses.fields(cls) if "help" in f.metadata}
    try:
        tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
        body = tree.body[0].body if tree.body and isinstance(tree.body[0], ast.ClassDef) else []
    except (OSError, TypeError, SyntaxError):
        body = []
    for node, after in zip(body, body[1:]):
        if (
            isinstance(node, ast.AnnAssign)
            and isinstance(node.target, ast.Name)
            and isinstance(after, ast.Expr)
            and isinstance(after.value, ast.Constant)
            and isinstance(after.value.value, str)
        ):
            docs.setdefault(node.target.id, " ".join(after.value.value.split()))
    names = [f.name for f in dataclasses.fields(cls)]
    from_class: dict[str, list[str]] = {}  # field -> the class docstring's clauses about it
    for clause in _clauses(_own_doc(cls)):
        outside = re.sub(r"\([^()]*\)", "", clause)  # a field named in parentheses is an example
        topics = [name for name in names if f"``{name}``" in outside and name not in docs]
        if len(topics) > 2:  # a summary of the class (its group's heading), not a field's text
            continue
        for name in topics:
            from_class.setdefault(name, []).append(clause.rstrip(";") + ("" if clause.endswith(".") else "."))
    docs.update({name: " ".join(texts).replace("``", "") for name, texts in from_class.items()})
    return docs


def _own_doc(cls: type) -> str:
    """``cls``'s docstring; ``""`` for the signature ``dataclass`` writes when it has none."""
    import inspect

    doc = inspect.getdoc(cls) or ""
    return "" if doc.startswith(f"{cls.__name__}(") else doc


def _clauses(doc: str, marks: str = ".;") -> list[str]:
    """``doc`` cut into sentences and ``;`` clauses (``marks``), never inside parentheses or after "e.g."."""
    text = " ".join(doc.split())
    out, depth, start = [], 0, 0
    for i, char in enumerate(text):
        depth += char == "("
        depth -= char == ")" and depth > 0
        if depth == 0 and char in marks and text[i + 1 : i + 2] == " ":
            if char == "." and re.search(r"(\be\.g|\bi\.e|\bvs)$", text[start:i]):
                continue
            out.append(text[start : i + 1].strip())
            start = i + 2
    out.append(text[start:].strip())
    return [c for c in out if c]


def _first_sentence(cls: type) -> str | None:
    sentences = _clauses(_own_doc(cls), marks=".")
    return sentences[0].replace("``", "").replace("%", "%%") if sentences else None


# --- reading and checking values ----------------------------------------------------------------------


@dataclass
class ConfigValues:
    """The keys a command's config files and dotted flags set: ``values`` (dotted key -> typed value)
    and ``sources`` (dotted key -> the file or flag that set it, for error messages)."""

    values: dict[str, Any] = field(default_factory=dict)
    sources: dict[str, str] = field(default_factory=dict)
    from_flags: set[str] = field(default_factory=set)  # the keys the command's older flags set last

    def set(self, key: str, value: Any, source: str) -> None:
        self.values[key] = value
        self.sources[key] = source
        self.from_flags.discard(key)

    def given(self) -> bool:
        return bool(self.values)

    @contextlib.contextmanager
    def blaming(self, *keys: str, flags: Mapping[str, str] | None = None):
        """Inside: an input error (``UserError``, ``ValueError``) raised while these values are used
        becomes a ``ConfigFileError`` naming the files and dotted flags that set ``keys`` (a key, or a
        section ending in ``.``; ``""``: every key), those the message mentions (by name or by their
        older flag, ``flags``) if any; set only by the command's older flags, it goes up unchanged (its
        message names the flag)."""
        try:
            yield
        except ConfigFileError:
            raise
        except (UserError, ValueError, TypeError) as error:
            message = _one_line(error, limit=4000)
            suspects = [
                k
                for k in self.values
                if k not in self.from_flags
                and any(k == w or (w.endswith(".") or not w) and k.startswith(w) for w in keys)
            ]
            named = [k for k in suspects if _mentions(message, k, (flags or {}).get(k))]
            blamed = [f"{self.sources[k]}: {k}" for k in named or suspects]
            if not blamed:
                raise
            raise ConfigFileError(f"{message} (set by {'; '.join(blamed)})") from None

    def merge_flags(self, flags: Mapping[str, Any], names: Mapping[str, str]) -> None:
        """The command's older flags over these values: ``flags`` (dotted key -> value, only those given)
        win over a file; a flag and a dotted flag that set one key to different values are refused."""
        for key, value in flags.items():
            source = self.sources.get(key, "")
            if source.startswith("--") and self.values[key] != value:
                raise ConfigFileError(
                    f"{names.get(key, key)} {_shown(value)} and {source} {_shown(self.values[key])} both set "
                    f"{key}; give one"
                )
            self.set(key, value, names.get(key, key))
            self.from_flags.add(key)


def switch_off(given: bool) -> bool | None:
    """A ``--no-X`` switch's value for its key: ``False`` when given, ``None`` (left out) otherwise."""
    return False if given else None


def switch_on(given: bool) -> bool | None:
    """A ``--X`` switch's value for its key: ``True`` when given, ``None`` (left out) otherwise."""
    return True if given else None


def as_tuple(value) -> tuple | None:
    """A repeatable flag's list as the config's tuple (``None`` when left out)."""
    return None if value is None else tuple(value)


def given_flags(
    args,
    flags: Mapping[str, str],
    dests: Mapping[str, str] | None = None,
    convert: Mapping[str, Any] | None = None,
) -> dict:
    """The command's older flags that were given, by config key (those left out are ``None`` in ``args``):
    a key's argparse dest is ``dests[key]`` or its flag's name, and ``convert[key]`` turns the parsed
    value into the config's (``switch_on``, ``switch_off``, ``as_tuple``, or the command's own)."""
    given = {}
    for key, flag in flags.items():
        value = getattr(args, (dests or {}).get(key) or flag[2:].replace("-", "_"), None)
        if convert and key in convert:
            value = convert[key](value)
        if value is not None:
            given[key] = value
    return given


def _mentions(message: str, key: str, flag: str | None) -> bool:
    name = key.rpartition(".")[2]
    return (
        key in message
        or bool(re.search(rf"\b{re.escape(name)}\b", message))
        or bool(flag and flag in message)
    )


def _shown(value: Any) -> str:
    return json.dumps(_plain(value)) if not isinstance(value, str) else repr(value)


def config_values(schema: ConfigSchema, args: argparse.Namespace) -> ConfigValues:
    """The values set by ``args.config`` files (in order: a later file wins) and then by the dotted
    flags in ``args``, each typed and checked; ``ConfigFileError`` naming the file or flag and key."""
    found = ConfigValues()
    for path in getattr(args, "config", None) or ():
        for key, value in read_config_file(schema, path).items():
            found.set(key, value, str(path))
    for dest, raw in vars(args).items():
        if dest.startswith(OVERRIDE_PREFIX):
            key = dest[len(OVERRIDE_PREFIX) :]
            found.set(key, _typed_flag(schema, key, raw), f"--{key}")
    return found


def read_config_file(schema: ConfigSchema, path: str | os.PathLike) -> dict[str, Any]:
    """The dotted keys and typed values of the YAML file ``path``, checked against ``schema``."""
    text = _read_text(path)
    _check_plain_yaml(text, path)
    from jsonargparse import get_loader

    try:
        data = get_loader("yaml")(text)
    except Exception as error:  # noqa: BLE001 - yaml's errors have no common base with the alias limit's
        raise ConfigFileError(f"{path}: not a YAML config file ({_one_line(error)})") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigFileError(
            f"{path}: a config file is a mapping of keys (as `unilm-nav {schema.command} --print-config` "
            f"prints), got a {type(data).__name__}"
        )
    flat = _flatten(schema, data, path)
    return {key: _typed_value(schema, key, value, path) for key, value in flat.items()}


def _read_text(path: str | os.PathLike) -> str:
    file = Path(path)
    if not file.is_file():
        what = "is a folder, not a file" if file.is_dir() else "does not exist"
        raise ConfigFileError(f"--config {path}: {what}")
    try:
        return file.read_text(encoding="utf-8")
    except UnicodeDecodeError as error:
        raise ConfigFileError(f"{path}: not UTF-8 text ({error.reason} at byte {error.start})") from None
    except OSError as error:
        raise ConfigFileError(f"--config {path}: cannot be read ({error.strerror})") from None


def _check_plain_yaml(text: str, path) -> None:
    """Refuse a syntax error, a tag beyond YAML's own types, a key given twice, nesting deeper than
    ``MAX_DEPTH`` and more than ``MAX_VALUES`` values once aliases are expanded, naming the line.

    ``yaml.compose`` builds nodes only (no constructor runs), so this pass is safe on any input; sizes
    are counted once per node, so an alias bomb is refused without being expanded."""
    import yaml

    try:
        root = yaml.compose(text, Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader))
    except yaml.YAMLError as error:
        raise ConfigFileError(f"{path}: not YAML ({_one_line(error)})") from None
    sizes: dict[int, int | None] = {}  # by node id: its values with aliases expanded (None: being counted)

    def size(node, depth: int) -> int:
        line = node.start_mark.line + 1
        if id(node) in sizes:
            if sizes[id(node)] is None:
                raise ConfigFileError(f"{path}: line {line}: an alias inside the value it names")
            return sizes[id(node)]
        if depth > MAX_DEPTH:
            raise ConfigFileError(f"{path}: line {line}: nested deeper than {MAX_DEPTH} levels")
        tag = node.tag or ""
        if not tag.startswith(YAML_TAGS) or tag.startswith(YAML_TAGS + "python/"):
            raise ConfigFileError(
                f"{path}: line {line}: the tag {tag.replace(YAML_TAGS, '!!')!r} is refused: "
                "a config file holds plain values only (no tag builds an object or runs code)"
            )
        sizes[id(node)] = None
        total = 1
        if isinstance(node, yaml.MappingNode):
            seen = set()
            for key, value in node.value:
                if isinstance(key, yaml.ScalarNode):
                    if key.value in seen:
                        raise ConfigFileError(
                            f"{path}: line {key.start_mark.line + 1}: key {key.value!r} given twice"
                        )
                    seen.add(key.value)
                total += size(key, depth + 1) + size(value, depth + 1)
        elif isinstance(node, yaml.SequenceNode):
            total += sum(size(item, depth + 1) for item in node.value)
        if total > MAX_VALUES:
            raise ConfigFileError(
                f"{path}: line {line}: more than {MAX_VALUES} values once its aliases are expanded"
            )
        sizes[id(node)] = total
        return total

    if root is not None:
        size(root, 0)


def _flatten(schema: ConfigSchema, data: dict, path, prefix: str = "") -> dict[str, Any]:
    flat: dict[str, Any] = {}
    for name, value in data.items():
        key = f"{prefix}{name}"
        if key in schema.skip:
            raise ConfigFileError(f"{path}: {key!r} cannot be set in a config file: {schema.skip[key]}")
        if key in schema.sections:
            if not isinstance(value, dict):
                raise ConfigFileError(
                    f"{path}: {key!r} is a section ({schema.sections[key].__name__}): give its keys as a "
                    f"mapping ({key}: {{KEY: VALUE}}), got {_shown(value)}"
                )
            flat.update(_flatten(schema, value, path, key + "."))
        elif key in schema.leaves:
            flat[key] = value
        else:
            raise ConfigFileError(f"{path}: {_unknown_key(schema, key)}")
    return flat


def _unknown_key(schema: ConfigSchema, key: str) -> str:
    by_flag = {flag.lstrip("-").replace("-", "_"): k for k, flag in schema.flags.items()}
    alias = by_flag.get(str(key).replace("-", "_"))
    if alias:
        hint = f"; did you mean {alias!r} (the key of {schema.flags[alias]})?"
    else:
        near = nearest(key, [*schema.leaves, *(s for s in schema.sections if s)])
        hint = f"; did you mean {near!r}?" if near else ""
    return (
        f"unknown key {key!r}{hint} (`unilm-nav {schema.command} --print-config` prints every key; "
        "docs/config.md)"
    )


@functools.lru_cache(maxsize=None)
def _typed_parser(schema: ConfigSchema):
    """A jsonargparse parser with one typed option per leaf: the one place values meet type hints."""
    from jsonargparse import ArgumentParser

    parser = ArgumentParser(
        prog=f"unilm-nav {schema.command}", exit_on_error=False, default_env=False, add_help=False
    )
    for leaf in schema.leaves.values():
        parser.add_argument(f"--{leaf.key}", type=leaf.hint)
    return parser


def _typed_value(schema: ConfigSchema, key: str, value: Any, path) -> Any:
    from jsonargparse import ArgumentError

    parser = _typed_parser(schema)
    nested: dict = {}
    *sections, name = key.split(".")
    inner = nested
    for section in sections:
        inner = inner.setdefault(section, {})
    inner[name] = value
    try:
        return parser.parse_object(nested, defaults=False)[key]
    except (ArgumentError, TypeError, ValueError, KeyError) as error:
        raise ConfigFileError(f"{path}: {key}: {_type_problem(error)}") from None


def _typed_flag(schema: ConfigSchema, key: str, raw: str) -> Any:
    from jsonargparse import ArgumentError

    try:
        return _typed_parser(schema).parse_args([f"--{key}={raw}"], defaults=False)[key]
    except (ArgumentError, TypeError, ValueError, KeyError) as error:
        raise ConfigFileError(f"--{key} {raw!r}: {_type_problem(error)}") from None


def _type_problem(error: Exception) -> str:
    """jsonargparse's message about one value, as one short line (``expected int, got 'eight'``)."""
    text = " ".join(str(error).split())
    text = re.sub(r'^Parser key "[^"]*":\s*', "", text)
    union = re.search(r"Union subtypes Subtypes: \[(.*?)\] Errors: .* Given value: (.*)$", text)
    if union:
        kinds = re.sub(r"<class '([\w.]+)'>", r"\1", union.group(1)).replace("NoneType", "null")
        return _one_line(f"expected one of {kinds}, got {union.group(2)}")
    text = re.sub(
        r"Expected a <class '([\w.]+)'>\. Got value: (.*?)(?=$| - )", r"expected \1, got '\2'", text
    )
    text = re.sub(r"<class '([\w.]+)'>", r"\1", text)
    return _one_line(text, limit=300)


def _one_line(error: object, limit: int = 200) -> str:
    text = " ".join(str(error).split()).replace('in "<unicode string>", ', "at ")
    return text if len(text) <= limit else text[: limit - 3] + "..."


# --- building the config ------------------------------------------------------------------------------


def build_config(
    schema: ConfigSchema,
    found: ConfigValues,
    base: Any = None,
    fixed: Mapping[str, Any] | None = None,
) -> Any:
    """``base`` (an instance of ``schema.root``; ``None``: its defaults) with ``found``'s values set and
    the ``fixed`` ones (dotted key -> value the command computed, e.g. a derived field) on top.

    A dataclass that refuses its values (``__post_init__``) is a ``ConfigFileError`` naming the file or
    flag and the keys of that section they set; when only the command's older flags set them, the
    dataclass's own error goes up unchanged (its message names the field, argparse named the flag)."""
    return _build(schema, schema.root, "", base, found, dict(fixed or {}))


def _build(schema, cls, prefix, base, found: ConfigValues, fixed: dict) -> Any:
    hints = typing.get_type_hints(cls)
    kwargs = {}
    for f in dataclasses.fields(cls):
        key = prefix + f.name
        if key in fixed:
            kwargs[f.name] = fixed[key]
        elif key in schema.sections and key not in schema.skip:
            inner = key + "."
            if base is not None or any(k.startswith(inner) for k in [*found.values, *fixed]):
                kwargs[f.name] = _build(
                    schema,
                    hints[f.name],
                    inner,
                    None if base is None else getattr(base, f.name),
                    found,
                    fixed,
                )
        elif key in found.values:
            kwargs[f.name] = found.values[key]
    with found.blaming(prefix, flags=schema.flags):  # the keys of this section, nested ones too
        return dataclasses.replace(base, **kwargs) if base is not None else cls(**kwargs)


def run_then_write_config_yaml(
    schema: ConfigSchema, config: Any, folder: str | os.PathLike, run: Callable[[], Any]
):
    """``run()``, then ``folder/config.yaml`` if the run wrote its ``config.json`` (so never for a start
    it refused), also when ``run`` raised or was interrupted; that write never hides ``run``'s error."""
    before = file_stamp(Path(folder) / "config.json")
    try:
        result = run()
    except BaseException:
        with contextlib.suppress(OSError):
            write_config_yaml_if_run_wrote(schema, config, folder, before)
        raise
    write_config_yaml_if_run_wrote(schema, config, folder, before)
    return result


# --- the resolved config as YAML ----------------------------------------------------------------------


def config_dict(schema: ConfigSchema, config: Any) -> dict:
    """The leaves of ``config`` as a nested mapping of plain values (tuples as lists), in field order."""
    out: dict = {}
    for leaf in schema.leaves.values():
        value: Any = config
        for name in leaf.key.split("."):
            value = getattr(value, name)
        inner = out
        for section in leaf.key.split(".")[:-1]:
            inner = inner.setdefault(section, {})
        inner[leaf.name] = _plain(value)
    return out


def _plain(value: Any) -> Any:
    return json.loads(json.dumps(value))


def config_yaml(schema: ConfigSchema, config: Any) -> str:
    """``config`` as the YAML file ``--config`` reads back to the same config, with a two-line header."""
    import yaml

    header = (
        f"# unilm-nav {schema.command}: the resolved config (docs/config.md).\n"
        f"# Run it again with: unilm-nav {schema.command} --config THIS_FILE (flags win over it)\n"
    )
    values = config_dict(schema, config)
    flat = not any(isinstance(value, (dict, list)) for value in values.values())  # one key a line, then
    body = yaml.safe_dump(
        values, sort_keys=False, allow_unicode=True, width=110, default_flow_style=False if flat else None
    )
    return header + body


def write_text_atomic(path: Path, text: str) -> None:
    """``text`` into ``path`` through a temporary file in the same folder and a rename: a reader sees the
    old file or the new one, never half of one."""
    path = Path(path)
    handle, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(handle, "w", encoding="utf-8") as stream:
            stream.write(text)
        os.replace(temporary, path)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise


def file_stamp(path: Path) -> tuple | None:
    """What tells a rewritten file from the one there before (``None``: no file)."""
    try:
        stat = Path(path).stat()
    except OSError:
        return None
    return (stat.st_ino, stat.st_mtime_ns, stat.st_size)


def write_config_yaml_if_run_wrote(
    schema: ConfigSchema, config: Any, folder: str | os.PathLike, before: tuple | None
) -> Path | None:
    """``folder/config.yaml`` once the run wrote its ``config.json`` (its stamp differs from ``before``,
    taken at the start): a start that was refused, or that removed what it wrote, leaves none."""
    folder = Path(folder)
    now = file_stamp(folder / "config.json")
    if now is None or now == before:
        return None
    write_text_atomic(folder / CONFIG_YAML, config_yaml(schema, config))
    return folder / CONFIG_YAML


__all__ = [
    "CONFIG_YAML",
    "CommandParser",
    "ConfigFileError",
    "ConfigSchema",
    "ConfigValues",
    "add_config_options",
    "build_config",
    "config_dict",
    "config_values",
    "config_yaml",
    "field_docs",
    "file_stamp",
    "read_config_file",
    "run_then_write_config_yaml",
    "write_config_yaml_if_run_wrote",
    "write_text_atomic",
]
