"""The browser viewer: session logic without a browser, and the page in headless Chromium.

The browser tests start the viewer in this process on a free port and drive
Debian's Chromium through Playwright (no browser download). They move the h slider
from the page, check the server's skeleton, read the mesh and the skeleton back from
screenshot pixels, hover joints for their names, and validate the GLB the Export
button downloads. The page is quadrig's patched build of viser's client
(``quadrig/viewer/client``).
"""

from __future__ import annotations

import json
import math
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
from conftest import _missing

from quadrig import ControlParams, load_params, reference_skeleton
from quadrig.examples import example_path
from quadrig.io.mesh import load_mesh
from quadrig.viewer import ViewerSession, initial_placement, read_landmarks

# -- the session, without a browser ------------------------------------------------------------


@pytest.fixture(scope="module")
def husky_session():
    return ViewerSession(load_mesh(example_path()), reference_skeleton())


def test_initial_placement_stands_on_the_mesh_floor():
    m = load_mesh(example_path())
    pl = initial_placement(m.vertices, reference_skeleton())
    s = ViewerSession(m, reference_skeleton(), pl)
    P = s.joint_positions()
    paws = [s.skeleton.index(n) for n in ("front_paw_l", "front_paw_r", "hind_paw_l", "hind_paw_r")]
    assert np.allclose(P[paws, 1], m.vertices[:, 1].min())
    # Nose-to-tail length equals the mesh's z extent.
    assert P[:, 2].max() - P[:, 2].min() == pytest.approx(np.ptp(m.vertices[:, 2]))


def test_set_param_moves_pelvis_keeps_paws(husky_session):
    s = husky_session
    s.reset()
    i_p, i_paw = s.skeleton.index("pelvis"), s.skeleton.index("hind_paw_l")
    before = s.joint_positions().copy()
    s.set_param("pelvis_height", s.params.pelvis_height + 0.1)
    after = s.joint_positions()
    assert after[i_p, 1] - before[i_p, 1] == pytest.approx(0.1)
    assert np.allclose(after[i_paw], before[i_paw])
    # Back to the same value gives the same skeleton bit for bit.
    s.reset()
    assert np.array_equal(s.joint_positions(), before)


def test_scale_slider_keeps_proportions(husky_session):
    s = husky_session
    s.reset()
    P0 = s.skeleton.world_positions().copy()
    s.set_param("scale", s.params.scale * 1.5)
    assert np.allclose(s.skeleton.world_positions(), P0 * 1.5)
    s.reset()


def test_slider_specs_cover_every_parameter_in_display_units(husky_session):
    s = husky_session
    s.reset()
    from quadrig import PARAM_NAMES

    for name in PARAM_NAMES:
        spec = s.slider(name)
        assert spec.lo < spec.hi and spec.lo <= spec.value <= spec.hi, name
        assert spec.step > 0
    phi = s.slider("ankle_angle")
    assert phi.unit == "°" and phi.value == pytest.approx(math.degrees(s.params.ankle_angle))
    assert ViewerSession.from_display("ankle_angle", 90.0) == pytest.approx(math.pi / 2)
    assert "[u]" in s.slider("pelvis_height").label and s.slider("pelvis_height").label.startswith("h ")
    assert s.slider("front_leg_stretch").unit == "ratio" and "[ratio]" in s.slider("femur_ratio").label


def test_bone_poses_are_wxyz_of_the_world_rotations(husky_session):
    s = husky_session
    s.reset()
    s.set_param("neck_bend", 0.3)
    wxyz, pos = s.bone_poses_wxyz()
    from scipy.spatial.transform import Rotation

    R = Rotation.from_quat(wxyz[:, [1, 2, 3, 0]]).as_matrix()
    assert np.allclose(R, s.skeleton.world_rotation_matrices(), atol=1e-12)
    assert np.allclose(pos, s.joint_positions())
    s.reset()


def test_error_table_against_ground_truth(husky_session, models_dir):
    s = husky_session
    s.reset()
    marks = read_landmarks((models_dir / "quaternius-husky" / "Husky.landmarks.json").read_bytes())
    t = s.error_table(marks)
    assert set(t.errors.names) == {n for n in marks if s.skeleton.has(n)}
    e = np.array([np.linalg.norm(t.actual[n] - marks[n]) for n in t.errors.names])
    assert np.allclose(t.errors.per_joint, e)
    assert t.errors.total_rss == pytest.approx(np.sqrt((e * e).sum()))
    md = t.markdown()
    assert "| pelvis |" in md and "Σe" in md


def test_params_json_roundtrip(husky_session, tmp_path):
    s = husky_session
    s.reset()
    s.set_param("tail_curl", 0.5)
    (tmp_path / "p.json").write_text(s.params_json())
    assert load_params(tmp_path / "p.json", reference_skeleton()) == s.params
    s.reset()


