"""Bone-heat skin weights: exact behaviour on small meshes, robustness, every real model."""

from __future__ import annotations

from importlib import util as importlib_util

import numpy as np
import pytest
import trimesh

from quadrig.io.mesh import load_mesh
from quadrig.skeleton import reference_skeleton
from quadrig.skin import BoneHeatSolver, SkinWeights, joint_bones, skin_weights

from conftest import MODELS


@pytest.fixture(autouse=True)
def _default_path_is_numpy(monkeypatch):
    """Whatever an earlier test loaded, ``accelerate=None`` means numpy in each test here
    (its path is the test's own choice, not the run order's); the kernels load again,
    from the imported module, where a test asks for them."""
    import quadrig.skin.weights as W

    monkeypatch.setattr(W, "_LOADED_KERNELS", None)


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
    import quadrig.skin.weights as W

    V, F, heads, tails = _capsule()
    a = skin_weights(V, F, heads, tails).dense()
    monkeypatch.setattr(W, "_CHOLMOD_MIN_SIZE", 0)
    b = skin_weights(V, F, heads, tails).dense()
    np.testing.assert_allclose(a, b, atol=1e-9)


def test_banded_and_sparse_lu_solvers_agree(monkeypatch):
    import quadrig.skin.weights as W

    sphere = trimesh.creation.icosphere(subdivisions=2)  # 162 vertices, one part
    V = np.asarray(sphere.vertices) * [1.0, 0.6, 2.0]
    F = np.asarray(sphere.faces)
    heads = np.array([[0, 0, -1.5], [0, 0, -0.5], [0, 0, 0.5]])
    tails = np.array([[0, 0, -0.5], [0, 0, 0.5], [0, 0, 1.5]])
    solver = BoneHeatSolver(V, F, accelerate=False)  # (the numpy structures are tested below)
    assert solver._banded(3) is not None  # small and in one part: the banded solver
    banded = solver.solve(heads, tails).dense()
    monkeypatch.setattr(W, "_BAND_MAX_SIZE", 0)
    lu = BoneHeatSolver(V, F, accelerate=False).solve(heads, tails).dense()
    np.testing.assert_allclose(banded, lu, atol=1e-9)
    # The band solve itself, against SuperLU, and its refusal of an indefinite matrix.
    K = solver._K
    band = W._Band.build(K, solver._graph, 0)
    assert band.w < solver.V.shape[0] // 4
    data = K.data.copy()
    data[K.diag] += 0.01
    rhs = np.random.default_rng(0).random((K.n, 5))
    np.testing.assert_allclose(band.solve(data, rhs), W._solve_spd(K.matrix(data), rhs), atol=1e-9)
    assert band.solve(-data, rhs) is None


