"""quadrig batch on Ray: real models, a corrupt input, resume, and the pipeline's outputs."""

import json
import subprocess
import sys

import pygltflib
import pytest

from quadrig.batch import output_names, run_batch
from quadrig.pipeline import process_mesh


def test_output_names_are_unique_and_readable():
    names = output_names(["a/quaternius-cow/Cow.glb", "a/quaternius-farm-cow/Cow.glb", "b/Fox.glb"])
    assert names == ["quaternius-cow_Cow", "quaternius-farm-cow_Cow", "Fox"]


def test_process_mesh_writes_every_stage(models_dir, tmp_path, gltf_validator):
    src = models_dir / "fox" / "Fox.glb"
    before = src.read_bytes()
    r = process_mesh(src, tmp_path, gaits=("walk", "trot"), duration=1.0)
    for kind in ("params", "rigged", "animated", "bvh", "fit_views"):
        assert (tmp_path / r["outputs"][kind].split("/")[-1]).is_file(), kind
    report = gltf_validator(r["outputs"]["animated"])
    assert report["issues"]["numErrors"] == 0, report["issues"]["messages"][:5]
    g = pygltflib.GLTF2.load(r["outputs"]["animated"])
    assert [a.name for a in g.animations] == ["walk", "trot"]
    assert len(g.skins) == 1 and "pelvis" in {n.name for n in g.nodes}
    assert [c["gait"] for c in r["clips"]] == ["walk", "trot"]
    assert src.read_bytes() == before


def test_batch_on_ray_isolates_bad_inputs_and_resumes(models_dir, tmp_path):
    bad = tmp_path / "broken.glb"
    bad.write_bytes(b"glTF\x02\x00\x00\x00garbage")
    inputs = [models_dir / "quaternius-farm-pig" / "Pig.glb", bad, models_dir / "quaternius-farm-sheep" / "Sheep.glb"]
    out = tmp_path / "out"
    seen = []
    res = run_batch(inputs, out, options={"gaits": ("walk",), "duration": 1.0, "report": False}, num_cpus=2,
                    progress=seen.append)
    status = {i.input.split("/")[-1]: i.status for i in res.items}
    assert status == {"Pig.glb": "ok", "broken.glb": "failed", "Sheep.glb": "ok"}
    failed = next(i for i in res.items if i.status == "failed")
    assert "broken.glb" in failed.error and "\n" not in failed.error
    assert len(seen) == 3 and res.workers >= 1
    for item in res.items:
        if item.status == "ok":
            assert pygltflib.GLTF2.load(item.outputs["outputs"]["animated"]).animations[0].name == "walk"
    summary = json.loads((out / "batch.json").read_text())
    assert (summary["ok"], summary["failed"], summary["skipped"]) == (2, 1, 0)
    # A second run skips what is finished and retries only the failure.
    again = run_batch(inputs, out, options={"gaits": ("walk",), "duration": 1.0, "report": False}, num_cpus=2)
    assert [i.status for i in again.items] == ["skipped", "failed", "skipped"]


def test_batch_cli_exit_code_and_summary(models_dir, tmp_path):
    import trimesh

    sphere = tmp_path / "ball.obj"
    trimesh.creation.icosphere(subdivisions=3).apply_translation([0, 1, 0]).export(sphere)
    pug = models_dir / "quaternius-farm-pug" / "Pug.glb"
    lst = tmp_path / "inputs.txt"
    lst.write_text(f"{pug}\n{tmp_path / 'missing.obj'}\n{sphere}\n")
    out = subprocess.run([sys.executable, "-m", "quadrig", "batch", f"@{lst}", "-o", str(tmp_path / "o"),
                          "--workers", "1", "--gaits", "trot", "--json"], capture_output=True, text=True, timeout=600)
    assert out.returncode == 1, out.stderr  # one input failed
    doc = json.loads(out.stdout)
    assert (doc["ok"], doc["failed"]) == (2, 1)
    assert "missing.obj" in out.stderr and "Traceback" not in out.stderr
    # The sphere's orientation and quadruped warnings, in batch.json, are also one stderr line naming it (as fit's).
    warned = [line for line in out.stderr.splitlines() if line.startswith("warning")]
    assert len(warned) == 1 and str(sphere) in warned[0], out.stderr
    assert "does not look like a quadruped" in warned[0] and "--up" in warned[0]
    assert str(pug) not in warned[0]


@pytest.mark.parametrize("args, match", [(["--workers", "0"], "--workers"), ([], "no mesh files")])
def test_batch_cli_bad_arguments(tmp_path, args, match):
    empty = tmp_path / "empty"
    empty.mkdir()
    out = subprocess.run([sys.executable, "-m", "quadrig", "batch", str(empty if not args else tmp_path / "x.obj"),
                          "-o", str(tmp_path / "o"), *args], capture_output=True, text=True, timeout=120)
    assert out.returncode == 2 and match in out.stderr and len(out.stderr.strip().splitlines()) == 1