def test_auto_fit_and_landmark_fit_go_through_the_fit_module(husky_session):
    s = husky_session
    fit = s.auto_fit()
    assert s.params == fit.params == s.base
    assert np.allclose(s.joint_positions(), fit.skeleton.world_positions())
    # Drag one handle 0.1 units up: the landmark fit follows it.
    targets = s.landmark_targets()
    targets["withers"] = targets["withers"] + [0.0, 0.1, 0.0]
    fit2 = s.fit_to_landmarks(targets)
    assert np.allclose(s.joint_positions(), fit2.skeleton.world_positions())
    w = s.skeleton.index("withers")
    assert np.linalg.norm(s.joint_positions()[w] - targets["withers"]) < np.linalg.norm(fit.skeleton.world_positions()[w] - targets["withers"])
    assert fit2.params.scale == fit.params.scale  # a drag reshapes, it does not resize


def test_a_fit_placed_in_the_session_is_its_params_skeleton_bit_for_bit(husky_session):
    # The session takes a fit's canonical skeleton rather than making it again; it is the
    # skeleton its parameters give, as `set_params` makes it.
    from quadrig.skeleton import apply_params

    s = husky_session
    for make in (s.auto_fit, lambda: s.fit_to_landmarks(s.landmark_targets())):
        fit = make()  # each fit checked right after it is placed (not both made first)
        assert s.params == fit.params and s.skeleton == apply_params(s.rest, fit.params)
        assert np.array_equal(s.joint_positions(), s.joint_positions(apply_params(s.rest, fit.params)))
    s.reset()
    assert s.skeleton == apply_params(s.rest, s.base)


def test_mirror_point_maps_left_joints_onto_right_ones(husky_session):
    s = husky_session
    s.auto_fit()  # a placement with a yaw and a translation
    P = s.joint_positions()
    size = np.ptp(P, axis=0).max()
    for n in ("front_paw_l", "hip_l", "ear_l"):
        m = n[:-2] + "_r"
        np.testing.assert_allclose(s.mirror_point(P[s.skeleton.index(n)]), P[s.skeleton.index(m)], atol=1e-12 * size)
    p = np.array([0.3, -1.2, 2.5])
    np.testing.assert_allclose(s.mirror_point(s.mirror_point(p)), p, atol=1e-12)
    pelvis = P[s.skeleton.index("pelvis")]  # on the midline plane: its own image
    np.testing.assert_allclose(s.mirror_point(pelvis), pelvis, atol=1e-12 * size)


def test_weights_follow_the_skeleton_and_export_rigged_animated_glb(husky_session, tmp_path, gltf_validator):
    s = husky_session
    s.auto_fit()
    msgs = []
    w = s.compute_weights(lambda f, t: msgs.append(f))
    assert msgs[0] < msgs[-1] == 1.0
    assert np.allclose(w.dense().sum(axis=1), 1.0)
    # At the bind pose the skinned mesh is the mesh; bones' bind poses are the skeleton's.
    assert np.allclose(s.skinned_vertices(), s.vertices, atol=1e-9)
    wxyz, P = s.bind_poses_wxyz()
    assert np.allclose(P, s.joint_positions())
    colors = s.weight_colors("hip_l")
    assert colors.shape == (len(s.vertices), 3) and colors.dtype == np.uint8
    # Lower the pelvis by a fifth, or to near its lower bound if that is closer: the mesh
    # follows (paws stay, the back comes down).
    h, lo = s.params.pelvis_height, s.slider("pelvis_height").lo
    s.set_param("pelvis_height", max(0.8 * h, lo + 0.1 * (h - lo)))
    V = s.skinned_vertices()
    top = np.argmax(s.vertices[:, 1] * (np.abs(s.vertices[:, 2] - s.joint_positions()[s.skeleton.index("pelvis"), 2]) < 0.3))
    assert V[top, 1] < s.vertices[top, 1] - 0.1
    pb = s.make_clip("trot", 1.5, "straight", 1.0, in_place=True)
    assert pb.wxyz.shape == (pb.num_frames, s.skeleton.num_joints, 4) and pb.clip.loop
    assert s.clip_is_current()
    glb = tmp_path / "husky.glb"
    glb.write_bytes(s.rigged_glb())
    report = gltf_validator(glb)
    assert report["issues"]["numErrors"] == 0, report["issues"]["messages"]
    import pygltflib

    g = pygltflib.GLTF2.load(str(glb))
    assert len(g.skins) == 1 and len(g.animations) == 1 and len(g.skins[0].joints) == s.skeleton.num_joints
    s.reset()
    assert not s.clip_is_current()


def test_bad_inputs_raise(husky_session):
    s = husky_session
    with pytest.raises(ValueError, match="name: expected one of"):
        s.set_param("tail_wag", 1.0)
    with pytest.raises(ValueError, match="name: expected one of"):
        s.slider("tail_wag")
    with pytest.raises(ValueError, match="scale: expected a positive"):
        s.set_param("scale", -1.0)
    with pytest.raises(ValueError, match="pelvis_height"):
        s.set_param("pelvis_height", 1e6)
    with pytest.raises(ValueError, match="vertices: expected a non-empty"):
        initial_placement(np.zeros((0, 3)), reference_skeleton())
    with pytest.raises(ValueError, match="no extent along z"):
        initial_placement(np.zeros((4, 3)), reference_skeleton())
    with pytest.raises(ValueError, match="not valid JSON"):
        read_landmarks(b"{nope")
    with pytest.raises(ValueError, match="'landmarks' object"):
        read_landmarks(b'{"joints": {}}')
    with pytest.raises(ValueError, match="finite numbers"):
        read_landmarks(b'{"landmarks": {"pelvis": [1, 2]}}')
    with pytest.raises(ValueError, match="none of"):
        s.error_table({"not_a_joint": np.zeros(3)})
    with pytest.raises(TypeError, match="mesh: expected a quadrig Mesh"):
        ViewerSession(np.zeros((3, 3)), reference_skeleton())
    fresh = ViewerSession(load_mesh(example_path()), reference_skeleton())
    with pytest.raises(ValueError, match="skin weights: none computed yet"):
        fresh.weight_colors("hip_l")
    with pytest.raises(ValueError, match="path"):
        fresh.make_clip("walk", 1.0, "zigzag")