def _random_points_and_bones(rng):
    """700 random points (more than one block) with unit normals, and 12 random bones:
    bone 3 of zero length (a point), bones 5 and 7 identical (they tie everywhere)."""
    X = rng.normal(size=(700, 3))
    normals = rng.normal(size=(700, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    heads = rng.normal(size=(12, 3))
    tails = heads + rng.normal(size=(12, 3)) * 0.5
    tails[3] = heads[3]
    heads[7], tails[7] = heads[5], tails[5]
    return X, normals, heads, tails


def test_nearest_bones_match_the_full_distance_matrix():
    import quadrig.skin.weights as W

    X, normals, heads, tails = _random_points_and_bones(np.random.default_rng(1))
    near = W._nearest_bones(W._point_terms(X, normals), heads, tails)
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
    tie_r, tie_b = np.nonzero(aware <= aware.min(axis=1, keepdims=True) * (1 + W._TIE))
    np.testing.assert_array_equal(near.rows, tie_r)
    np.testing.assert_array_equal(near.bones, tie_b)
    np.testing.assert_allclose(near.t, t[tie_r, tie_b], atol=1e-12)
    assert {5, 7} <= set(near.bones[near.rows == near.rows[near.bones == 7][0]])


def test_small_solves_run_blas_on_one_thread():
    import quadrig.skin.weights as W

    controller = W._blas_controller()
    if controller is None:
        pytest.skip("every BLAS already runs one thread (or threadpoolctl is missing)")
    with W._one_blas_thread():
        assert all(lib.num_threads == 1 for lib in controller.select(user_api="blas").lib_controllers)
    # Restored afterwards.
    assert any(lib.num_threads > 1 for lib in controller.select(user_api="blas").lib_controllers)


def test_blas_threads_are_looked_at_on_each_solve():
    """A first solve inside the caller's one-thread limit does not stop later solves, out
    of it, from limiting BLAS themselves."""
    import quadrig.skin.weights as W

    if W._blas_controller() is None:
        pytest.skip("every BLAS already runs one thread (or threadpoolctl is missing)")
    from threadpoolctl import threadpool_limits

    W._blas_libraries.cache_clear()
    with threadpool_limits(limits=1, user_api="blas"):
        assert W._blas_controller() is None  # nothing to limit
    assert W._blas_controller() is not None


def test_weld_survives_hash_collisions(monkeypatch):
    import quadrig.skin.weights as W

    V, F, _, _ = _capsule()
    V3, F3 = V[F.ravel()], np.arange(3 * len(F)).reshape(-1, 3)  # unwelded
    a = W._weld(V3, F3, 1e-7)
    monkeypatch.setattr(W, "_HASH", np.zeros(3, dtype=np.int64))  # every cell collides
    b = W._weld(V3, F3, 1e-7)
    assert len(a[0]) == len(b[0]) == len(V)
    # Same partition of the input vertices, same merged positions.
    np.testing.assert_array_equal(a[0][a[2]], b[0][b[2]])
    np.testing.assert_array_equal(a[0][a[1]], b[0][b[1]])


def test_weld_hash_separates_every_coordinate(monkeypatch):
    """Cells that differ in one coordinate only (a column of vertices along z, along x,
    along y) get different hashes: the weld never needs its fallback sort there."""
    import quadrig.skin.weights as W

    def no_fallback(*args, **kwargs):
        raise AssertionError("the weld fell back to sorting coordinates: a hash collision")

    t = np.linspace(0.0, 1.0, 500)
    for axis in range(3):
        V = np.zeros((500, 3))
        V[:, axis] = t
        V[:, (axis + 1) % 3] = 0.25  # off the axis itself
        F = np.stack([np.arange(498), np.arange(1, 499), np.arange(2, 500)], axis=1)
        monkeypatch.setattr(np, "lexsort", no_fallback)
        Vw, Fw, index = W._weld(V, F, 1e-7)
        monkeypatch.undo()
        assert len(Vw) == 500 and np.array_equal(Vw[index], V)


def test_cotan_laplacian_matches_robust_laplacian_and_stays_psd():
    import robust_laplacian

    import quadrig.skin.weights as W

    # On a Delaunay mesh (an icosphere) the cotangent Laplacian is the intrinsic one.
    sphere = trimesh.creation.icosphere(subdivisions=2)
    V, F = np.asarray(sphere.vertices), np.asarray(sphere.faces)
    L, area = W._cotan_laplacian(V, F)
    R, _ = robust_laplacian.mesh_laplacian(V, F)
    np.testing.assert_allclose(L.toarray(), R.toarray(), atol=1e-9)
    np.testing.assert_allclose(area.sum(), sphere.area, rtol=1e-9)
    # Non-manifold fins, a duplicated face and a zero-area face: finite, symmetric,
    # rows sum to 0, no negative eigenvalue.
    V = np.array([[0, 0, 0], [0, 0, 1], [1, 0, 0.5], [-1, 0, 0.5], [0, 1, 0.5], [0.5, 0, 0.25]], float)
    F = np.array([[0, 1, 2], [0, 1, 3], [0, 1, 4], [0, 1, 4], [0, 5, 2]])
    L, area = W._cotan_laplacian(V, F)
    D = L.toarray()
    assert np.isfinite(D).all() and (area > 0).all()
    np.testing.assert_allclose(D, D.T)
    np.testing.assert_allclose(D.sum(axis=1), 0.0, atol=1e-9)
    assert np.linalg.eigvalsh(D).min() > -1e-9 * np.abs(D).max()


def test_intrinsic_laplacian_option_agrees():
    V, F, heads, tails = _capsule()
    a = skin_weights(V, F, heads, tails).dense()
    b = skin_weights(V, F, heads, tails, laplacian="intrinsic").dense()
    np.testing.assert_allclose(a, b, atol=1e-3)
    with pytest.raises(ValueError, match="laplacian: expected 'cotan' or 'intrinsic', got 'fem'"):
        skin_weights(V, F, heads, tails, laplacian="fem")


def test_embree_and_trimesh_rays_agree(monkeypatch):
    import builtins

    V, F, heads, tails = _capsule()
    SV, SF, _, _ = _capsule(radius=0.36)  # a shell: rays from it cross the body's back faces
    V2, F2 = np.concatenate([V, SV]), np.concatenate([F, SF + len(V)])
    # (the numpy path: the numba path casts its rays through its own hierarchy)
    a = skin_weights(V2, F2, heads, tails, accelerate=False)
    real_import = builtins.__import__

    def no_embreex(name, *args, **kwargs):
        if name.startswith("embreex"):
            raise ImportError(name)
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_embreex)
    b = skin_weights(V2, F2, heads, tails, accelerate=False)
    np.testing.assert_allclose(a.dense(), b.dense(), atol=1e-9)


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
    idx, _, _ = sk.bone_segments()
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


# -- the optional numba kernels (quadrig.skin._fast): same weights as the numpy path --------


def _same_weights(V, F, heads, tails, **kw):
    """Weights from the numba kernels and from numpy agree to 1e-12, with the same
    bookkeeping; returns the numba result.

    Where two bones tie for the 4th influence (left and right bones of a symmetric
    rig), round-off decides which one is kept: there the weights must still agree
    and the swapped bones must be tied in the heat solution.
    """
    import quadrig.skin.weights as W

    sa, sb = BoneHeatSolver(V, F, accelerate=False, **kw), BoneHeatSolver(V, F, accelerate=True, **kw)
    assert sa._fast is None and sb._fast is not None
    # The same rays for both: the kernels' float64 walk and embree's float32 casts
    # disagree on a few rays in 10⁴ (test_ray_tree_agrees_with_embree_on_every_model).
    assert set(sa._intersectors) == set(sb._intersectors)
    sa._intersectors = sb._intersectors
    a, b = sa.solve(heads, tails), sb.solve(heads, tails)
    np.testing.assert_allclose(b.weights, a.weights, rtol=0, atol=1e-12)
    assert (b.fallback_vertices, b.components, b.blind_components) == (a.fallback_vertices, a.components,
                                                                        a.blind_components)
    swapped = np.flatnonzero((np.sort(a.indices, axis=1) != np.sort(b.indices, axis=1)).any(axis=1))
    same = np.setdiff1d(np.arange(a.num_vertices), swapped)
    np.testing.assert_allclose(b.dense()[same], a.dense()[same], rtol=0, atol=1e-12)
    if len(swapped):
        heat, _ = sa._solve_heat(heads, tails, W._Progress(False, 0, 1))
        for v in swapped:
            row = heat[sa.index[v]]
            only_a, only_b = set(a.indices[v]) - set(b.indices[v]), set(b.indices[v]) - set(a.indices[v])
            assert all(abs(row[i] - row[j]) <= 1e-9 for i in only_a for j in only_b)
    _assert_valid(b, len(np.asarray(V)), len(np.asarray(heads)))
    return b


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


def _both_visibilities(V, F, heads, tails):
    """(c,) bool visibility of the nearest (vertex, bone) pairs by embree (numpy path)
    and by the kernels' hierarchy (numba path)."""
    import quadrig.skin.weights as W

    sa, sb = BoneHeatSolver(V, F, accelerate=False), BoneHeatSolver(V, F, accelerate=True)
    near = W._nearest_bones(sa._points, heads, tails)
    return sa._visibility(near, heads, tails), sb._visibility(near, heads, tails)


def _walk_reference(V, F, normals, starts, targets, span):
    """`_Occluder.visible`'s walk against every triangle at once (float64, no hierarchy)."""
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


def test_ray_tree_walks_like_a_search_of_every_triangle():
    pytest.importorskip("numba")
    import quadrig.skin._fast as fast
    import quadrig.skin.weights as W

    # A torus (rays from it to points around cross its far side, front faces first)
    # inside a shell around the capsule: each component is tested against itself only.
    torus = trimesh.creation.torus(major_radius=0.25, minor_radius=0.08)
    SV, SF, _, _ = _capsule(radius=0.36)
    V = np.concatenate([np.asarray(torus.vertices), SV])
    F = np.concatenate([np.asarray(torus.faces), SF + len(torus.vertices)])
    solver = BoneHeatSolver(V, F, accelerate=True)
    span = solver.span
    assert solver.num_components == 2 and set(solver._intersectors) == {0, 1}
    rng = np.random.default_rng(3)
    c = solver.component[solver.index[0]]  # the torus (input vertex 0 is on it)
    mine = np.flatnonzero(solver.component == c)
    verts = rng.choice(mine, 400)
    targets = rng.normal(size=(400, 3)) * 0.3
    vis = solver._visible(verts, targets, int(c))
    keep = solver.component[solver.F[:, 0]] == c
    ref = _walk_reference(solver.V, solver.F[keep], solver._face_normals[keep], solver.V[verts], targets, span)
    np.testing.assert_array_equal(vis, ref)
    assert 0.1 < vis.mean() < 0.9
    # Zero-length segments are visible; a hierarchy of one leaf walks alike.
    assert solver._visible(verts[:3], solver.V[verts[:3]], int(c)).all()
    key, face = fast.bvh_keys(solver.V, solver.F, np.where(keep, 0, -1))
    order = np.argsort(key)
    tree = fast.bvh_build(solver.V, solver.F, key[order], face[order], 1, 10 ** 6)
    assert len(tree[1]) == 1 and tree[1][0] == -1
    one = W._TreeOccluder(fast, tree, solver._face_normals, 0)
    np.testing.assert_array_equal(one.visible(solver.V[verts], targets, span), ref)


def test_ray_tree_agrees_with_embree_on_synthetic_parts():
    pytest.importorskip("numba")
    V, F = _parts_scene()
    torus = trimesh.creation.torus(major_radius=0.25, minor_radius=0.08)
    V = np.concatenate([V, np.asarray(torus.vertices) + [0, 0.6, 0]])
    F = np.concatenate([F, np.asarray(torus.faces) + len(V) - len(torus.vertices)])
    heads = np.array([[0, 0, -1.0], [0, 0, 0.0], [0, 0.6, -0.05]])
    tails = np.array([[0, 0, 0.0], [0, 0, 1.0], [0, 0.6, 0.05]])
    a, b = _both_visibilities(V, F, heads, tails)
    np.testing.assert_array_equal(a, b)
    assert 0 < a.mean() < 1


@pytest.mark.parametrize("path", _all_models(), ids=lambda p: f"{p.parent.name}/{p.name}")
def test_ray_tree_agrees_with_embree_on_every_model(path, models_dir):
    """Embree works in float32, the kernels' hierarchy in float64: they differ only on
    rays that pass within round-off of an edge (the mid-plane of a symmetric mesh is
    full of them) or graze a face at their start, 0–3 rays in 10⁴ on these models."""
    pytest.importorskip("numba")
    mesh = load_mesh(path)
    heads, tails = _box_bones(mesh.vertices)
    a, b = _both_visibilities(mesh.vertices, mesh.faces, heads, tails)
    assert np.count_nonzero(a != b) <= max(1, 1e-3 * len(a))


def test_numba_kernels_give_the_same_weights_on_synthetic_meshes(monkeypatch):
    pytest.importorskip("numba")
    V, F, heads, tails = _capsule()
    assert BoneHeatSolver(V, F, accelerate=True)._fast is not None
    _same_weights(V, F, heads, tails)  # one part: the banded solver
    _same_weights(V * 1e3 + 7.0, F, heads * 1e3 + 7.0, tails * 1e3 + 7.0)
    _same_weights(V, F, heads, tails, laplacian="intrinsic")
    # Islands (inside, far, a shell), unwelded faces and a vertex in no face: SuperLU,
    # per-component visibility, a blind component, the nearest-bone fallback.
    V2, F2 = _parts_scene()
    V3 = np.vstack([V2[F2.ravel()], [[0.0, 3.0, 0.0]]])
    F3 = np.arange(3 * len(F2)).reshape(-1, 3)
    w = _same_weights(V3, F3, heads, tails)
    assert (w.components, w.fallback_vertices) == (4, 1)
    # Components that see no bone take their nearest bone (bones without a shared end:
    # a blind vertex exactly tied between two bones takes either, by round-off).
    monkeypatch.setattr(BoneHeatSolver, "_visible", lambda self, verts, targets, comp: np.zeros(len(verts), bool))
    gap_heads, gap_tails = np.array([[0, 0, -1.0], [0, 0, 0.07]]), np.array([[0, 0, -0.05], [0, 0, 1.0]])
    assert _same_weights(V3, F3, gap_heads, gap_tails).blind_components == 4
    assert _same_weights(V, F, gap_heads, gap_tails).blind_components == 1
    monkeypatch.undo()
    # Non-manifold fins, a duplicated and a zero-area face; one triangle and one bone.
    Vn = np.array([[0, 0, 0], [0, 0, 1], [1, 0, 0.5], [-1, 0, 0.5], [0, 1, 0.5], [0.5, 0, 0.25]], float)
    Fn = np.array([[0, 1, 2], [0, 1, 3], [0, 1, 4], [0, 1, 4], [0, 5, 2]])
    _same_weights(Vn, Fn, [[0, -0.2, 0], [0, -0.2, 0.5]], [[0, -0.2, 0.5], [0, -0.2, 1.0]])
    _same_weights([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]], [[0, 0, 1]], [[1, 0, 1]])
    # More points than one nearest-bone block (4096), 5 bones with two identical (ties).
    S = trimesh.creation.icosphere(subdivisions=5)  # 10,242 vertices
    hb = np.array([[0, 0, -1.5], [0, 0, -0.7], [0, 0, 0.0], [0, 0, 0.0], [0, 0, 0.7]])
    tb = np.array([[0, 0, -0.7], [0, 0, 0.0], [0, 0, 0.7], [0, 0, 0.7], [0, 0, 1.5]])
    _same_weights(np.asarray(S.vertices) * [1.0, 0.6, 2.0], S.faces, hb, tb)


