"""three.js opens quadrig's GLB as it is: its GLTFLoader in headless Chromium finds the
skinned meshes, every joint and every clip, and plays and skins them as quadrig does."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree

from quadrig.cli import main
from quadrig.io.gltf_read import read_rig
from quadrig.io.mesh import load_mesh
from quadrig.skin import deform_lbs

from conftest import _missing

ROOT = Path(__file__).resolve().parents[1]
CHECK = ROOT / "tools" / "threejs_check.py"


@pytest.fixture(scope="module")
def threejs():
    """Function (GLB path, sample) → three.js's report (tools/threejs_check.py)."""
    from browser import chromium_path

    if not (ROOT / "node_modules" / "three").is_dir():
        _missing("the three npm package (run `npm ci`)")
    if chromium_path() is None:
        _missing("Chromium")

    def run(path, sample=None) -> dict:
        cmd = [sys.executable, str(CHECK), str(path)] + (["--sample", sample] if sample else [])
        out = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
        assert out.returncode == 0, out.stderr[-2000:]
        return json.loads(out.stdout)

    return run


@pytest.fixture(scope="module")
def husky_animated(husky_rig, tmp_path_factory) -> Path:
    """The rigged bundled husky (Quaternius, CC0) given a walk and a trot."""
    d = tmp_path_factory.mktemp("three")
    walk, both = d / "walk.glb", d / "husky.glb"
    assert main(["animate", str(husky_rig), "--gait", "walk", "--speed", "0.9", "--duration", "2", "-o", str(walk)]) == 0
    assert main(["animate", str(walk), "--gait", "trot", "--speed", "2.5", "--duration", "2", "-o", str(both)]) == 0
    return both


def test_threejs_plays_and_skins_like_quadrig(husky_animated, threejs):
    doc = threejs(husky_animated, "trot:0.5")
    mesh = load_mesh(husky_animated)
    rig = read_rig(husky_animated, mesh, fps=30)
    assert {a["name"] for a in doc["animations"]} == {c.name for c in rig.clips} == {"walk", "trot"}
    assert all(a["tracks"] > 0 and a["duration"] > 1.9 for a in doc["animations"])
    assert doc["skinned_meshes"]
    for m in doc["skinned_meshes"]:
        assert set(m["bones"]) == set(rig.names)
    assert 0.02 * doc["pixels"] < doc["lit_pixels"] < 0.9 * doc["pixels"]  # the model renders

    trot = next(c for c in rig.clips if c.name == "trot")
    k = int(np.argmin(np.abs(trot.times - 0.5)))
    assert abs(trot.times[k] - 0.5) < 1e-9
    T = trot.T_world_joint[k]
    body = float(np.ptp(mesh.vertices, axis=0).max())
    # Bones: three.js's world positions are quadrig's.
    bones = doc["sample"]["bones"]
    for j, name in enumerate(rig.names):
        assert np.linalg.norm(np.array(bones[name]) - T[j, :3, 3]) < 1e-5 * body, name
    # Vertices: three.js's skinning of every vertex equals quadrig's LBS.
    ours = deform_lbs(mesh.vertices, rig.weights.dense(), T, rig.inverse_bind)
    rest = np.concatenate([np.reshape(r, (-1, 3)) for r in doc["sample"]["rest"]])
    posed = np.concatenate([np.reshape(p, (-1, 3)) for p in doc["sample"]["posed"]])
    assert len(rest) == mesh.num_vertices
    d, idx = cKDTree(mesh.vertices).query(rest)
    assert d.max() < 1e-5 * body
    assert np.linalg.norm(ours - mesh.vertices, axis=1).max() > 0.02 * body  # the trot really moves the mesh
    diff = np.linalg.norm(posed - ours[idx], axis=1).max()
    assert diff < 1e-4 * body, f"three.js vs our LBS: {diff / body:.2e} of body length"
    print(f"three.js r{doc['three']} vs quadrig LBS, trot at 0.5 s: max {diff / body:.2e} of body length")


def test_threejs_opens_a_real_model_rig(models_dir, threejs, tmp_path):
    # A real model in several parts (the shiba, 4 parts), rigged by quadrig.
    src = models_dir / "shiba-zixisun02" / "scene.gltf"
    out = tmp_path / "shiba.glb"
    assert main(["rig", str(src), "-o", str(out)]) == 0
    doc = threejs(out)
    assert doc["skinned_meshes"] and doc["lit_pixels"] > 0.02 * doc["pixels"]
    assert sum(m["vertices"] for m in doc["skinned_meshes"]) == load_mesh(out).num_vertices


def test_threejs_check_reports_a_corrupt_file(threejs, tmp_path):
    bad = tmp_path / "bad.glb"
    bad.write_bytes(b"glTF\x02\x00\x00\x00garbage")
    out = subprocess.run([sys.executable, str(CHECK), str(bad)], capture_output=True, text=True, timeout=300)
    assert out.returncode == 1
    assert out.stderr.count("\n") == 1 and "three.js could not load" in out.stderr


def _served(error: type[Exception], capfd) -> str:
    """stderr of the check's server after one request whose handler raised ``error``."""
    import http.client
    import http.server
    import importlib.util
    import threading

    spec = importlib.util.spec_from_file_location("_threejs_check", CHECK)
    tc = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tc)

    class Raising(http.server.BaseHTTPRequestHandler):
        def do_GET(self):
            raise error("raised by the handler")

    class Joined(tc._Server):
        daemon_threads = False  # server_close then waits for the request's thread

    server = Joined(("127.0.0.1", 0), Raising)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    conn = http.client.HTTPConnection("127.0.0.1", server.server_address[1], timeout=10)
    conn.request("GET", "/three/build/three.module.js")
    with pytest.raises((http.client.HTTPException, ConnectionError)):
        conn.getresponse()
    conn.close()
    server.shutdown()
    server.server_close()
    return capfd.readouterr().err


def test_the_check_is_silent_when_the_browser_leaves_but_not_on_other_errors(capfd):
    # The page closes as soon as it reports; a fetch cut short then must not reach stderr.
    assert _served(ConnectionResetError, capfd) == ""
    assert _served(BrokenPipeError, capfd) == ""
    assert "raised by the handler" in _served(ValueError, capfd)