def test_viewer_app_checks_port():
    from quadrig.viewer.app import ViewerApp

    with pytest.raises(ValueError, match="port: expected an integer"):
        ViewerApp(port=-1)


def test_trailing_refresh_runs_now_then_once_more_with_the_last_state():
    from quadrig.viewer._pacing import Trailing as _Trailing

    seen, state = [], {"v": 0}
    t = _Trailing(lambda: seen.append(state["v"]), interval=0.05)
    for v in (1, 2, 3):  # three requests inside one interval
        state["v"] = v
        t()
    assert seen == [1]  # the first at once, the others folded into one trailing call
    _wait(lambda: len(seen) == 2, timeout=5.0, what="the trailing call")
    assert seen == [1, 3]
    t.cancel()


def test_app_reskins_in_place_and_poses_only_weighted_bones():
    # No browser: the app's scene handles are checked on the server.
    from quadrig.viewer.app import ViewerApp

    app = ViewerApp(port=0, auto_fit=False)
    try:
        s = app.session
        s.compute_weights()
        app._show_skinned()
        first = app.skinned
        used = app._bones_used
        assert used.any() and not used.all()  # end joints carry no weight
        s.set_param("pelvis_height", s.params.pelvis_height * 0.9)
        app._push_skeleton()
        wxyz, P = s.bone_poses_wxyz()
        bones_P = np.array([b.position for b in first.bones])
        assert np.allclose(bones_P[used], P[used], atol=1e-6)
        # Unweighted joints keep their bind pose: nothing was sent for them.
        _, P_bind = s.bind_poses_wxyz()
        assert np.allclose(bones_P[~used], P_bind[~used], atol=1e-6)
        # New weights for the lowered skeleton: same scene node, new bind pose, bones at it.
        s.compute_weights()
        app._show_skinned()
        assert app.skinned is first
        _, P_bind = s.bind_poses_wxyz()
        assert np.allclose(first.bone_positions, P_bind, atol=1e-6)
        assert np.allclose([b.position for b in first.bones], P_bind, atol=1e-6)
        assert np.array_equal(first.skin_indices, s.weights.indices)
    finally:
        app.stop()


def test_error_table_refresh_does_not_wait_for_a_busy_lock():
    # The animation stream refreshes the table on viser's event loop while holding the
    # scene lock; "Compute weights" holds the app lock for seconds and then takes the
    # scene lock. The refresh must not wait for the app lock: it asks again later.
    import threading

    from quadrig.viewer.app import ViewerApp

    app = ViewerApp(port=0, auto_fit=False)
    try:
        shown = []
        app._show_table = lambda: shown.append(time.monotonic())
        app._landmarks = {}
        held, release = threading.Event(), threading.Event()

        def hold() -> None:
            with app._lock:
                held.set()
                release.wait(10.0)

        holder = threading.Thread(target=hold, daemon=True)
        holder.start()
        held.wait(10.0)
        app._refresh_table()  # returns at once, without the table
        assert shown == []
        release.set()
        holder.join(10.0)
        _wait(lambda: len(shown) == 1, timeout=5.0, what="the table once the lock is free")
    finally:
        app.stop()


def test_streaming_leaves_the_error_table_alone():
    # An animation frame leaves the skeleton, and so the error table, as it is: the stream
    # counts its poses in the readout but does not recompute the table; a slider update does.
    from quadrig.viewer._pacing import READOUT_INTERVAL
    from quadrig.viewer.app import ViewerApp

    app = ViewerApp(port=0, auto_fit=False)
    try:
        shown, frames = [], []
        app._show_table = lambda: shown.append(time.monotonic())
        app._landmarks = {}
        show_frame = app._show_frame
        app._show_frame = lambda pb, k: (frames.append(k), show_frame(pb, k))
        app._on_generate(None)
        app.play()
        _wait(lambda: len(frames) > 40, what="40 streamed poses")  # more than two readout intervals
        app.pause()
        time.sleep(2 * READOUT_INTERVAL)  # any trailing refresh has run by now
        assert shown == [] and app._rate.current(time.perf_counter()) > 0
        app._after_update(time.perf_counter())  # as after a slider change
        _wait(lambda: len(shown) == 1, timeout=5.0, what="the table after a skeleton change")
    finally:
        app.stop()