def test_numba_kernels_match_the_numpy_stages():
    pytest.importorskip("numba")
    import quadrig.skin._fast as fast
    import quadrig.skin.weights as W

    V, F, heads, tails = _capsule()
    V3, F3 = V[F.ravel()], np.arange(3 * len(F)).reshape(-1, 3)  # unwelded
    Vw, Fw, index = W._weld(V3, F3, 1e-7)
    lo = V3.min(axis=0)
    key, h, order = W._weld_cells(V3, 1e-7, lo)
    for hash_ in (h, np.zeros_like(h)):  # real hash; every cell colliding
        idx, first, faces, used = fast.weld(key, hash_, np.argsort(hash_, kind="stable"), F3)
        assert used.all() and len(first) == len(Vw)
        np.testing.assert_array_equal(V3[first][idx], Vw[index])  # the same partition and positions
        np.testing.assert_array_equal(V3[first][faces], Vw[Fw])
    np.testing.assert_array_equal(fast.weld(key, h, order, F3)[0], index)  # same numbering
    solver = BoneHeatSolver(V, F, accelerate=False)
    K = solver._K
    data, indices, indptr, diag, area, fn, normals = fast.cotan_parts(solver.V, solver.F, 1e-5)
    np.testing.assert_array_equal(indices, K.indices)
    np.testing.assert_array_equal(indptr, K.indptr)
    np.testing.assert_array_equal(diag, K.diag)
    np.testing.assert_allclose(data, K.data, rtol=1e-13, atol=1e-13 * np.abs(K.data).max())
    np.testing.assert_allclose(area, solver.mass, rtol=1e-12)
    np.testing.assert_allclose(fn, solver._face_normals, atol=1e-15)
    np.testing.assert_allclose(normals, solver.normals, atol=1e-15)
    count, label = fast.components(indices, indptr)
    assert count == 1 and (label == 0).all()
    # Nearest bones on random points, with a point bone and two identical bones (ties).
    rng = np.random.default_rng(1)
    X, nrm, hb, tb = _random_points_and_bones(rng)  # (rng goes on to the band's right-hand side)
    P = W._point_terms(X, nrm)
    ref = W._nearest_bones(P, hb, tb)
    rows, bones, t, d_near, closest = fast.nearest(X, nrm, hb, tb, W._TIE, P.centre)
    np.testing.assert_array_equal(rows, ref.rows)
    np.testing.assert_array_equal(bones, ref.bones)
    np.testing.assert_array_equal(closest, ref.closest)
    np.testing.assert_allclose(d_near, ref.d_near, rtol=1e-12)
    np.testing.assert_allclose(t, ref.t, atol=1e-12)
    # The envelope: from vertex 0 the numbering and width of the numpy band, the same solve.
    band = W._Band.build(K, solver._graph, 0)
    env = W._Envelope.build(fast, K, np.arange(K.n))
    np.testing.assert_array_equal(env.order, band.order)
    assert env.w == band.w
    _assert_envelope_holds(K, env)
    h = np.full(K.n, 0.01)
    data = K.data.copy()
    data[K.diag] += h
    rhs = rng.random((K.n, 3))
    # (the kernel factorises by itself, LAPACK in blocks: round-off differs, and with
    # h = 0.01 the system amplifies it to ~1e-12 of the solution's size)
    np.testing.assert_allclose(env.solve(fast, K, h, rhs), band.solve(data, rhs), rtol=1e-11, atol=0)
    assert env.solve(fast, W._Stiffness(-K.data, K.indices, K.indptr, K.diag), -h, rhs) is None


