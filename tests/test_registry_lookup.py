"""``unilm_nav.registry.lookup``: any name is found or refused with the nearest valid name, and every
registry's getter refuses a typo with an ``UnknownNameError`` (a ``KeyError`` and a ``UserError``)."""

from __future__ import annotations

import difflib
import pickle

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from unilm_nav.errors import UserError
from unilm_nav.registry import SUGGESTION_CUTOFF, UnknownNameError, lookup, nearest

_NAMES = st.text(alphabet="abcdefgh-_.0", min_size=1, max_size=12)


def _ratio(candidate: str, name: str) -> float:
    """difflib's similarity as ``get_close_matches`` measures it (the candidate is sequence 1)."""
    return difflib.SequenceMatcher(None, candidate, name).ratio()


@st.composite
def _registry_and_name(draw):
    registry = draw(st.dictionaries(_NAMES, st.integers(), min_size=1, max_size=8))
    key = draw(st.sampled_from(sorted(registry)))
    edit = draw(st.sampled_from(["exact", "drop", "add", "swap", "any"]))
    if edit == "exact":
        name = key
    elif edit == "drop":
        i = draw(st.integers(0, len(key) - 1))
        name = key[:i] + key[i + 1 :]
    elif edit == "add":
        i = draw(st.integers(0, len(key)))
        name = key[:i] + draw(st.sampled_from("abz-")) + key[i:]
    elif edit == "swap" and len(key) > 1:
        i = draw(st.integers(0, len(key) - 2))
        name = key[:i] + key[i + 1] + key[i] + key[i + 2 :]
    else:
        name = draw(st.text(max_size=14))
    return registry, name


@settings(max_examples=400, deadline=None)
@given(_registry_and_name())
def test_a_name_is_found_or_refused_with_the_nearest_valid_name(case):
    registry, name = case
    if name in registry:
        assert lookup(name, registry, "widget") == registry[name]
        return
    with pytest.raises(UnknownNameError) as info:
        lookup(name, registry, "widget")
    error = info.value
    best = max(_ratio(key, name) for key in registry)
    if best < SUGGESTION_CUTOFF:
        assert error.suggestion is None
        assert "did you mean" not in str(error)
    else:
        assert error.suggestion in registry
        assert _ratio(error.suggestion, name) == best  # none is nearer
        assert f"; did you mean {error.suggestion!r}?" in str(error)
    assert str(error).startswith(f"unknown widget {name!r}")
    assert str(error).endswith("Valid names: " + ", ".join(sorted(registry)))
    assert error.valid == tuple(sorted(registry)) and error.name == name and error.kind == "widget"


def test_the_error_is_a_key_error_and_a_user_error_printed_without_quotes():
    with pytest.raises(KeyError) as info:
        lookup("replai", {"replay": 1, "vllm": 2}, "backend")
    error = info.value
    assert isinstance(error, UserError)
    assert str(error) == "unknown backend 'replai'; did you mean 'replay'? Valid names: replay, vllm"
    assert error.args[0] == str(error)  # callers re-raise error.args[0] as their own message
    copy = pickle.loads(pickle.dumps(error))  # multiprocessing workers send it back
    assert type(copy) is UnknownNameError and str(copy) == str(error) and copy.suggestion == "replay"


def test_nothing_close_gets_no_suggestion_and_an_unhashable_name_is_refused_too():
    with pytest.raises(UnknownNameError, match=r"^unknown robot 'zzz'\. Valid names: b2z1, stretch$"):
        lookup("zzz", {"stretch": 1, "b2z1": 2}, "robot")
    with pytest.raises(UnknownNameError, match=r"unknown robot \['stretch'\]"):
        lookup(["stretch"], {"stretch": 1}, "robot")
    assert nearest("strech", ["stretch", "b2z1"]) == "stretch" and nearest("q", ["stretch"]) is None


def test_a_registry_may_raise_its_own_subclass():
    class UnknownGadgetError(UnknownNameError, ValueError):
        pass

    with pytest.raises(ValueError) as info:
        lookup("gizmo", {"gadget": 1}, "gadget", error=UnknownGadgetError)
    assert isinstance(info.value, (KeyError, UnknownGadgetError))


# --- every registry's getter ------------------------------------------------------------------------


def _pipeline_preset(name):
    from unilm_nav.engine.pipeline_config import get_preset

    return get_preset(name)


def _robot(name):
    from unilm_nav.engine.robots import get_robot

    return get_robot(name)


def _backend(name):
    from unilm_nav.engine.backends.base import load_backend_class

    return load_backend_class(name)


def _stage(name):
    from unilm_nav.engine.pipeline_config import check_stage

    return check_stage(name)


def _tuning_preset(name):
    from unilm_nav.finetune.presets import get_preset

    return get_preset(name)


def _scene_family(name):
    from unilm_nav.data_gen.scenes.registry import get_family

    return get_family(name)


def _baseline(name):
    from unilm_nav.eval.baselines import get_baseline

    return get_baseline(name)


def _split(name):
    from unilm_nav.eval.splits import get_split

    return get_split(name)


# getter, a valid name, a typo of it
GETTERS = {
    "pipeline preset": (_pipeline_preset, "zoom_snap_repair", "zoom_snap_repiar"),
    "robot": (_robot, "stretch", "strech"),
    "backend": (_backend, "replay", "replai"),
    "stage": (_stage, "affordance", "afordance"),
    "tuning preset": (_tuning_preset, "lora-tiny", "lora-tinny"),
    "scene family": (_scene_family, "kitchen", "kitchn"),
    "baseline": (_baseline, "oracle", "oracel"),
    "benchmark split": (_split, "smoke", "smok"),
}


@pytest.mark.parametrize("kind", GETTERS)
def test_each_registry_getter_refuses_a_typo_with_the_nearest_name(kind):
    getter, valid, typo = GETTERS[kind]
    assert getter(valid) is not None
    with pytest.raises(UnknownNameError) as info:
        getter(typo)
    error = info.value
    assert isinstance(error, KeyError) and isinstance(error, UserError)
    assert error.suggestion == valid and valid in error.valid and error.kind == kind
    assert repr(typo) in str(error) and all(name in str(error) for name in error.valid)
    with pytest.raises(UnknownNameError) as info:
        getter("no-such-name-at-all")
    assert info.value.suggestion is None