def test_pinned_names_go_where_the_joints_are_drawn():
    # With an animation frame shown, a click (or "All joint names") pins the names at
    # the joints as drawn, as the hover label and every later pose place them.
    from types import SimpleNamespace

    from quadrig.viewer.app import ViewerApp

    app = ViewerApp(port=0, auto_fit=False)
    try:
        wxyz, P = app.session.bone_poses_wxyz()
        app._show_pose(P + [0.0, 0.5, 0.0], wxyz)  # a pose off the skeleton, as a clip frame is
        j = app.session.skeleton.index("withers")
        app._on_joint_click(SimpleNamespace(instance_index=j))
        assert app.labels["withers"].visible
        assert np.allclose(app.labels["withers"].position, app.shown_positions[j])
        app.gui_names.value = True
        app._on_all_names(None)
        assert np.allclose([label.position for label in app.labels.values()], app.shown_positions)
    finally:
        app.stop()


def test_patched_page_is_served_only_for_its_viser_version(monkeypatch):
    import urllib.request

    viser = pytest.importorskip("viser")

    from quadrig.viewer import _client

    stock = (Path(viser.__file__).parent / "client" / "build" / "index.html").read_bytes()
    ours = (_client.CLIENT_DIR / "index.html").read_bytes()
    assert ours != stock
    for version, page in ((_client.CLIENT_VISER_VERSION, ours), ("0.0.1", stock)):
        monkeypatch.setattr(viser, "__version__", version)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            start = _client.start_viser_server("127.0.0.1", 0, verbose=False)
        try:
            assert start.patched == (page is ours)
            assert [str(w.message) for w in caught if "stock page" in str(w.message)] == ([] if start.patched else [
                f"quadrig viewer: viser 0.0.1 is installed but the patched page is built for "
                f"{_client.CLIENT_VISER_VERSION}; serving viser's stock page (joint names on click only, no hover)"])
            req = urllib.request.Request(start.url, headers={"Accept-Encoding": "identity"})
            with urllib.request.urlopen(req, timeout=10) as r:
                served = r.read()
            if start.patched:  # our page, on its own port, told viser's websocket port
                assert start.port != start.server.get_port()
                i = served.index(b"<head>") + len(b"<head>")
                j = served.index(b"</script>", i) + len(b"</script>")
                assert f":{start.server.get_port()}`".encode() in served[i:j]  # the script put first
                assert served[:i] + served[j:] == page
            else:
                assert served == page and start.port == start.server.get_port()
        finally:
            start.stop()


def test_hover_inputs_are_checked(viewer_page):
    from quadrig.viewer._client import add_hover_input, parse_hover

    app, _ = viewer_page
    with pytest.raises(ValueError, match=r"hover: expected a joint index in 0\.\.\d+, got 999"):
        app._hover_joint(999)
    with pytest.raises(TypeError, match="server: expected a viser.ViserServer, got object"):
        add_hover_input(object(), lambda event: None)
    with pytest.raises(ValueError, match="hover: expected a JSON object, got 'x'"):
        parse_hover("x")
    with pytest.raises(ValueError, match="hover: expected {name: str, instance_index: int or null, hovered: bool}"):
        parse_hover('{"name": "/skeleton/joints", "instance_index": 1.5, "hovered": true}')
    assert parse_hover('{"name": "/a", "instance_index": null, "hovered": false}').hovered is False


def test_missing_viser_names_the_extra(monkeypatch):
    import sys

    from quadrig.viewer._deps import require_viser

    monkeypatch.setitem(sys.modules, "viser", None)  # makes `import viser` raise ImportError
    with pytest.raises(ImportError, match=r"pip install \"quadrig\[viewer\]\""):
        require_viser()


def test_cli_view_rejects_a_missing_mesh(tmp_path, capsys):
    from quadrig.cli import main

    assert main(["view", str(tmp_path / "nope.glb"), "--port", "0"]) == 2
    assert "does not exist" in capsys.readouterr().err


# -- the page in headless Chromium -------------------------------------------------------------

_BONE = np.array([20, 50, 210])


def _bone_mask(rgb: np.ndarray) -> np.ndarray:
    """Pixels of the bone lines: strongly blue (lines are unlit, drawn in _BONE_COLOR)."""
    c = rgb.astype(np.int32)
    return (c[..., 2] > 150) & (c[..., 2] - c[..., 0] > 100) & (c[..., 2] - c[..., 1] > 70)


def _mesh_mask(rgb: np.ndarray) -> np.ndarray:
    """Pixels of the see-through mesh: warm brown over the white background."""
    c = rgb.astype(np.int32)
    return (c[..., 0] - c[..., 2] > 35) & (c[..., 0] > 110) & (c[..., 1] > c[..., 2])


@pytest.fixture(scope="module")
def viewer_page(tmp_path_factory):
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        _missing("the playwright package (pip install \"quadrig[viewer]\")")
    from browser import chromium_path, open_page

    if chromium_path() is None:
        _missing("Chromium (/usr/bin/chromium) for the browser tests")
    from quadrig.viewer.app import ViewerApp

    app = ViewerApp(port=0)
    downloads = tmp_path_factory.mktemp("downloads")
    try:
        with open_page(app.url, width=960, height=640, downloads=downloads) as page:
            yield app, page
    finally:
        app.stop()


def _wait(cond, timeout=15.0, what="condition"):
    deadline = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.05)