def _assert_envelope_holds(K, env) -> None:
    """Every entry of K lies in its column's envelope, in the envelope's numbering."""
    r = env.inv[K.indices]
    c = np.repeat(env.inv, np.diff(K.indptr))
    low = r >= c
    assert (r[low] - c[low] <= env.ext[c[low]]).all()
    assert env.w == env.ext.max() and (env.ext >= 0).all()
    np.testing.assert_array_equal(np.sort(env.order), np.arange(K.n))
    np.testing.assert_array_equal(env.order[env.inv], np.arange(K.n))


def test_envelope_solver_on_several_parts():
    pytest.importorskip("numba")
    import scipy.sparse.linalg as spl

    import quadrig.skin._fast as fast
    import quadrig.skin.weights as W

    V, F = _parts_scene()
    solver = BoneHeatSolver(V, F, accelerate=True)
    K = solver._K
    key = solver.V[:, 2]
    env = W._Envelope.build(fast, K, np.argsort(key, kind="stable"))
    _assert_envelope_holds(K, env)
    # Each part is numbered in one run, from its vertex of lowest key.
    comp = solver.component[env.order]
    assert np.count_nonzero(comp[1:] != comp[:-1]) == solver.num_components - 1
    firsts = env.order[np.flatnonzero(np.concatenate([[True], comp[1:] != comp[:-1]]))]
    for v in firsts:
        assert key[v] == key[solver.component == solver.component[v]].min()
    h = solver.mass * 100.0
    rhs = np.random.default_rng(5).random((K.n, 4))
    ref = spl.spsolve(K.matrix(K.plus_diagonal(h)).tocsc(), rhs)
    np.testing.assert_allclose(env.solve(fast, K, h, rhs), ref, rtol=1e-9, atol=1e-12)
    assert env.cost(4) < env.cost(40)


