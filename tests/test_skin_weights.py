"""Bone-heat skin weights: exact behaviour on small meshes, robustness, every real model."""

from __future__ import annotations

import hashlib
import subprocess
import sys

import numpy as np
import scipy.sparse as sp
import pytest
import trimesh

from quadrig.io.mesh import load_mesh
from quadrig.skeleton import reference_skeleton
from quadrig.skin import BoneHeatSolver, SkinWeights, joint_bones, skin_weights

from conftest import MODELS


def _capsule(height=2.0, radius=0.3):
    """Capsule along z from -height/2 to height/2 (cylinder part), with its two bones."""
    m = trimesh.creation.capsule(height=height, radius=radius, count=[16, 16])
    V, F = trimesh.remesh.subdivide_to_size(m.vertices, m.faces, max_edge=0.1)
    m = trimesh.Trimesh(V, F)  # merges the subdivision's duplicate vertices
    heads = np.array([[0, 0, -height / 2], [0, 0, 0.0]])
    tails = np.array([[0, 0, 0.0], [0, 0, height / 2]])
    return np.asarray(m.vertices), np.asarray(m.faces), heads, tails


def _assert_valid(w: SkinWeights, n_vertices: int, n_bones: int) -> None:
    assert w.indices.shape == (n_vertices, 4) and w.weights.shape == (n_vertices, 4)
    assert np.isfinite(w.weights).all()
    assert (w.weights >= 0).all() and (w.weights <= 1 + 1e-12).all()
    np.testing.assert_allclose(w.weights.sum(axis=1), 1.0, atol=1e-9)
    count = (w.weights > 0).sum(axis=1)
    assert count.min() >= 1 and count.max() <= 4
    assert w.indices.min() >= 0 and w.indices.max() < n_bones


def test_capsule_two_bones():
    V, F, heads, tails = _capsule()
    w = skin_weights(V, F, heads, tails)
    _assert_valid(w, len(V), 2)
    D = w.dense()
    z = V[:, 2]
    # Far ends belong to their own bone, the middle is shared about equally.
    assert D[z < -0.6, 0].min() > 0.9
    assert D[z > 0.6, 1].min() > 0.9
    assert D[z < -1.0, 0].min() > 0.97
    mid = np.abs(z) < 0.05
    assert np.abs(D[mid, 0] - 0.5).max() < 0.15
    # Bone 1's weight grows with z along the cylinder (binned means are monotone).
    bins = np.linspace(-1.0, 1.0, 11)
    means = [D[(z >= a) & (z < b), 1].mean() for a, b in zip(bins[:-1], bins[1:])]
    assert np.all(np.diff(means) > -1e-6)
    # Mirror symmetry of the setup gives mirrored weights.
    tree = trimesh.points.PointCloud(V).kdtree
    _, mirror = tree.query(V * [1, 1, -1])
    np.testing.assert_allclose(D[:, 0], D[mirror, 1], atol=0.05)
    assert w.fallback_vertices == 0 and w.components == 1 and w.blind_components == 0


def test_solver_reuse_matches_one_shot():
    V, F, heads, tails = _capsule()
    solver = BoneHeatSolver(V, F)
    a = solver.solve(heads, tails)
    b = skin_weights(V, F, heads, tails)
    np.testing.assert_array_equal(a.indices, b.indices)
    np.testing.assert_allclose(a.weights, b.weights)
    # A second bone set on the same solver: one bone takes everything.
    c = solver.solve(heads[:1], tails[:1])
    np.testing.assert_array_equal(c.weights[:, 0], 1.0)