def test_page_shows_mesh_and_skeleton_and_h_slider_moves_them(viewer_page):
    app, page = viewer_page
    page.page.get_by_role("tab", name="Fit").click()
    s = app.session
    rgb0 = page.canvas_rgb()
    bone0, mesh0 = _bone_mask(rgb0), _mesh_mask(rgb0)
    # Both are on screen: hundreds of pixels each, in the middle of the canvas.
    assert bone0.sum() > 300, f"only {bone0.sum()} bone pixels"
    assert mesh0.sum() > 5000, f"only {mesh0.sum()} mesh pixels"

    # Hiding the mesh from the server removes exactly the mesh pixels.
    app.mesh.visible = False
    page.page.wait_for_timeout(1500)
    assert _mesh_mask(page.canvas_rgb()).sum() < 0.05 * mesh0.sum()
    app.mesh.visible = True
    page.page.wait_for_timeout(1500)

    # Move h from the page: focus its slider and press End (its maximum).
    h_before = s.params.pelvis_height
    pelvis = s.skeleton.index("pelvis")
    P_before = s.joint_positions().copy()
    thumb = page.slider_thumb("pelvis height")
    thumb.focus()
    thumb.press("End")
    _wait(lambda: s.params.pelvis_height != h_before, what="the server's pelvis_height to change")
    hi = app.sliders["pelvis_height"].max
    _wait(lambda: abs(s.params.pelvis_height - hi) < 1e-6, what="pelvis_height to reach the slider maximum")
    P_after = s.joint_positions()
    assert P_after[pelvis, 1] - P_before[pelvis, 1] == pytest.approx(hi - h_before, rel=1e-6)
    paw = s.skeleton.index("hind_paw_l")
    assert np.allclose(P_after[paw], P_before[paw])
    assert float(thumb.get_attribute("aria-valuenow")) == pytest.approx(hi, rel=1e-4)

    # The page redraws the raised skeleton: the bone pixels move, and upwards.
    page.page.wait_for_timeout(1500)
    bone1 = _bone_mask(page.canvas_rgb())
    assert (bone0 ^ bone1).sum() > 200
    rows = np.arange(bone0.shape[0])[:, None]
    top0 = (rows * bone0).sum() / bone0.sum()
    top1 = (rows * bone1).sum() / bone1.sum()
    assert top1 < top0 - 5, f"bone pixels' mean row {top0:.1f} → {top1:.1f}, expected them to rise"

    # Reset from the page puts the skeleton back exactly.
    page.page.get_by_role("button", name="Reset parameters").click()
    _wait(lambda: s.params == s.base, what="reset")
    assert np.array_equal(s.joint_positions(), P_before)


def _camera(app):
    return next(iter(app.server.get_clients().values())).camera


def _label_region(xy, box) -> tuple[slice, slice]:
    """Canvas rows and columns right of the joint at page point ``xy`` where its label goes
    (anchored bottom-left at the joint), leaving out the joint's sphere and hover outline."""
    x, y = int(xy[0] - box["x"]), int(xy[1] - box["y"])
    return slice(max(y - 40, 0), y + 3), slice(x + 20, x + 140)


def _changed(rgb0: np.ndarray, rgb1: np.ndarray) -> np.ndarray:
    """Pixels that differ clearly between two screenshots of the canvas."""
    return np.abs(rgb0.astype(np.int32) - rgb1.astype(np.int32)).max(axis=-1) > 40


def _joints_to_hover(app, page, k: int = 2) -> list[int]:
    """``k`` joints on the canvas left of the control panel, the farthest on screen from any other joint."""
    box = page.canvas_box()
    uv = page.canvas_xy(app.shown_positions, _camera(app))
    d = np.linalg.norm(uv[:, None] - uv[None], axis=-1)
    d[np.diag_indices(len(uv))] = np.inf
    inside = (uv[:, 0] > box["x"] + 40) & (uv[:, 0] < box["x"] + 0.45 * box["width"]) & \
             (uv[:, 1] > box["y"] + 60) & (uv[:, 1] < box["y"] + box["height"] - 60)
    picked = [int(j) for j in np.argsort(-np.where(inside, d.min(axis=1), -np.inf))[:k]]
    assert all(inside[j] and d[j].min() > 25 for j in picked), "too few joints stand alone on screen"
    return picked


