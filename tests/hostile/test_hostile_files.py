"""Hostile files and shapes: corrupt GLB/glTF/OBJ/PLY/STL/OFF, odd paths, degenerate and rescaled meshes."""

from __future__ import annotations

import json
import os
import struct

import numpy as np
import pytest

from .conftest import HUSKY
from shapes import two_legged  # tests/shapes.py (tests/ is on the path: pytest rootdir-based import)


def _glb_parts(data: bytes):
    n = struct.unpack_from("<I", data, 12)[0]
    doc = json.loads(data[20:20 + n])
    return doc, data[20 + n:]


def _glb(doc, rest: bytes, length_delta: int = 0) -> bytes:
    js = json.dumps(doc).encode()
    js += b" " * (-len(js) % 4)
    body = struct.pack("<I4s", len(js), b"JSON") + js + rest
    return struct.pack("<4sII", b"glTF", 2, 12 + len(body) + length_delta) + body


def _husky_with(edit) -> bytes:
    doc, rest = _glb_parts(HUSKY.read_bytes())
    edit(doc)
    return _glb(doc, rest)


def _set_count(doc, n):
    doc["accessors"][0]["count"] = n


H = HUSKY.read_bytes()
GLB_BAD = {
    "empty": (b"", "GLB"),
    "random": (bytes(range(256)) * 4, "GLB"),
    "truncated-header": (H[:10], "GLB"),
    "truncated-body": (H[:5000], "LENGTH_MISMATCH"),
    "header-too-long": (H[:8] + struct.pack("<I", len(H) + 8) + H[12:], "LENGTH_MISMATCH"),
    "header-too-short": (H[:8] + struct.pack("<I", len(H) - 8) + H[12:], "LENGTH_MISMATCH"),
    "trailing-bytes": (H + b"\0" * 16, "LENGTH_MISMATCH"),
    "magic": (b"gLTF" + H[4:], "INVALID_MAGIC|GLB"),
    "version-1": (H[:4] + struct.pack("<I", 1) + H[8:], "INVALID_VERSION"),
    "chunk-unaligned": (H[:12] + struct.pack("<I", struct.unpack_from("<I", H, 12)[0] + 1) + H[16:],
                        "UNALIGNED|TOO_BIG"),
    "bin-first": (H[:16] + b"BIN\0" + H[20:], "FIRST_CHUNK"),
    "json-garbage": (_glb({"asset": 1}, b"")[:20] + b"{not json}  " + b"", "GLB|JSON|json"),
    "json-deep": (_glb(None, b"").replace(b"null", b"[" * 50_000 + b"]" * 50_000)[:12] + b"", "GLB"),
    "accessor-count-huge": (_husky_with(lambda d: _set_count(d, 10 ** 12)), "m.glb"),
    "buffer-view-missing": (_husky_with(lambda d: d["accessors"][0].update(bufferView=999)), "m.glb"),
    "no-meshes": (_husky_with(lambda d: d.pop("meshes")), "m.glb"),
    "node-cycle": (_husky_with(lambda d: d["nodes"][0].update(children=[0])), "m.glb"),
}


GLB_ODD = {
    "accessor-count-negative": _husky_with(lambda d: _set_count(d, -5)),
    "accessor-count-zero": _husky_with(lambda d: _set_count(d, 0)),
    "scene-index-missing": _husky_with(lambda d: d.update(scene=7)),
    "node-scale-zero": _husky_with(lambda d: d["nodes"][0].update(scale=[0, 0, 0])),
    "node-scale-huge": _husky_with(lambda d: d["nodes"][0].update(scale=[1e30, 1e30, 1e30])),
}


@pytest.mark.parametrize("name", list(GLB_ODD))
def test_fit_on_odd_glb_works_or_refuses_cleanly(hq, name):
    mesh = hq.file("m.glb", GLB_ODD[name])
    hq.run_ok_or_refused("fit", mesh, "-o", hq.tmp / "p.json")


@pytest.mark.parametrize("name", list(GLB_BAD))
def test_fit_refuses_corrupt_glb(hq, name):
    data, match = GLB_BAD[name]
    mesh = hq.file("m.glb", data)
    hq.run("fit", mesh, "-o", hq.tmp / "p.json", match=match)


GLTF_BAD = {
    "deep-json": ("[" * 100_000 + "]" * 100_000, "m.gltf"),
    "missing-bin": (json.dumps({"asset": {"version": "2.0"}, "buffers": [{"uri": "nope.bin", "byteLength": 12}],
                                "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}],
                                "accessors": [{"bufferView": 0, "componentType": 5126, "count": 1, "type": "VEC3"}],
                                "bufferViews": [{"buffer": 0, "byteLength": 12}], "nodes": [{"mesh": 0}],
                                "scenes": [{"nodes": [0]}]}), "m.gltf"),
    "bad-data-uri": (json.dumps({"asset": {"version": "2.0"},
                                 "buffers": [{"uri": "data:application/octet-stream;base64,@@@@", "byteLength": 12}]}),
                     "m.gltf"),
    "not-json": ("glTF but text", "m.gltf"),
    "wrong-types": (json.dumps({"asset": "2.0", "nodes": "all"}), "m.gltf"),
}


@pytest.mark.parametrize("name", list(GLTF_BAD))
def test_fit_refuses_corrupt_gltf(hq, name):
    text, match = GLTF_BAD[name]
    mesh = hq.file("m.gltf", text)
    hq.run("fit", mesh, match=match)