def test_islands_and_unwelded_get_full_weights():
    V, F, heads, tails = _capsule()
    eye = trimesh.creation.icosphere(subdivisions=1, radius=0.05)
    eye_inside = np.asarray(eye.vertices) + [0.0, 0.0, 0.5]  # island inside the body (an eye in a socket)
    far = np.asarray(eye.vertices) * 3 + [5.0, 0.0, 0.0]  # island far from every bone
    SV, SF, _, _ = _capsule(radius=0.36)  # a fur shell around the body
    parts = [(V, F), (eye_inside, eye.faces), (far, eye.faces), (SV, SF)]
    verts, faces, off = [], [], 0
    for v, f in parts:
        verts.append(v)
        faces.append(np.asarray(f) + off)
        off += len(v)
    V2, F2 = np.concatenate(verts), np.concatenate(faces)
    # Unweld everything (every face gets its own three vertices), as in many game files.
    V3, F3 = V2[F2.ravel()], np.arange(3 * len(F2)).reshape(-1, 3)
    # And one vertex that is in no face at all.
    V3 = np.vstack([V3, [[0.0, 3.0, 0.0]]])
    w = skin_weights(V3, F3, heads, tails)
    _assert_valid(w, len(V3), 2)
    assert w.components == 4
    assert w.fallback_vertices == 1
    # The shell follows the body: its upper end belongs to the upper bone.
    D = w.dense()
    top_shell = (np.arange(len(V3)) < 3 * len(F2)) & (V3[:, 2] > 0.8)
    assert D[top_shell, 1].min() > 0.9


def test_non_manifold_and_degenerate_faces():
    # Three fins sharing one edge (non-manifold), a duplicated face and a zero-area face.
    V = np.array([[0, 0, 0], [0, 0, 1], [1, 0, 0.5], [-1, 0, 0.5], [0, 1, 0.5], [0.5, 0, 0.25]], float)
    F = np.array([[0, 1, 2], [0, 1, 3], [0, 1, 4], [0, 1, 4], [0, 5, 2]])
    heads = np.array([[0.0, -0.2, 0.0], [0.0, -0.2, 0.5]])
    tails = np.array([[0.0, -0.2, 0.5], [0.0, -0.2, 1.0]])
    w = skin_weights(V, F, heads, tails)
    _assert_valid(w, len(V), 2)


def test_single_triangle_single_bone():
    w = skin_weights([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]], [[0, 0, 1]], [[1, 0, 1]])
    np.testing.assert_array_equal(w.weights[:, 0], 1.0)
    np.testing.assert_array_equal(w.indices, 0)
    np.testing.assert_array_equal(w.dense(), np.ones((3, 1)))


def test_progress_bar_on_request(capsys):
    V, F, heads, tails = _capsule()
    skin_weights(V, F, heads, tails, progress=True)
    assert "skin weights" in capsys.readouterr().err
    skin_weights(V, F, heads, tails)  # small and not a terminal: silent
    assert capsys.readouterr().err == ""


def test_large_systems_use_cholmod_and_agree_with_superlu(monkeypatch):
    import quadrig.skin.sparse_solve as S

    V, F, heads, tails = _capsule()
    a = skin_weights(V, F, heads, tails).dense()
    monkeypatch.setattr(S, "CHOLMOD_MIN_SIZE", 0)
    b = skin_weights(V, F, heads, tails).dense()
    np.testing.assert_allclose(a, b, atol=1e-9)
    solver = BoneHeatSolver(V, F)
    A = (solver.L + 0.01 * sp.identity(solver.L.shape[0])).tocsc()
    rhs = np.random.default_rng(0).random((A.shape[0], 3))
    np.testing.assert_allclose(S.solve_spd(A, rhs, "superlu"), S.solve_spd(A, rhs, "cholmod"), atol=1e-9)
    np.testing.assert_allclose(A @ S.solve_spd(A, rhs, "cholmod"), rhs, atol=1e-9)
    with pytest.raises(ValueError, match="method: expected 'superlu', 'cholmod' or None, got 'lu'"):
        S.solve_spd(A, rhs, "lu")