def test_hovering_a_joint_labels_it_in_the_page_and_leaving_clears_it(viewer_page):
    app, page = viewer_page
    assert app.patched_client  # the page built from client/viser-1.1.1.patch
    pg = page.page
    names = app.session.skeleton.names
    box = page.canvas_box()
    rest = (box["x"] + 20, box["y"] + box["height"] - 20)  # the floor, away from the skeleton
    pg.mouse.move(*rest)
    _wait(lambda: app.hovered_joint is None, what="no hovered joint")
    pg.wait_for_timeout(1000)
    rgb0 = page.canvas_rgb()
    a, b = _joints_to_hover(app, page)
    uv = page.canvas_xy(app.shown_positions, _camera(app))
    for j in (a, b):  # each joint in turn, straight from one to the other the second time
        pg.mouse.move(*uv[j], steps=8)
        _wait(lambda j=j: app.hovered_joint == names[j], what=f"the server to receive the hover on {names[j]}")
        assert app.hover_label.visible and app.hover_label.text == names[j]
        assert np.allclose(app.hover_label.position, app.shown_positions[j])
    # The label is drawn beside the hovered joint (a light box with its name); nothing else
    # in the scene changed, so hundreds of pixels there change, and change back on leaving.
    pg.wait_for_timeout(1500)
    near = _label_region(uv[b], box)
    during = _changed(rgb0, page.canvas_rgb())[near].sum()
    assert during > 300, f"only {during} pixels changed where {names[b]}'s label goes"
    # Moving away clears the name on the server and in the page.
    pg.mouse.move(*rest, steps=8)
    _wait(lambda: app.hovered_joint is None, what="the server to receive the leave")
    assert not app.hover_label.visible
    pg.wait_for_timeout(1500)
    after = _changed(rgb0, page.canvas_rgb())[near].sum()
    assert after < 0.05 * during, f"{after} pixels still changed where {names[b]}'s label was ({during} during)"
    assert not _page_errors(page), _page_errors(page)


def test_a_click_on_the_slider_track_sets_the_value_the_slider_shows(viewer_page):
    # The patched page sends a press on the track at once (stock viser: at the next
    # animation frame); the value must be the one the slider itself settles on.
    app, page = viewer_page
    page.page.get_by_role("tab", name="Fit").click()
    s = app.session
    h = app.sliders["pelvis_height"]
    for frac in (0.3, 0.7):
        before = s.params.pelvis_height
        t = page.time_slider_clicks("pelvis height", [frac])
        assert len(t) == 1 and t[0].to_send_ms < t[0].to_raf_ms + 1.0  # sent no later than the next frame
        _wait(lambda b=before: s.params.pelvis_height != b, what="the click's value on the server")
        page.page.wait_for_timeout(300)
        shown = float(page.slider_thumb("pelvis height").get_attribute("aria-valuenow"))
        assert h.value == pytest.approx(shown, abs=1e-6)
        # Where the click landed, to a pixel of the track (mouse events carry whole pixels).
        px = (h.max - h.min) / page.slider_track("pelvis height").bounding_box()["width"]
        assert s.params.pelvis_height == pytest.approx(h.min + frac * (h.max - h.min), abs=px + h.step)
    page.page.get_by_role("button", name="Reset parameters").click()
    _wait(lambda: s.params == s.base, what="reset")


def test_quick_key_presses_and_a_track_drag_all_reach_the_server(viewer_page):
    # The patched slider shows a change only with the server's answer, and steps its keys from
    # the value last sent, so presses quicker than the round trip add up; it also takes over the
    # mouse drag on the track from Mantine.
    app, page = viewer_page
    page.page.get_by_role("tab", name="Fit").click()
    s = app.session
    h = app.sliders["pelvis_height"]
    thumb = page.slider_thumb("pelvis height")
    shown = lambda: float(thumb.get_attribute("aria-valuenow"))  # noqa: E731
    thumb.focus()
    thumb.press("Home")
    _wait(lambda: h.value == pytest.approx(h.min) and shown() == pytest.approx(h.min), what="Home")
    for _ in range(3):
        page.page.keyboard.press("ArrowRight")
    target = h.min + 3 * h.step
    _wait(lambda: h.value == pytest.approx(target) and shown() == pytest.approx(target), what="three steps")
    box = page.slider_track("pelvis height").bounding_box()
    y = box["y"] + 0.5 * box["height"]
    page.page.mouse.move(box["x"] + 0.2 * box["width"], y)
    page.page.mouse.down()
    page.page.mouse.move(box["x"] + 0.5 * box["width"], y, steps=5)
    page.page.mouse.move(box["x"] + 0.8 * box["width"], y, steps=5)
    page.page.mouse.up()
    px = (h.max - h.min) / box["width"]
    end = h.min + 0.8 * (h.max - h.min)
    _wait(lambda: abs(s.params.pelvis_height - end) <= px + h.step, what="the drag's end on the server")
    page.page.wait_for_timeout(300)
    assert shown() == pytest.approx(h.value, abs=1e-6)
    page.page.get_by_role("button", name="Reset parameters").click()
    _wait(lambda: s.params == s.base, what="reset")


def test_removing_a_skinned_mesh_keeps_the_page_alive(viewer_page):
    # viser 1.1.1's stock page throws in the skinned mesh's unmount cleanup and tears
    # its whole React tree down; the patch checks the node reference for null.
    app, page = viewer_page
    V = np.array([[0.0, 0.0, 0.0], [0.3, 0.0, 0.0], [0.0, 0.3, 0.0]], np.float32)
    n = len(page.probe()["batches"])
    probe = app.server.scene.add_mesh_skinned(
        "/probe_skinned", V, np.array([[0, 1, 2]], np.uint32), bone_wxyzs=np.array([[1.0, 0.0, 0.0, 0.0]]),
        bone_positions=np.zeros((1, 3)), skin_weights=np.ones((3, 1), np.float32))
    _wait(lambda: page.batches_since(n, "/probe_skinned"), what="the probe mesh in the page")
    page.page.wait_for_timeout(500)
    probe.remove()
    page.page.wait_for_timeout(1000)
    assert not _page_errors(page), _page_errors(page)
    page.page.get_by_role("tab", name="Fit").click()
    h = app.session.params.pelvis_height
    page.time_slider_steps("pelvis height", 1, key="ArrowLeft")  # the page still takes input
    assert app.session.params.pelvis_height < h
    page.page.get_by_role("button", name="Reset parameters").click()
    _wait(lambda: app.session.params == app.session.base, what="reset")