OTHER_BAD = {
    "m.obj": ("this is not\nan obj\n", "m.obj"),
    "nan.obj": ("v nan 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", "nan.obj"),
    "index.obj": ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n", "index.obj"),
    "points.obj": ("v 0 0 0\nv 1 0 0\nv 0 1 0\n", "points.obj"),
    "m.ply": ("ply\nformat binary_little_endian 1.0\nelement vertex 1000000000\nproperty float x\nend_header\n",
              "m.ply"),
    "m.stl": ("", "m.stl"),
    "ascii.stl": ("solid x\nfacet normal 0 0 nope\nendsolid\n", "ascii.stl"),
    "m.off": ("OFF\n5 2 0\n0 0 0\n", "m.off"),
    "m.fbx": ("Kaydara FBX Binary", "unsupported format"),
    "noext": ("v 0 0 0\n", "unsupported format"),
}


@pytest.mark.parametrize("name", list(OTHER_BAD))
def test_fit_refuses_corrupt_meshes_of_other_formats(hq, name):
    text, match = OTHER_BAD[name]
    mesh = hq.file(name, text)
    hq.run("fit", mesh, match=match)


@pytest.mark.parametrize("what", ["missing", "folder", "fifo", "symlink-loop", "dangling-symlink"])
def test_mesh_paths_that_are_not_files(hq, what):
    p = hq.tmp / "m.obj"
    if what == "folder":
        p.mkdir()
    elif what == "fifo":
        os.mkfifo(p)
    elif what == "symlink-loop":
        p.symlink_to(p)
    elif what == "dangling-symlink":
        p.symlink_to(hq.tmp / "gone.obj")
    hq.run("fit", p, "-o", hq.tmp / "p.json", match="m.obj")
    hq.run("rig", p, "-o", hq.tmp / "r.glb", match="m.obj")


def _obj(path, V, F):
    lines = [f"v {x:.17g} {y:.17g} {z:.17g}" for x, y, z in np.asarray(V, dtype=float)] + [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in F]
    path.write_text("\n".join(lines) + "\n")
    return path


SHAPES = {
    "one-triangle": ([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]]),
    "one-point": ([[1, 1, 1]] * 3, [[0, 1, 2]]),
    "a-line": ([[0, 0, 0], [1, 0, 0], [2, 0, 0]], [[0, 1, 2]]),
    "flat-square": ([[0, 0, 0], [1, 0, 0], [1, 0, 1], [0, 0, 1]], [[0, 1, 2], [0, 2, 3]]),
    "tetrahedron": ([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]),
}


@pytest.mark.parametrize("name", list(SHAPES))
def test_degenerate_shapes_fit_or_refuse_with_one_line(hq, name):
    V, F = SHAPES[name]
    mesh = _obj(hq.tmp / f"{name}.obj", V, F)
    hq.run_ok_or_refused("rig", mesh, "-o", hq.tmp / "r.glb")


def _husky_obj(path, factor):
    from quadrig.io.mesh import load_mesh

    m = load_mesh(HUSKY)
    return _obj(path, m.vertices * factor, m.faces)


@pytest.fixture(scope="module")
def husky_fit():
    from quadrig.fit.auto import fit_auto
    from quadrig.io.mesh import load_mesh

    f = fit_auto(load_mesh(HUSKY))
    return f.params.scale, f.skeleton.world_positions()


@pytest.mark.parametrize("factor", [1e-6, 1e6, 1e9], ids=["million-smaller", "million-larger", "billion-larger"])
def test_rescaled_husky_fits_at_its_own_scale(hq, husky_fit, factor):
    """The scale used to be clamped to [1e-4, 1e4] without a word: 387x too small at 1e6."""
    scale0, P0 = husky_fit
    mesh = _husky_obj(hq.tmp / "h.obj", factor)
    out, _ = hq.run("fit", mesh, "--json", code=0)
    doc = json.loads(out)
    assert doc["params"]["scale"] / factor == pytest.approx(scale0, rel=1e-3)
    P = np.array(list(doc["joints"].values())) / factor
    assert np.abs(P - P0).max() < 1e-2 * np.ptp(P0, axis=0).max()


@pytest.mark.parametrize("factor", [1e-20, 1e20], ids=["far-too-small", "far-too-large"])
def test_husky_outside_the_scale_range_is_refused(hq, factor):
    mesh = _husky_obj(hq.tmp / "h.obj", factor)
    hq.run("fit", mesh, match="rescale the mesh")
    hq.run("rig", mesh, "-o", hq.tmp / "r.glb", match="rescale the mesh")


def _not_quadrupeds(tmp):
    import trimesh

    sphere = trimesh.creation.icosphere(subdivisions=3, radius=1.0)
    sphere.apply_translation([0, 1, 0])
    return {"sphere": sphere, "two-legs": two_legged()}


@pytest.mark.parametrize("shape, command", [("sphere", "fit"), ("sphere", "rig"), ("two-legs", "fit")])
def test_a_shape_that_is_no_quadruped_is_said_so(hq, shape, command):
    """These were rigged as quadrupeds without a word. (The two-legged shape gets its axes, so this
    checks the quadruped line alone; test_orient covers detecting them on it.)"""
    path = hq.tmp / f"{shape}.obj"
    _not_quadrupeds(hq.tmp)[shape].export(path)
    extra = ["-o", hq.tmp / "r.glb"] if command == "rig" else []
    extra += ["--up", "+y", "--forward", "+z"] if shape == "two-legs" else []
    out, err = hq.run(command, path, "--json", *extra, code=0)
    assert sum("does not look like a quadruped" in line for line in err.splitlines()) == 1, err
    assert "Traceback" not in err
    assert json.loads(out)["quadruped_confidence"] < 0.5


def test_the_husky_is_a_quadruped(hq):
    out, err = hq.run("rig", HUSKY, "--json", "-o", hq.tmp / "r.glb", code=0)
    assert "quadruped" not in err and json.loads(out)["quadruped_confidence"] >= 0.5
