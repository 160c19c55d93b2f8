"""Mesh loading: formats, flattening, bind pose, welding and clear errors.

Real models from ../shared/models (Quaternius, CC0; Fox: mesh CC0, rig CC BY 4.0 by
PixelMannen / tomkranis / The Khronos Group; shiba by zixisun02, CC BY 4.0).
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh

from quadrig.geometry import Mesh, mesh_from_arrays, parse_axis
from quadrig.io.mesh import load_mesh


def _box(tmp_path, suffix):
    path = tmp_path / f"box{suffix}"
    trimesh.creation.box(extents=(1.0, 2.0, 3.0)).export(path)
    return path


@pytest.mark.parametrize("suffix", [".obj", ".ply", ".stl", ".off", ".glb"])
def test_formats_load_a_box(tmp_path, suffix):
    m = load_mesh(_box(tmp_path, suffix))
    assert isinstance(m, Mesh)
    assert m.vertices.dtype == np.float64 and m.faces.dtype == np.int64
    np.testing.assert_allclose(m.bounds, [[-0.5, -1.0, -1.5], [0.5, 1.0, 1.5]], atol=1e-6)
    w = m.welded()
    assert w.vertices.shape == (8, 3) and len(w.faces) == 12
    assert w.index.shape == (len(m.vertices),)
    np.testing.assert_allclose(w.vertices[w.index], m.vertices)
    assert m.welded() is w  # cached


def test_glb_is_not_welded_and_keeps_parts(models_dir):
    m = load_mesh(models_dir / "quaternius-husky" / "Husky.glb")
    assert m.vertices.shape == (3900, 3)  # STATS.json: verts_raw
    assert m.welded().vertices.shape == (962, 3)  # STATS.json: verts_welded
    assert len(m.parts) == 5
    assert m.parts[0].face_start == 0 and m.parts[-1].face_stop == len(m.faces)
    assert all(p.material is not None for p in m.parts)


def test_uvs_are_kept(models_dir):
    m = load_mesh(models_dir / "fox" / "Fox.glb")
    assert m.uv is not None and m.uv.shape == (len(m.vertices), 2)


def test_gltf_with_external_buffers(models_dir):
    m = load_mesh(models_dir / "shiba-zixisun02" / "scene.gltf")
    assert len(m.parts) >= 2 and m.uv is not None
    assert m.bounds[0, 1] < -0.9  # this model sits below y = 0


@pytest.mark.parametrize("folder,name", [
    ("quaternius-husky", "Husky"), ("quaternius-horse", "Horse"), ("quaternius-deer", "Deer"),
    ("quaternius-cow", "Cow"), ("fox", "Fox"),
])
def test_skinned_meshes_load_in_bind_pose(models_dir, folder, name):
    """The artist's deforming joints (bind pose, file frame) lie inside the loaded mesh."""
    m = load_mesh(models_dir / folder / f"{name}.glb")
    doc = json.loads((models_dir / folder / f"{name}.joints_bind.json").read_text())
    P = np.array([j["bind_position"] for j in doc["joints"] if j["deforming"]])
    inside = m.winding_number(P) > 0.5
    assert inside.mean() >= 0.95, f"{inside.mean():.2f} of the bind joints inside"


def test_parse_axis():
    np.testing.assert_array_equal(parse_axis("-X"), [-1, 0, 0])
    np.testing.assert_array_equal(parse_axis("y"), [0, 1, 0])
    assert parse_axis(None) is None
    with pytest.raises(ValueError, match="up: expected one of"):
        parse_axis("up", "up")
    with pytest.raises(TypeError, match="forward"):
        parse_axis(3, "forward")


# -- errors -------------------------------------------------------------------------------
def _write(tmp_path, name, text):
    p = tmp_path / name
    p.write_bytes(text if isinstance(text, bytes) else text.encode())
    return p


def test_missing_file(tmp_path):
    with pytest.raises(FileNotFoundError, match="does not exist"):
        load_mesh(tmp_path / "nope.obj")


def test_directory(tmp_path):
    (tmp_path / "d.obj").mkdir()
    with pytest.raises(ValueError, match="is a directory"):
        load_mesh(tmp_path / "d.obj")


def test_unsupported_suffix(tmp_path):
    with pytest.raises(ValueError, match="unsupported format '.fbx'"):
        load_mesh(_write(tmp_path, "a.fbx", "x"))


def test_empty_mesh(tmp_path):
    with pytest.raises(ValueError, match="empty"):
        load_mesh(_write(tmp_path, "zero.obj", ""))
    with pytest.raises(ValueError, match="empty"):
        load_mesh(_write(tmp_path, "e.stl", "solid x\nendsolid\n"))


def test_nan_vertices(tmp_path):
    with pytest.raises(ValueError, match="NaN or Inf"):
        load_mesh(_write(tmp_path, "nan.obj", "v 0 0 0\nv 1 0 0\nv nan 1 0\nf 1 2 3\n"))
    with pytest.raises(ValueError, match="NaN or Inf"):
        mesh_from_arrays([[0, 0, 0], [1, 0, 0], [0, np.inf, 0]], [[0, 1, 2]])


def test_out_of_range_faces(tmp_path):
    with pytest.raises(ValueError, match="face index|out of bounds"):
        load_mesh(_write(tmp_path, "oob.off", "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n"))
    with pytest.raises(ValueError, match=r"face indices must be in \[0, 2\], got values in \[0, 5\]"):
        mesh_from_arrays([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 5]])


def test_point_cloud(tmp_path):
    ply = ("ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
           "property float z\nend_header\n0 0 0\n1 0 0\n0 1 0\n")
    with pytest.raises(ValueError, match="point cloud"):
        load_mesh(_write(tmp_path, "pc.ply", ply))


def test_corrupt_files(tmp_path):
    with pytest.raises(ValueError, match="cannot read it as GLB"):
        load_mesh(_write(tmp_path, "bad.glb", bytes(range(256)) * 2))
    with pytest.raises(ValueError, match="cannot read it as GLTF"):
        load_mesh(_write(tmp_path, "bad.gltf", "{not json"))


def test_array_shapes_and_overrides():
    with pytest.raises(ValueError, match=r"expected \(V, 3\) vertices"):
        mesh_from_arrays(np.zeros((3, 2)), [[0, 1, 2]])
    with pytest.raises(ValueError, match=r"expected \(F, 3\) triangle faces"):
        mesh_from_arrays(np.zeros((4, 3)), [[0, 1, 2, 3]])
    with pytest.raises(TypeError, match="integer indices"):
        mesh_from_arrays(np.zeros((3, 3)), [[0.0, 1.0, 2.0]])
    with pytest.raises(ValueError, match="up: expected one of"):
        mesh_from_arrays(np.eye(3), [[0, 1, 2]], up="sideways")
    with pytest.raises(TypeError, match="path"):
        load_mesh(42)