def test_export_downloads_a_valid_glb_and_params(viewer_page, gltf_validator, tmp_path):
    app, page = viewer_page
    page.page.get_by_role("tab", name="Export").click()
    with page.page.expect_download(timeout=30000) as dl:
        page.page.get_by_role("button", name="Export GLB").click()
    glb = tmp_path / dl.value.suggested_filename
    dl.value.save_as(glb)
    assert glb.suffix == ".glb" and glb.read_bytes()[:4] == b"glTF"
    report = gltf_validator(glb)
    assert report["issues"]["numErrors"] == 0, report["issues"]["messages"]
    import trimesh

    scene = trimesh.load(glb, force="scene")
    names = set(scene.graph.nodes)
    assert set(app.session.skeleton.names) <= names

    with page.page.expect_download(timeout=30000) as dl:
        page.page.get_by_role("button", name="Export params JSON").click()
    pj = tmp_path / dl.value.suggested_filename
    dl.value.save_as(pj)
    assert load_params(pj, reference_skeleton()) == app.session.params
    assert app.skinned is not None  # the export skinned the mesh when it had no weights
    page.page.get_by_role("tab", name="Fit").click()


def _page_errors(page) -> list[str]:
    return [p for p in page.problems if p.startswith(("pageerror", "crash"))]


def _recompute_weights(app, page) -> None:
    """Press "Compute weights" in the Skin tab and wait until the server has shown the new weights."""
    w0 = app.session.weights
    page.page.get_by_role("tab", name="Skin").click()
    page.page.get_by_role("button", name="Compute weights").click()
    try:
        _wait(lambda: app.session.weights is not w0 and not app.gui_skin_progress.visible, timeout=120.0,
              what="the new weights to be shown")
    except AssertionError as e:  # say what the server and the page reported
        raise AssertionError(f"{e}; server errors: {app.errors[-3:]}; page: {_page_errors(page)}") from None
    page.page.wait_for_selector("text=now follows", timeout=15000)


def test_compute_weights_after_export_reskins_and_the_page_keeps_updating(viewer_page):
    # Export skins the mesh when there are no weights yet; "Compute weights" then
    # skins it again. Removing the first skinned mesh used to take the page down
    # (viser's client threw in the mesh's unmount cleanup); the page must keep
    # drawing and taking slider updates.
    app, page = viewer_page
    pg = page.page
    pg.get_by_role("tab", name="Export").click()
    with pg.expect_download(timeout=30000):
        pg.get_by_role("button", name="Export GLB").click()
    first = app.skinned
    assert first is not None
    n = len(page.probe()["batches"])
    _recompute_weights(app, page)
    assert app.skinned is first  # new weights and bind pose, same scene node
    _wait(lambda: page.batches_since(n, "/skinned"), what="the new weights in the page")
    pg.get_by_role("tab", name="Fit").click()
    s = app.session
    h = s.params.pelvis_height
    n = len(page.probe()["batches"])
    timings = page.time_slider_steps("pelvis height", 3, key="ArrowLeft")
    assert len(timings) == 3 and s.params.pelvis_height < h
    # The new skinned mesh's bones reached the page with the skeleton.
    _wait(lambda: page.batches_since(n, "/skinned"), what="bone updates of the new skinned mesh in the page")
    assert page.batches_since(n, "/skeleton/joints")
    assert not _page_errors(page), _page_errors(page)
    page.page.wait_for_timeout(1000)
    assert _bone_mask(page.canvas_rgb()).sum() > 300  # still drawing the skeleton
    pg.get_by_role("button", name="Reset parameters").click()
    _wait(lambda: s.params == s.base, what="reset")


def test_errors_show_in_the_page_and_the_server_keeps_serving(viewer_page, tmp_path):
    app, page = viewer_page
    page.page.get_by_role("tab", name="Fit").click()
    bad = tmp_path / "bad.landmarks.json"
    bad.write_text(json.dumps({"landmarks": {"pelvis": [1, 2]}}))
    with page.page.expect_file_chooser() as fc:
        page.page.get_by_role("button", name="Load landmarks (.json)").click()
    fc.value.set_files(str(bad))
    page.page.wait_for_selector("text=of finite numbers", timeout=15000)
    assert any("of finite numbers" in e for e in app.errors)
    # Still alive: a slider change from the page still reaches the server.
    h = app.session.params.pelvis_height
    t = page.time_slider_steps("pelvis height", 1, key="ArrowLeft")
    assert len(t) == 1 and app.session.params.pelvis_height < h