@pytest.mark.parametrize("accelerate", [False, True])
def test_a_solve_does_not_depend_on_earlier_solves(accelerate):
    """The small-system solver's numbering is chosen per solve (for its number of bones),
    so a solver reused for other bones gives what a fresh one gives, bit for bit."""
    if accelerate:
        pytest.importorskip("numba")
    sphere = trimesh.creation.icosphere(subdivisions=2)  # 162 vertices: the small solvers
    V, F = np.asarray(sphere.vertices) * [1.0, 0.6, 2.0], np.asarray(sphere.faces)
    heads = np.array([[0, 0, -1.5], [0, 0, -0.5], [0, 0, 0.5], [0, 0.2, 0.8]])
    tails = np.array([[0, 0, -0.5], [0, 0, 0.5], [0, 0, 1.5], [0, 0.4, 1.2]])
    used = BoneHeatSolver(V, F, accelerate=accelerate)
    used.solve(heads[:1], tails[:1])
    assert (used._banded(4) if not accelerate else used._envelope(4)) is not None
    a = used.solve(heads, tails)
    b = BoneHeatSolver(V, F, accelerate=accelerate).solve(heads, tails)
    np.testing.assert_array_equal(a.indices, b.indices)
    np.testing.assert_array_equal(a.weights, b.weights)


