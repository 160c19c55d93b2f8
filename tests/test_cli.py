"""The ``quadrig`` command line: skeleton and demo, and one-line errors."""

import json
import subprocess
import sys

import pytest

from quadrig import load_params, reference_skeleton, rest_params, save_params


def run(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "quadrig", *args], capture_output=True, text=True, cwd=cwd, timeout=600)


def test_skeleton_json_and_glb(tmp_path, gltf_validator):
    rest = reference_skeleton()
    p = rest_params(rest).replace(pelvis_height=0.6, neck_bend=0.2)
    save_params(tmp_path / "p.json", p)
    out = run("skeleton", "--params", str(tmp_path / "p.json"), "-o", str(tmp_path / "s.glb"), "--json")
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    assert doc["params"]["pelvis_height"] == 0.6
    assert doc["joints"]["pelvis"][1] == pytest.approx(0.6)
    assert set(doc["joints"]) == set(rest.names)
    report = gltf_validator(tmp_path / "s.glb")
    assert report["issues"]["numErrors"] == 0, report["issues"]["messages"]
    import pygltflib

    g = pygltflib.GLTF2.load(str(tmp_path / "s.glb"))
    assert [n.name for n in g.nodes] == list(rest.names)


def test_params_file_roundtrip(tmp_path):
    rest = reference_skeleton()
    p = rest_params(rest, scale=3.0).replace(tail_curl=0.4)
    save_params(tmp_path / "p.json", p)
    assert load_params(tmp_path / "p.json", rest) == p
    # Missing keys take the rest value at the file's scale.
    (tmp_path / "q.json").write_text(json.dumps({"format_version": 1, "params": {"scale": 2.0}}))
    assert load_params(tmp_path / "q.json", rest) == rest_params(rest, scale=2.0)


@pytest.mark.parametrize(
    "content, match",
    [
        ("{not json", "not valid JSON"),
        (json.dumps({"format_version": 1, "params": {"pelvis_height": 0.5}, "colour": "red"}), "unknown key"),
        (json.dumps({"format_version": 2, "params": {}}), "format_version must be 1"),
        (json.dumps({"format_version": 1, "params": {"pelvis_hieght": 0.5}}), "unknown parameter"),
        (json.dumps({"format_version": 1, "params": {"pelvis_height": 50.0}}), "pelvis_height=50.0 is out of range"),
        (json.dumps({"format_version": 1, "params": {"neck_bend": "up"}}), "neck_bend must be a number"),
        (json.dumps([1, 2]), "expected a JSON object"),
    ],
)
def test_bad_params_files_exit_nonzero_with_one_line(tmp_path, content, match):
    f = tmp_path / "bad.json"
    f.write_text(content)
    before = f.read_bytes()
    out = run("skeleton", "--params", str(f), "-o", str(tmp_path / "s.glb"))
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and match in lines[0], out.stderr
    assert "Traceback" not in out.stderr
    assert not (tmp_path / "s.glb").exists()
    assert f.read_bytes() == before
    with pytest.raises(ValueError, match=match):
        load_params(f, reference_skeleton())


def test_missing_params_file(tmp_path):
    out = run("skeleton", "--params", str(tmp_path / "nope.json"))
    assert out.returncode == 2 and "cannot read" in out.stderr and len(out.stderr.strip().splitlines()) == 1


def test_output_must_not_overwrite_input(tmp_path):
    f = tmp_path / "p.json"
    save_params(f, rest_params(reference_skeleton()))
    before = f.read_bytes()
    out = run("skeleton", "--params", str(f), "-o", str(f))
    assert out.returncode == 2 and "also an input" in out.stderr
    assert f.read_bytes() == before


def test_demo_runs_on_bundled_example(tmp_path):
    out = run("demo", "--out", str(tmp_path / "demo"))
    assert out.returncode == 0, out.stderr
    summary = json.loads(out.stdout)
    assert summary["outputs"], summary
    assert (tmp_path / "demo" / "husky.params.json").exists()
    load_params(tmp_path / "demo" / "husky.params.json", reference_skeleton())