def test_ground_truth_table_in_the_page(viewer_page, models_dir):
    app, page = viewer_page
    page.page.get_by_role("tab", name="Fit").click()
    with page.page.expect_file_chooser() as fc:
        page.page.get_by_role("button", name="Load landmarks (.json)").click()
    fc.value.set_files(str(models_dir / "quaternius-husky" / "Husky.landmarks.json"))
    page.page.wait_for_selector("td:has-text('withers')", timeout=15000)
    text = page.page.locator("table").first.inner_text()
    expect = app.session.error_table(read_landmarks((models_dir / "quaternius-husky" / "Husky.landmarks.json").read_bytes()))
    assert f"{expect.errors.total_rss:.4f}" in text


def test_skin_and_play_stream_bone_updates_to_the_page(viewer_page):
    app, page = viewer_page
    pg = page.page
    _recompute_weights(app, page)
    assert app.skinned is not None and app.session.weights is not None
    pg.get_by_role("tab", name="Animate").click()
    n = len(page.probe()["batches"])
    pg.get_by_role("button", name="Play").click()
    pg.wait_for_timeout(2000)
    hits = page.batches_since(n, "/skinned")
    assert len(hits) > 20, f"only {len(hits)} bone updates reached the page in 2 s"
    # Skin again while it plays: the stream moves on to the new mesh's bones.
    n_err = len(app.errors)
    _recompute_weights(app, page)
    n = len(page.probe()["batches"])
    pg.wait_for_timeout(1500)
    hits = page.batches_since(n, "/skinned")
    pg.get_by_role("tab", name="Animate").click()
    pg.get_by_role("button", name="Pause").click()
    assert app.errors[n_err:] == []
    assert len(hits) > 15, f"only {len(hits)} bone updates reached the page in 1.5 s after re-skinning"
    assert not _page_errors(page), _page_errors(page)
    pg.get_by_role("tab", name="Fit").click()


def test_landmark_handle_drag_runs_the_landmark_fit(viewer_page):
    # The drag events are built here (a real pointer drag needs the handle's screen
    # position); the handler is the one the page's drags call.
    from types import SimpleNamespace

    app, page = viewer_page
    app.gui_landmark_mode.value = True
    app._on_landmark_mode(None)
    assert set(app.handles) == set(app.session.landmark_targets())
    p0 = np.array(app.handles["withers"].position)
    up = np.array([0.0, 0.15, 0.0])
    grab = p0 + [0.01, 0.0, 0.0]
    for phase, end in (("start", grab), ("update", grab + up / 2), ("end", grab + up)):
        app._on_handle_drag("withers", SimpleNamespace(phase=phase, end_position=tuple(end)))
    assert np.allclose(app.handles["withers"].position, p0 + up)
    w = app.session.skeleton.index("withers")
    assert app.session.joint_positions()[w, 1] > p0[1] + 0.05
    # A paw: its mirror handle follows, so the symmetric fit can meet both.
    paw, twin = "front_paw_l", "front_paw_r"
    far = {}
    for mirror in (False, True):
        app._on_auto_fit(None)
        app.gui_mirror.value = mirror
        p0 = np.array(app.handles[paw].position)
        q0 = np.array(app.handles[twin].position)
        fwd = app.session.to_mesh_frame(np.array([[0.0, 0.0, 0.3]]))[0] - app.session.to_mesh_frame(np.zeros((1, 3)))[0]
        for phase, end in (("start", p0), ("end", p0 + fwd)):
            app._on_handle_drag(paw, SimpleNamespace(phase=phase, end_position=tuple(end)))
        if mirror:
            np.testing.assert_allclose(app.handles[twin].position, app.session.mirror_point(p0 + fwd), atol=1e-9)
        else:
            assert np.array_equal(app.handles[twin].position, q0)
        far[mirror] = np.linalg.norm(app.session.joint_positions()[app.session.skeleton.index(paw)] - (p0 + fwd))
    assert far[True] < 0.25 * far[False], far  # alone, the paw meets its handle only part of the way
    app.gui_landmark_mode.value = False
    app._on_landmark_mode(None)
    app._on_auto_fit(None)


def test_scale_typed_in_the_page_rescales_lengths_and_slider_ranges(viewer_page):
    app, page = viewer_page
    page.page.get_by_role("tab", name="Fit").click()
    s = app.session
    s0, h0, lo0 = s.params.scale, s.params.pelvis_height, app.sliders["pelvis_height"].min
    n_err = len(app.errors)
    box = page.slider_input("scale")
    box.fill(f"{s0 * 1.25:.6f}")
    box.press("Enter")
    _wait(lambda: s.params.scale != s0, what="the scale to change")
    k = s.params.scale / s0
    assert k == pytest.approx(1.25, rel=1e-4)
    assert s.params.pelvis_height == pytest.approx(h0 * k)
    _wait(lambda: app.sliders["pelvis_height"].min == pytest.approx(lo0 * k), what="the h slider range to follow")
    assert len(app.errors) == n_err
    page.page.get_by_role("button", name="Reset parameters").click()
    _wait(lambda: s.params == s.base, what="reset")


def test_controls_exist_for_every_parameter(viewer_page):
    app, page = viewer_page
    page.page.get_by_role("tab", name="Fit").click()
    from quadrig import PARAM_NAMES

    for name in PARAM_NAMES:
        label = app.session.slider(name).label
        assert page.page.locator("label", has_text=label).count() >= 1, label
    assert isinstance(app.session.params, ControlParams)