def _random_points_and_bones(rng):
    """5,000 random points (more than one block) with unit normals, and 12 random bones:
    bone 3 of zero length (a point), bones 5 and 7 identical (they tie everywhere)."""
    X = rng.normal(size=(5000, 3))
    normals = rng.normal(size=(5000, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    heads = rng.normal(size=(12, 3))
    tails = heads + rng.normal(size=(12, 3)) * 0.5
    tails[3] = heads[3]
    heads[7], tails[7] = heads[5], tails[5]
    return X, normals, heads, tails


def test_nearest_bones_match_the_full_distance_matrix():
    from quadrig.skin.nearest import TIE, nearest_bones

    X, normals, heads, tails = _random_points_and_bones(np.random.default_rng(1))
    near = nearest_bones(X, normals, heads, tails)
    # Brute force: every (point, bone) pair, normal-aware as in Blender.
    d = tails - heads
    dd = np.where((d * d).sum(1) > 0, (d * d).sum(1), 1.0)
    t = np.clip(np.einsum("nbi,bi->nb", X[:, None] - heads, d) / dd, 0, 1)
    foot = heads + t[..., None] * d
    off = X[:, None] - foot
    dist = np.linalg.norm(off, axis=2)
    cos = np.einsum("nbi,ni->nb", off, normals) / np.maximum(dist, 1e-300)
    aware = dist / (0.5 * (np.clip(cos, -1, 1) + 1.001))
    np.testing.assert_allclose(near.d_near, aware.min(axis=1), rtol=1e-9)
    np.testing.assert_array_equal(near.closest, aware.argmin(axis=1))
    tie_r, tie_b = np.nonzero(aware <= aware.min(axis=1, keepdims=True) * (1 + TIE))
    np.testing.assert_array_equal(near.rows, tie_r)
    np.testing.assert_array_equal(near.bones, tie_b)
    np.testing.assert_allclose(near.t, t[tie_r, tie_b], atol=1e-12)
    assert {5, 7} <= set(near.bones[near.rows == near.rows[near.bones == 7][0]])


def test_top_weights_fade_keep_four_and_normalise():
    from quadrig.skin.top_weights import top_weights

    W = np.array([[0.5, 0.3, 0.1, 0.06, 0.04, 0.02],  # 0.04 fades to 0.03, 0.02 goes
                  [0.0, 0.0, 0.0, 0.0, 0.0, 0.0],  # nothing: not good
                  [0.2, np.nan, np.inf, 0.2, 0.0, 0.0]])  # NaN/Inf are nothing; equal weights keep column order
    top = top_weights(W, 4)
    np.testing.assert_array_equal(top.good, [True, False, True])
    np.testing.assert_array_equal(top.indices[0], [0, 1, 2, 3])
    np.testing.assert_allclose(top.weights[0], np.array([0.5, 0.3, 0.1, 0.06]) / 0.96)
    np.testing.assert_array_equal(top.indices[2], [0, 3, 0, 0])
    np.testing.assert_allclose(top.weights[2], [0.5, 0.5, 0, 0])
    top = top_weights(W[:1, [4, 5]], 2)
    np.testing.assert_allclose(top.weights[0], [1, 0, 0, 0])  # the faded 0.04 alone


def test_intrinsic_laplacian_option_agrees():
    V, F, heads, tails = _capsule()
    a = skin_weights(V, F, heads, tails).dense()
    b = skin_weights(V, F, heads, tails, laplacian="intrinsic").dense()
    np.testing.assert_allclose(a, b, atol=1e-3)
    with pytest.raises(ValueError, match="laplacian: expected 'cotan' or 'intrinsic', got 'fem'"):
        skin_weights(V, F, heads, tails, laplacian="fem")


def test_scale_invariance():
    V, F, heads, tails = _capsule()
    a = skin_weights(V, F, heads, tails).dense()
    b = skin_weights(V * 1e-3, F, heads * 1e-3, tails * 1e-3).dense()
    c = skin_weights(V * 1e3 + 7.0, F, heads * 1e3 + 7.0, tails * 1e3 + 7.0).dense()
    np.testing.assert_allclose(a, b, atol=1e-6)
    np.testing.assert_allclose(a, c, atol=1e-6)


def test_to_joints_and_joint_bones():
    sk = reference_skeleton()
    b = joint_bones(sk.world_positions(), sk.parents)
    assert len(b.joint_index) == sk.num_joints
    lengths = np.linalg.norm(b.tails - b.heads, axis=1)
    assert (lengths > 0).all()  # leaves extend their parent's direction
    V, F, heads, tails = _capsule()
    w = skin_weights(V, F, heads, tails).to_joints([3, 1], 5)
    assert w.num_influences == 5 and set(np.unique(w.indices)) <= {1, 3}
    assert w.dense().shape == (len(V), 5)


@pytest.mark.parametrize(
    "args, exc, match",
    [
        (([[0, 0]], [[0, 0, 0]], [[0, 0, 0]], [[1, 0, 0]]), ValueError, "vertices: expected shape"),
        (([[0, 0, np.nan]], [[0, 0, 0]], [[0, 0, 0]], [[1, 0, 0]]), ValueError, "vertices: expected finite"),
        (([[0, 0, 0]], [[0, 1]], [[0, 0, 0]], [[1, 0, 0]]), ValueError, "faces: expected shape"),
        (([[0, 0, 0]], [[0.0, 0.0, 0.0]], [[0, 0, 0]], [[1, 0, 0]]), TypeError, "faces: expected integer"),
        (([[0, 0, 0]], [[0, 0, 5]], [[0, 0, 0]], [[1, 0, 0]]), ValueError, "faces: expected indices"),
        ((np.zeros((0, 3)), np.zeros((0, 3), int), [[0, 0, 0]], [[1, 0, 0]]), ValueError, "at least one vertex"),
        (([[0, 0, 0]], [[0, 0, 0]], np.zeros((0, 3)), np.zeros((0, 3))), ValueError, "at least one bone"),
        (([[0, 0, 0]], [[0, 0, 0]], [[0, 0, 0]], [[1, 0, 0], [2, 0, 0]]), ValueError, "bone_tails: expected shape"),
        (([[0, 0, 0]], [[0, 0, 0]], "abc", [[1, 0, 0]]), TypeError, "bone_heads"),
    ],
)
def test_input_errors(args, exc, match):
    with pytest.raises(exc, match=match):
        skin_weights(*args)


def test_helper_input_errors():
    V, F, heads, tails = _capsule()
    w = skin_weights(V, F, heads, tails)
    with pytest.raises(ValueError, match="joint_index: expected shape"):
        w.to_joints([0], 3)
    with pytest.raises(ValueError, match="joint_index: expected values"):
        w.to_joints([0, 7], 3)
    with pytest.raises(ValueError, match="positions: expected shape"):
        joint_bones(np.zeros((3, 2)), [-1, 0, 1])
    with pytest.raises(ValueError, match="parents: expected shape"):
        joint_bones(np.zeros((3, 3)), [-1, 0])
    with pytest.raises(ValueError, match="joints: expected at least one"):
        joint_bones(np.zeros((3, 3)), [-1, 0, 1], joints=np.zeros(3, bool))


def _box_bones(V: np.ndarray):
    """The reference dog skeleton stretched onto the mesh's bounding box.

    The longest horizontal axis is taken as forward, so models that face X work too.
    These bones are deliberately rough: the test is that weighting never fails.
    """
    sk = reference_skeleton()
    P = sk.world_positions()
    lo, hi = V.min(axis=0), V.max(axis=0)
    ext = hi - lo
    fwd = 0 if ext[0] > ext[2] else 2
    side = 2 if fwd == 0 else 0
    rlo, rhi = P.min(axis=0), P.max(axis=0)
    u = (P - rlo) / np.maximum(rhi - rlo, 1e-9)
    Q = np.empty_like(P)
    Q[:, fwd] = lo[fwd] + u[:, 2] * ext[fwd]
    Q[:, 1] = lo[1] + u[:, 1] * ext[1]
    Q[:, side] = lo[side] + (0.25 + 0.5 * u[:, 0]) * ext[side]
    idx = sk.bone_segments().joint_index
    kids = [np.flatnonzero(np.array(sk.parents) == j) for j in idx]
    return Q[idx], np.array([Q[k].mean(axis=0) for k in kids])


def _all_models():
    if not MODELS.is_dir():
        return []
    files = []
    for d in sorted(MODELS.iterdir()):
        for suffix in ("*.glb", "*.gltf", "*.obj"):
            files += sorted(d.glob(suffix))
    return files


@pytest.mark.parametrize("path", _all_models(), ids=lambda p: f"{p.parent.name}/{p.name}")
def test_every_model_gets_full_weights(path, models_dir):
    mesh = load_mesh(path)
    heads, tails = _box_bones(mesh.vertices)
    w = skin_weights(mesh.vertices, mesh.faces, heads, tails)
    _assert_valid(w, mesh.num_vertices, len(heads))


# -- visibility and determinism ------------------------------------------------------------


def _parts_scene():
    """The capsule with an eye inside, a far sphere and a shell around it: (V, F)."""
    V, F, _, _ = _capsule()
    eye = trimesh.creation.icosphere(subdivisions=1, radius=0.05)
    SV, SF, _, _ = _capsule(radius=0.36)
    parts = [(V, F), (np.asarray(eye.vertices) + [0, 0, 0.5], eye.faces),
             (np.asarray(eye.vertices) * 3 + [5.0, 0, 0], eye.faces), (SV, SF)]
    offs = np.cumsum([0] + [len(v) for v, _ in parts])
    return (np.concatenate([v for v, _ in parts]),
            np.concatenate([np.asarray(f) + o for (_, f), o in zip(parts, offs)]))


def _walk_reference(V, F, normals, starts, targets, span):
    """`Occluder.visible`'s walk against every triangle at once (float64, no hierarchy)."""
    p0 = V[F[:, 0]]
    e1, e2 = V[F[:, 1]] - p0, V[F[:, 2]] - p0
    eps = 1e-5 * span
    vis = np.ones(len(starts), dtype=bool)
    for r in range(len(starts)):
        d = targets[r] - starts[r]
        dist = np.linalg.norm(d)
        if not dist > 1e-9 * span:
            continue
        d = d / dist
        o, left = starts[r] + eps * d, dist - 2 * eps
        for _ in range(8):
            if not left > 0:
                break
            P = np.cross(d, e2)
            det = (e1 * P).sum(axis=1)
            with np.errstate(divide="ignore", invalid="ignore"):
                S = o - p0
                u = (S * P).sum(axis=1) / det
                Q = np.cross(S, e1)
                v = (Q @ d) / det
                t = (Q * e2).sum(axis=1) / det
            ok = np.flatnonzero((det != 0) & (u >= 0) & (u <= 1) & (v >= 0) & (u + v <= 1) & (t >= 0) & (t <= left))
            if not len(ok):
                break
            k = ok[np.argmin(t[ok])]
            if normals[k] @ d < -1e-5:
                vis[r] = False
                break
            o, left = o + (t[k] + eps) * d, left - (t[k] + eps)
    return vis


def test_embree_visibility_walks_like_a_search_of_every_triangle():
    """A torus (rays from it to points around cross its far side, front faces first)
    inside a shell around the capsule: each component is tested against itself only.
    Embree works in float32: it may differ on rays within round-off of an edge."""
    torus = trimesh.creation.torus(major_radius=0.25, minor_radius=0.08)
    SV, SF, _, _ = _capsule(radius=0.36)
    V = np.concatenate([np.asarray(torus.vertices), SV])
    F = np.concatenate([np.asarray(torus.faces), SF + len(torus.vertices)])
    solver = BoneHeatSolver(V, F)
    assert solver.num_components == 2 and set(solver._occluders) == {0, 1}
    rng = np.random.default_rng(3)
    c = int(solver.component[solver.index[0]])  # the torus (input vertex 0 is on it)
    verts = rng.choice(np.flatnonzero(solver.component == c), 400)
    targets = rng.normal(size=(400, 3)) * 0.3
    vis = solver._occluders[c].visible(solver.V[verts], targets)
    keep = solver.component[solver.F[:, 0]] == c
    ref = _walk_reference(solver.V, solver.F[keep], solver._face_normals[keep], solver.V[verts], targets, solver.span)
    assert np.count_nonzero(vis != ref) <= 2
    assert 0.1 < vis.mean() < 0.9
    assert solver._occluders[c].visible(solver.V[verts[:3]], solver.V[verts[:3]]).all()  # zero length: visible


def test_blind_components_take_their_nearest_bones(monkeypatch):
    V, F = _parts_scene()
    heads, tails = np.array([[0, 0, -1.0], [0, 0, 0.07]]), np.array([[0, 0, -0.05], [0, 0, 1.0]])
    monkeypatch.setattr(BoneHeatSolver, "_visibility", lambda self, near, h, t: np.zeros(len(near.rows), bool))
    w = skin_weights(V, F, heads, tails)
    assert (w.components, w.blind_components) == (4, 4)
    _assert_valid(w, len(V), 2)


def _husky_and_its_bones():
    from quadrig.io.gltf_read import read_rig

    path = MODELS / "quaternius-husky" / "Husky.glb"
    mesh = load_mesh(path)
    return mesh, read_rig(path, mesh, fps=30).bones()


def _digest(w: SkinWeights) -> str:
    return hashlib.sha256(w.indices.tobytes() + w.weights.tobytes()).hexdigest()


_FRESH = """
import hashlib, sys
from quadrig.io.gltf_read import read_rig
from quadrig.io.mesh import load_mesh
from quadrig.skin import skin_weights
mesh = load_mesh(sys.argv[1])
b = read_rig(sys.argv[1], mesh, fps=30).bones()
w = skin_weights(mesh.vertices, mesh.faces, b.heads, b.tails)
print(hashlib.sha256(w.indices.tobytes() + w.weights.tobytes()).hexdigest())
"""


def test_weights_are_bit_identical_whatever_ran_before(models_dir, monkeypatch):
    """The husky's weights, then skin calls on other inputs (islands, the intrinsic
    Laplacian, CHOLMOD, a solver reused for other bones), then the husky's again, and
    once more in a fresh process: the same bytes each time."""
    import quadrig.skin.sparse_solve as S

    mesh, bones = _husky_and_its_bones()
    first = skin_weights(mesh.vertices, mesh.faces, bones.heads, bones.tails)
    V, F, heads, tails = _capsule()
    skin_weights(*_parts_scene(), heads, tails)
    skin_weights(V, F, heads, tails, laplacian="intrinsic")
    solver = BoneHeatSolver(mesh.vertices, mesh.faces)
    solver.solve(bones.heads[:5], bones.tails[:5] * 1.01)
    with monkeypatch.context() as m:
        m.setattr(S, "CHOLMOD_MIN_SIZE", 0)
        skin_weights(V, F, heads, tails)
        skin_weights(mesh.vertices, mesh.faces, bones.heads[::2], bones.tails[::2])
    again = skin_weights(mesh.vertices, mesh.faces, bones.heads, bones.tails)
    reused = solver.solve(bones.heads, bones.tails)
    assert again.indices.tobytes() == first.indices.tobytes()
    assert again.weights.tobytes() == first.weights.tobytes()
    assert _digest(reused) == _digest(first)
    path = str(models_dir / "quaternius-husky" / "Husky.glb")
    fresh = subprocess.run([sys.executable, "-c", _FRESH, path], capture_output=True, text=True, check=True, timeout=300)
    assert fresh.stdout.strip() == _digest(first)
