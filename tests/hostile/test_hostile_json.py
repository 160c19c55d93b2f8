"""Hostile JSON: params, landmarks and keys files, by hand and by hypothesis."""

from __future__ import annotations

import json

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from .conftest import HUSKY

DEEP_LIST = "[" * 100_000 + "]" * 100_000
DEEP_DICT = '{"a":' * 50_000 + "1" + "}" * 50_000
HUGE_INT = "9" * 400


def _params(value: str) -> str:
    return '{"format_version": 1, "params": {"scale": %s}}' % value


PARAMS_CASES = {
    "empty": ("", "not valid JSON"),
    "garbage": ("hello", "not valid JSON"),
    "list": ("[]", "JSON object"),
    "null": ("null", "JSON object"),
    "string": ('"p"', "JSON object"),
    "no-version": ('{"params": {}}', "format_version"),
    "version-2": ('{"format_version": 2, "params": {}}', "format_version"),
    "unknown-top": ('{"format_version": 1, "params": {}, "x": 1}', "unknown key"),
    "params-list": ('{"format_version": 1, "params": [1]}', "object"),
    "unknown-param": ('{"format_version": 1, "params": {"wings": 2}}', "unknown parameter"),
    "string-value": (_params('"big"'), "must be a number"),
    "bool-value": (_params("true"), "must be a number"),
    "null-value": (_params("null"), "must be a number"),
    "nan": (_params("NaN"), "NaN is not a JSON number"),
    "infinity": (_params("Infinity"), "Infinity is not"),
    "overflow-float": (_params("1e400"), "1e400 is too large"),
    "huge-int": (_params(HUGE_INT), "too large"),
    "huge-negative-int": (_params("-" + HUGE_INT), "too large"),
    "5000-digit-int": (_params("7" * 5000), "too large"),
    "zero-scale": (_params("0"), "scale"),
    "negative-scale": (_params("-1"), "scale"),
    "absurd-scale": (_params("1e300"), "scale"),
    "deep-list": (DEEP_LIST, "nested too deeply|JSON object"),
    "deep-dict": (DEEP_DICT, "nested too deeply|unknown key"),
    "bad-length": ('{"format_version": 1, "params": {"pelvis_height": -5}}', "pelvis_height"),
    "nan-angle": ('{"format_version": 1, "params": {"neck_bend": NaN}}', "NaN"),
}


@pytest.mark.parametrize("name", list(PARAMS_CASES))
def test_bad_params_files(hq, name):
    text, match = PARAMS_CASES[name]
    p = hq.file("p.json", text)
    hq.run("skeleton", "--params", p, "-o", hq.tmp / "s.glb", match=match)


@pytest.mark.parametrize("data, match", [(b"\xff\xfe{\x00}\x00", "UTF-8|utf-8|decode"),
                                         (b"\xef\xbb\xbf{}", "BOM|JSON")], ids=["utf16", "bom"])
def test_params_files_that_are_not_utf8_json(hq, data, match):
    p = hq.file("p.json", data)
    hq.run("skeleton", "--params", p, match=match)


@pytest.mark.parametrize("what", ["missing", "folder"])
def test_params_path_that_is_not_a_file(hq, what):
    p = hq.tmp / "p.json"
    if what == "folder":
        p.mkdir()
    hq.run("skeleton", "--params", p, match="p.json")


def _marks(**m) -> str:
    return json.dumps({"landmarks": m})


LANDMARK_CASES = {
    "single": (_marks(nose=[0, 1, 2]), "at least 3"),
    "two": (_marks(nose=[0, 1, 2], pelvis=[0, 1, 0]), "at least 3"),
    "same-point": (_marks(nose=[0, 1, 1.5], pelvis=[0, 1, -1], withers=[0, 1, 1.5]), "same point"),
    "far": (_marks(nose=[1e300, 1, 2], pelvis=[0, 1, 0], withers=[0, 1, 1]), "mesh sizes away"),
    "far-million": (_marks(nose=[0, 1, 4e6], pelvis=[0, 1, 0], withers=[0, 1, 1]), "mesh sizes away"),
    "nan": ('{"landmarks": {"nose": [NaN, 1, 2]}}', "NaN"),
    "infinity": ('{"landmarks": {"nose": [-Infinity, 1, 2]}}', "Infinity"),
    "huge-int": ('{"landmarks": {"nose": [%s, 1, 2]}}' % HUGE_INT, "too large"),
    "two-numbers": (_marks(nose=[0, 1]), "x, y, z"),
    "strings": (_marks(nose=["0", "1", "2"]), "x, y, z"),
    "empty": (_marks(), "empty"),
    "not-object": ('{"landmarks": [1, 2, 3]}', "landmarks"),
    "top-list": ("[1]", "JSON object"),
    "deep": (DEEP_LIST, "nested too deeply|JSON object"),
    "unknown-joint": (_marks(wing=[0, 1, 0], nose=[0, 1, 2], pelvis=[0, 1, -1]), "wing"),
}


@pytest.mark.parametrize("name", list(LANDMARK_CASES))
def test_bad_landmark_files_for_fit_alone(hq, name):
    text, match = LANDMARK_CASES[name]
    marks = hq.file("l.json", text)
    hq.run("fit", HUSKY, "--landmarks", marks, "--landmarks-only", "-o", hq.tmp / "p.json", match=match)


@pytest.mark.parametrize("name", [n for n in LANDMARK_CASES if n not in ("single", "two")])
def test_bad_landmark_files_added_to_the_estimate(hq, name):
    text, match = LANDMARK_CASES[name]
    marks = hq.file("l.json", text)
    hq.run("fit", HUSKY, "--landmarks", marks, "-o", hq.tmp / "p.json", match=match)