def test_accelerate_choice(monkeypatch):
    import sys

    import quadrig.skin.weights as W

    V, F, heads, tails = _capsule()
    with pytest.raises(TypeError, match="accelerate: expected True, False or None, got 'yes'"):
        BoneHeatSolver(V, F, accelerate="yes")
    # Not loaded: the default stays on numpy (loading costs more than one mesh gains).
    monkeypatch.setattr(W, "_LOADED_KERNELS", None)
    assert BoneHeatSolver(V, F)._fast is None
    if importlib_util.find_spec("numba") is not None:
        assert BoneHeatSolver(V, F, accelerate=True)._fast is not None
        assert BoneHeatSolver(V, F)._fast is not None  # loaded now, so the default uses them
        assert BoneHeatSolver(V, F, accelerate=False)._fast is None
    # Without numba: accelerate=True says what to install, None stays on numpy.
    monkeypatch.setattr(W, "_LOADED_KERNELS", None)
    monkeypatch.delitem(sys.modules, "quadrig.skin._fast", raising=False)
    monkeypatch.delattr("quadrig.skin._fast", raising=False)
    monkeypatch.setitem(sys.modules, "numba", None)  # makes `import numba` fail
    with pytest.raises(ImportError, match=r"accelerate=True needs numba: pip install 'quadrig\[fast\]'"):
        BoneHeatSolver(V, F, accelerate=True)
    assert BoneHeatSolver(V, F)._fast is None


@pytest.mark.parametrize("path", _all_models(), ids=lambda p: f"{p.parent.name}/{p.name}")
def test_numba_kernels_give_the_same_weights_on_every_model(path, models_dir):
    pytest.importorskip("numba")
    mesh = load_mesh(path)
    heads, tails = _box_bones(mesh.vertices)
    _same_weights(mesh.vertices, mesh.faces, heads, tails)