def test_one_landmark_added_to_the_estimate_is_fine(hq):
    marks = hq.file("l.json", _marks(nose=[0.0, 1.9, 1.6]))
    hq.run("fit", HUSKY, "--landmarks", marks, "-o", hq.tmp / "p.json", code=0)


@pytest.mark.parametrize("name", ["single", "same-point", "far"])
def test_bad_landmark_files_for_rig(hq, name):
    marks = hq.file("l.json", LANDMARK_CASES[name][0])
    hq.run("rig", HUSKY, "--landmarks", marks, "-o", hq.tmp / "r.glb", match=LANDMARK_CASES[name][1])


def _keys(**doc) -> str:
    return json.dumps({"format_version": 1, **doc})


KEYS_CASES = {
    "duration-1e6": (_keys(duration=1e6), "--max-frames"),
    "fps-and-duration": (_keys(duration=100, fps=1000), "--max-frames"),
    "fps-zero": (_keys(duration=1, fps=0), "fps"),
    "fps-huge": (_keys(duration=1, fps=1e9), "fps"),
    "duration-zero": (_keys(duration=0), "duration"),
    "duration-nan": ('{"format_version": 1, "duration": NaN}', "NaN"),
    "duration-huge-int": ('{"format_version": 1, "duration": %s}' % HUGE_INT, "too large"),
    "nothing-keyed": (_keys(), "duration"),
    "negative-time": (_keys(body=[{"time": -1, "offset": [0, 0, 0]}]), "time"),
    "unknown-leg": (_keys(duration=1, paws={"XX": [{"time": 0, "position": [0, 0, 0]}]}), "XX"),
    "short-position": (_keys(duration=1, look_at=[{"time": 0, "position": [0, 0]}]), "3 numbers"),
    "interpolation": (_keys(duration=1, interpolation="cubic"), "interpolation"),
    "version": ('{"format_version": 7, "duration": 1}', "format_version"),
    "unknown-top": (_keys(duration=1, speed=3), "speed"),
    "deep": (DEEP_LIST, "nested too deeply|JSON object"),
}


@pytest.mark.parametrize("name", list(KEYS_CASES))
def test_bad_keys_files(hq, name):
    text, match = KEYS_CASES[name]
    keys = hq.file("k.json", text)
    rig = hq.copy(hq.rigged, "in.glb")
    hq.run("animate", rig, "--keys", keys, "-o", hq.tmp / "o.glb", match=match)


def test_keys_fps_option_zero(hq):
    keys = hq.file("k.json", _keys(duration=1))
    rig = hq.copy(hq.rigged, "in.glb")
    hq.run("animate", rig, "--keys", keys, "--fps", "0", "-o", hq.tmp / "o.glb", match="--fps")


# -- hypothesis: the readers raise ValueError or TypeError and nothing else ------------------------
_scalars = st.none() | st.booleans() | st.integers(min_value=-(10 ** 400), max_value=10 ** 400) | st.floats() \
    | st.text(max_size=8)
json_values = st.recursive(_scalars, lambda kids: st.lists(kids, max_size=4) | st.dictionaries(
    st.text(max_size=8), kids, max_size=4), max_leaves=20)
_vec = st.lists(st.floats() | st.integers(min_value=-(10 ** 400), max_value=10 ** 400), min_size=0, max_size=4)


def _ok_or_value_error(fn, *a):
    try:
        fn(*a)
    except (ValueError, TypeError):
        pass


def _through_file(doc, reader, *a):
    """Write ``doc`` as JSON (NaN and huge integers as Python writes them) and read it back with ``reader``."""
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "doc.json"
        p.write_text(json.dumps(doc), encoding="utf-8")
        _ok_or_value_error(reader, p, *a)


_settings = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@_settings
@given(st.one_of(json_values, st.fixed_dictionaries(
    {"format_version": st.just(1), "params": st.dictionaries(st.sampled_from(
        ["scale", "pelvis_height", "neck_bend", "ankle_angle", "tail_curl", "body_length"]), _scalars, max_size=4)})))
def test_params_reader_raises_only_value_errors(doc):
    from quadrig.skeleton import reference_skeleton
    from quadrig.skeleton.params_io import load_params

    _through_file(doc, load_params, reference_skeleton())


@_settings
@given(st.one_of(json_values, st.fixed_dictionaries({"landmarks": st.dictionaries(
    st.sampled_from(["nose", "pelvis", "withers", "tail_tip", "x"]), _vec | _scalars, max_size=4)})))
def test_landmarks_reader_raises_only_value_errors(doc):
    from quadrig.fit.landmarks import load_landmarks

    _through_file(doc, load_landmarks)


_key = st.fixed_dictionaries({"time": _scalars | st.floats()}, optional={"position": _vec, "offset": _vec,
                                                                          "rotation": _vec})


@_settings
@given(st.one_of(json_values, st.fixed_dictionaries(
    {"format_version": st.just(1)},
    optional={"duration": _scalars, "fps": _scalars, "interpolation": _scalars, "body": st.lists(_key, max_size=3),
              "paws": st.dictionaries(st.sampled_from(["LF", "RH", "hind_paw_l", "ZZ"]), st.lists(_key, max_size=3),
                                      max_size=2),
              "look_at": st.lists(_key, max_size=2)})))
def test_keys_reader_raises_only_value_errors(doc):
    from quadrig.anim.keys import load_keys

    _through_file(doc, load_keys)


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.binary(max_size=64) | st.text(max_size=64).map(str.encode))
def test_json_file_reader_raises_only_value_errors(tmp_path, data):
    from quadrig.files.json_file import read_json

    p = tmp_path / "x.json"
    p.write_bytes(data)
    _ok_or_value_error(read_json, p, "file")
