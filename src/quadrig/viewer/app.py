"""`ViewerApp`: the browser viewer on viser, a thin layer over `ViewerSession`.

Open it with ``quadrig view [MESH]``. The page shows the mesh (see-through), the
skeleton (bones as lines, joints as spheres; hover a joint for its name, click to pin
it) and a floor grid, with tabs to fit, skin, animate and export. Every callback goes
through `_guard`, so an error becomes a message in the page and the server keeps
running. The page is quadrig's patched build of viser's client (`._client`), which
reports hovers; with another viser version it is viser's stock page, and names show
on click only.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import contextlib
import functools
import logging
import math
import threading
import time
from collections import deque
from pathlib import Path

import numpy as np

from ..anim.gait import GAITS
from ..examples import example_path
from ..io.mesh import load_mesh
from ..skeleton import PARAM_NAMES, SEMANTIC_JOINTS, mirror_name, reference_skeleton
from ._deps import require_viser
from .session import ViewerSession, read_landmarks

__all__ = ["ViewerApp", "serve"]

log = logging.getLogger(__name__)

_MESH_COLOR = (190, 120, 60)
_BONE_COLOR = (20, 50, 210)
_JOINT_COLOR = (255, 170, 0)
_SEMANTIC_COLOR = (230, 40, 60)
_HANDLE_COLOR = (40, 200, 90)
_SEE_THROUGH_OPACITY = 0.4
#: Animation streaming rate (updates per second sent to the page), also the rate clips are
#: baked at, so every update is a new pose. A little above a 60 Hz display's rate: on a
#: busy machine the event loop sometimes stalls for tens of milliseconds, and the poses it
#: then sends back to back to catch up are merged by viser's send buffer (newest wins), so
#: a page fed at exactly 60/s receives 59.x.
STREAM_HZ = 64.0
#: Shortest interval between two refreshes of the readout and the error table (seconds):
#: each refresh is a GUI message the page re-renders as markdown, which at 60 Hz would
#: compete with drawing the scene.
READOUT_INTERVAL = 0.25
#: Shortest pause between two streamed poses (seconds), even when behind schedule.
_MIN_STREAM_SLEEP = 0.002


def _sphere(subdivisions: int = 1):
    import trimesh

    s = trimesh.creation.icosphere(subdivisions=subdivisions, radius=1.0)
    return np.asarray(s.vertices, dtype=np.float32), np.asarray(s.faces, dtype=np.uint32)


class _Rate:
    """Updates per second over the last ``window`` seconds (server side)."""

    def __init__(self, window: float = 2.0) -> None:
        self.window = window
        self.times: deque[float] = deque()

    def tick(self, now: float) -> float:
        """Count an update at ``now`` (seconds, perf_counter); returns `current`."""
        self.times.append(now)
        return self.current(now)

    def current(self, now: float) -> float:
        """Updates per second over the window ending at ``now``; 0 when fewer than two."""
        while self.times and now - self.times[0] > self.window:
            self.times.popleft()
        if len(self.times) < 2:
            return 0.0
        return (len(self.times) - 1) / max(self.times[-1] - self.times[0], 1e-9)


class _Trailing:
    """Call ``fn`` at most once per ``interval`` seconds, always ending with a call.

    A request inside the interval schedules one call at its end (a timer thread),
    so the last state is always shown. ``fn`` reads the state when it runs.
    """

    def __init__(self, fn, interval: float) -> None:
        self.fn = fn
        self.interval = interval
        self._lock = threading.Lock()
        self._last = -math.inf
        self._timer: threading.Timer | None = None

    def __call__(self) -> None:
        with self._lock:
            if self._timer is not None:  # a trailing call is already due
                return
            wait = self._last + self.interval - time.monotonic()
            if wait > 0:
                self._timer = threading.Timer(wait, self._fire)
                self._timer.daemon = True
                self._timer.start()
                return
            self._last = time.monotonic()
        self.fn()

    def _fire(self) -> None:
        with self._lock:
            self._timer = None
            self._last = time.monotonic()
        self.fn()

    def cancel(self) -> None:
        with self._lock:
            if self._timer is not None:
                self._timer.cancel()
                self._timer = None


class ViewerApp:
    """A running viewer: a viser server showing one mesh and its skeleton.

    Parameters
    ----------
    mesh_path : str or Path or None; None opens the bundled husky example.
    host : str, interface to listen on (127.0.0.1 by default: this machine only).
    port : int, HTTP and websocket port; 0 picks a free one (see `port`).
    verbose : bool, viser's connection messages (its start banner prints regardless).
    auto_fit : bool, fit the skeleton automatically at start (`quadrig.fit.fit_auto`);
        when False, or when the fit fails, the skeleton is only sized to the mesh.
    patched_client : bool, serve quadrig's patched page when the installed viser is the
        version it was built for (`quadrig.viewer._client`); False serves viser's stock page.

    Attributes
    ----------
    patched_client : bool, whether the page is the patched build (joint names on hover).
    hovered_joint : str or None, the joint the page's pointer is over (patched page only).
    shown_positions : (J, 3) array, the joint positions the page was last sent (mesh frame,
        mesh units): the skeleton's, or the current animation frame's.
    """

    def __init__(self, mesh_path=None, host: str = "127.0.0.1", port: int = 8080, verbose: bool = False,
                 auto_fit: bool = True, patched_client: bool = True) -> None:
        require_viser()
        from ._client import on_scene_node_hover, start_viser_server

        if not isinstance(port, int) or isinstance(port, bool) or not 0 <= port <= 65535:
            raise ValueError(f"port: expected an integer in 0..65535, got {port!r}")
        path = Path(mesh_path) if mesh_path is not None else example_path()
        mesh = load_mesh(path)
        self.mesh_path = path
        self.session = ViewerSession(mesh, reference_skeleton())
        self.errors: list[str] = []
        startup_error = None
        if auto_fit:
            try:
                self.session.auto_fit()
            except ValueError as e:  # no recognisable legs: keep the bounding-box placement
                startup_error = f"automatic fit: {e}; the skeleton is only sized to the mesh"
        self._lock = threading.RLock()
        # Held while the skinned mesh gets new weights and while poses are written to it,
        # so a streamed pose never lands between the two halves of a re-skin. Taken after `_lock`.
        self._scene_lock = threading.RLock()
        self._rate = _Rate()
        self._readout = _Trailing(self._show_readout, READOUT_INTERVAL)
        self._table = _Trailing(self._refresh_table, READOUT_INTERVAL)
        self.last_latency_ms = float("nan")
        self._playing = False
        self._play_t = 0.0
        self._stream_task: concurrent.futures.Future | None = None
        self._stop = threading.Event()
        start = start_viser_server(host, port, verbose, patched=patched_client)
        self.server = start.server
        self.patched_client = start.patched
        self.server.gui.configure_theme(control_width="large", dark_mode=False, show_logo=False)
        self._build_scene()
        self._build_gui()
        self._push_skeleton()
        if self.patched_client:
            on_scene_node_hover(self.server, self._on_hover_message)
        if startup_error:
            self._report_error(startup_error)

    @property
    def port(self) -> int:
        return self.server.get_port()

    @property
    def url(self) -> str:
        return f"http://{self.server.get_host()}:{self.port}/"

    def stop(self) -> None:
        self._stop.set()
        self._playing = False
        if self._stream_task is not None:
            with contextlib.suppress(Exception):  # it ends within a frame; its errors were reported
                self._stream_task.result(timeout=2.0)
        self._readout.cancel()
        self._table.cancel()
        self.server.stop()

    # -- errors -----------------------------------------------------------------------------
    def _guard(self, fn):
        """Wrap a GUI callback: any exception becomes a message in the page."""

        name = getattr(fn, "__name__", None) or getattr(getattr(fn, "func", None), "__name__", "callback")
        what = name.strip("_").removeprefix("on_").replace("_", " ")

        def wrapper(*args, **kwargs):
            try:
                return fn(*args, **kwargs)
            except Exception as e:  # the GUI boundary: report it and keep serving
                self._report_error(f"{what}: {e}")
                log.exception("viewer callback %s failed", name)
                return None

        return wrapper

    def _guard_async(self, fn):
        """`_guard` for quick callbacks, run on viser's event loop instead of its thread pool.

        Skipping the thread hop takes milliseconds off a slider update. The
        callback must be short; it gives up (with a message) rather than wait
        for a long computation holding the lock, so the event loop never stalls.
        """
        guarded = self._guard(fn)

        async def wrapper(event):
            if event.client is None:  # our own assignment (`_sync_sliders`): nothing to do
                return None
            if not self._lock.acquire(timeout=0.05):
                self._report_error("busy: another computation is running; try again when it is done")
                return None
            try:
                return guarded(event)
            finally:
                self._lock.release()

        return wrapper

    def _report_error(self, text: str) -> None:
        self.errors.append(text)
        self.gui_error.content = f"**Error:** {text}"
        self.gui_error.visible = True
        for client in self.server.get_clients().values():
            client.add_notification("quadrig viewer error", text, color="red", auto_close_seconds=8.0)

    def _clear_error(self) -> None:
        if self.gui_error.visible:
            self.gui_error.visible = False

    # -- scene ------------------------------------------------------------------------------
    def _build_scene(self) -> None:
        s = self.session
        scene = self.server.scene
        lo, hi = s.vertices.min(axis=0), s.vertices.max(axis=0)
        size = float(np.max(hi - lo))
        scene.set_up_direction("+y")
        # No shadows and no environment map: each costs more than the rest of the
        # frame, and software renderers (headless CI) fall far below 60 Hz with them.
        scene.configure_default_lights(enabled=True, cast_shadow=False)
        scene.configure_environment_map(None)
        cell = 10.0 ** math.floor(math.log10(size / 4.0))
        self.grid = scene.add_grid(
            "/floor", width=3.0 * size, height=3.0 * size, plane="xz", cell_size=cell, section_size=10 * cell,
            position=(float(0.5 * (lo[0] + hi[0])), float(lo[1]), float(0.5 * (lo[2] + hi[2]))),
        )
        self.mesh = scene.add_mesh_simple(
            "/mesh", s.vertices.astype(np.float32), s.faces.astype(np.uint32), color=_MESH_COLOR,
            opacity=_SEE_THROUGH_OPACITY, side="double", cast_shadow=False, receive_shadow=False,
        )
        self.skinned = None
        self._bones_sent: tuple[np.ndarray, np.ndarray] | None = None  # (wxyz, positions) the bones hold
        self._bones_used: np.ndarray | None = None  # (J,) bool, joints some vertex is weighted to
        self.heat = None
        names = s.skeleton.names
        semantic = np.array([n in SEMANTIC_JOINTS for n in names])
        colors = np.where(semantic[:, None], _SEMANTIC_COLOR, _JOINT_COLOR).astype(np.uint8)
        self._radius = radius = 0.016 * size
        sv, sf = _sphere()
        P = s.joint_positions().astype(np.float32)
        self.joints = scene.add_batched_meshes_simple(
            "/skeleton/joints", sv, sf, batched_wxyzs=np.tile([1.0, 0.0, 0.0, 0.0], (len(names), 1)),
            batched_positions=P, batched_scales=np.where(semantic, radius, 0.7 * radius).astype(np.float32),
            batched_colors=colors, cast_shadow=False, receive_shadow=False,
        )
        self.bones = scene.add_line_segments(
            "/skeleton/bones", s.bone_segments(), colors=_BONE_COLOR, thickness=5.0, thickness_units="screen",
        )
        self.labels = {
            n: scene.add_label(f"/skeleton/labels/{n}", n, position=tuple(P[j]), visible=False,
                               font_screen_scale=0.8, anchor="bottom-left")
            for j, n in enumerate(names)
        }
        self.joints.on_click(self._guard(self._on_joint_click))
        # One label for the hovered joint, apart from the pinned ones (click, "All joint names").
        self._hover_index: int | None = None
        self.shown_positions = P
        self.hover_label = scene.add_label("/skeleton/hover", names[0], position=tuple(P[0]), visible=False,
                                           font_screen_scale=1.0, anchor="bottom-left")
        self.handles: dict = {}
        self._targets: dict = {}
        self._drag: dict = {}
        # Start the camera three-quarter front-left of the animal, looking at its middle.
        centre = 0.5 * (lo + hi)
        self._camera = (tuple(centre + np.array([0.75, 0.35, 0.65]) * size), tuple(centre))

        @self.server.on_client_connect
        def _(client) -> None:
            client.camera.position, client.camera.look_at = self._camera

    def _on_joint_click(self, event) -> None:
        j = event.instance_index
        if j is None:
            return
        name = self.session.skeleton.names[j]
        label = self.labels[name]
        label.position = tuple(self.shown_positions[j])  # where the joint is drawn (maybe an animation frame)
        label.visible = not label.visible
        self.gui_joint.content = f"Joint **{name}**" + (" (semantic)" if name in SEMANTIC_JOINTS else "")
        if name in self.gui_bone.options:
            self.gui_bone.value = name

    async def _on_hover_message(self, client_id, message) -> None:
        """A `SceneNodeHoverMessage` from the page (on viser's event loop)."""
        if message.name == self.joints.name:
            self._guard(self._hover_joint)(message.instance_index if message.hovered else None)

    def _hover_joint(self, j: int | None) -> None:
        """Label joint ``j`` (index into the skeleton's joints) at its position, or clear the label (None)."""
        names = self.session.skeleton.names
        if j is not None and not 0 <= j < len(names):
            raise ValueError(f"hover: expected a joint index in 0..{len(names) - 1}, got {j}")
        self._hover_index = j
        label = self.hover_label
        with self.server.atomic():
            if j is not None:
                label.text = names[j]
                label.position = tuple(self.shown_positions[j])
            label.visible = j is not None
        self.server.flush()

    @property
    def hovered_joint(self) -> str | None:
        """The joint the page's pointer is over (patched page only), or None."""
        j = self._hover_index
        return None if j is None else self.session.skeleton.names[j]

    def _show_pose(self, P: np.ndarray, wxyz: np.ndarray | None = None) -> None:
        """Send joint positions P (J, 3) (and bone orientations, for the skinned mesh) in one batch."""
        with self._scene_lock, self.server.atomic():
            self.shown_positions = P
            self.joints.batched_positions = P.astype(np.float32)
            self.bones.points = self.session.segments(P)
            if self.skinned is not None and wxyz is not None:
                self._pose_bones(wxyz, P)
            for j, label in enumerate(self.labels.values()):
                if label.visible:
                    label.position = tuple(P[j])
            if self._hover_index is not None:
                self.hover_label.position = tuple(P[self._hover_index])
        self.server.flush()

    def _pose_bones(self, wxyz: np.ndarray, P: np.ndarray) -> None:
        """Give the skinned mesh's bones the world poses wxyz (J, 4) and P (J, 3), mesh frame.

        viser sends one message per bone orientation and per bone position, and
        each assignment costs tens of microseconds. Only the values that changed
        since the last ones given are assigned (a slider usually moves part of
        the skeleton), and only for joints that some vertex is weighted to (the
        end joints and, on some meshes, more move no vertex: 11 of 38 on the koala).
        """
        last_q, last_p = self._bones_sent
        used = self._bones_used
        bones = self.skinned.bones
        for j in np.flatnonzero(used & np.any(wxyz != last_q, axis=1)):
            bones[j].wxyz = last_q[j] = wxyz[j]
        for j in np.flatnonzero(used & np.any(P != last_p, axis=1)):
            bones[j].position = last_p[j] = P[j]

    def _push_skeleton(self) -> None:
        """Send the current skeleton to the page in one atomic batch, then flush."""
        wxyz, P = self.session.bone_poses_wxyz()
        self._show_pose(P, wxyz)

    # -- GUI --------------------------------------------------------------------------------
    def _build_gui(self) -> None:
        gui = self.server.gui
        gui.add_markdown(f"**quadrig** · {self.mesh_path.name} · {len(self.session.vertices)} vertices")
        self.gui_readout = gui.add_markdown("update latency: – · updates/s: –")
        self.gui_error = gui.add_markdown("", visible=False)
        self.gui_joint = gui.add_markdown("Hover a joint to see its name; click it to pin the name."
                                          if self.patched_client else "Click a joint to see its name.")
        self.gui_see_through = gui.add_checkbox("See-through mesh", initial_value=True)
        self.gui_see_through.on_update(self._guard(self._on_see_through))
        self.gui_names = gui.add_checkbox("All joint names", initial_value=False)
        self.gui_names.on_update(self._guard(self._on_all_names))
        tabs = gui.add_tab_group()
        with tabs.add_tab("Fit"):
            self._build_fit_tab()
        with tabs.add_tab("Skin"):
            self._build_skin_tab()
        with tabs.add_tab("Animate"):
            self._build_animate_tab()
        with tabs.add_tab("Export"):
            self._build_export_tab()

    def _on_see_through(self, event) -> None:
        opacity = _SEE_THROUGH_OPACITY if self.gui_see_through.value else None
        for h in (self.mesh, self.skinned):  # the heat map (a GLB node) is always opaque
            if h is not None:
                h.opacity = opacity

    def _on_all_names(self, event) -> None:
        P = self.shown_positions
        with self.server.atomic():
            for j, label in enumerate(self.labels.values()):
                label.position = tuple(P[j])
                label.visible = self.gui_names.value

    def _after_update(self, t0: float, skeleton_changed: bool = True) -> None:
        """Count an update begun at ``t0`` (perf_counter) in the readout; refresh the error
        table too when the skeleton changed (an animation frame leaves it as it is)."""
        now = time.perf_counter()
        self.last_latency_ms = (now - t0) * 1e3
        self._rate.tick(now)
        self._clear_error()
        self._readout()
        if skeleton_changed and self._landmarks is not None:
            self._table()

    def _show_readout(self) -> None:
        rate = self._rate.current(time.perf_counter())
        self.gui_readout.content = f"update latency: {self.last_latency_ms:.2f} ms · updates/s: {rate:.0f}"

    def _refresh_table(self) -> None:
        """Show the error table, or ask again in `READOUT_INTERVAL` while `_lock` is busy.

        It never waits for `_lock` (held for seconds by "Compute weights"): a caller
        on viser's event loop would stall the page, and one holding `_scene_lock`
        (which the re-skin takes next) would deadlock with it. The animation stream
        does not ask for it at all (its frames leave the skeleton as it is).
        """
        if not self._lock.acquire(blocking=False):
            self._table()  # the trailing call, once the interval has passed
            return
        try:
            if self._landmarks is not None:
                self._show_table()
        finally:
            self._lock.release()

    # Fit tab.
    def _build_fit_tab(self) -> None:
        gui = self.server.gui
        self.gui_autofit = gui.add_button("Auto-fit", hint="fit the skeleton to the mesh from its shape alone")
        self.gui_autofit.on_click(self._guard(self._on_auto_fit))
        self.gui_landmark_mode = gui.add_checkbox(
            "Landmark mode", initial_value=False,
            hint="drag the green handles (semantic joint targets); the landmark fit runs while you drag")
        self.gui_landmark_mode.on_update(self._guard(self._on_landmark_mode))
        self.gui_mirror = gui.add_checkbox(
            "Mirror drags", initial_value=True,
            hint="a left or right handle moves its mirror handle too: the parameters are left-right "
                 "symmetric, so a paw dragged alone would meet its handle only halfway")
        self.sliders = {}
        with gui.add_folder("Control parameters"):
            for name in PARAM_NAMES:
                spec = self.session.slider(name)
                unit = {"°": "degrees", "u": "mesh units", "ratio": "a ratio (no unit)"}.get(spec.unit,
                                                                                    "times the reference size")
                # The range's ends labelled to 3 significant digits (viser prints them in full).
                ends = tuple((v, f"{v:.3g}") for v in (spec.lo, spec.hi))
                h = gui.add_slider(spec.label, min=spec.lo, max=spec.hi, step=spec.step, initial_value=spec.value,
                                   marks=ends, hint=f"{name}, in {unit}")
                h.on_update(self._guard_async(functools.partial(self._on_slider, name)))
                self.sliders[name] = h
            self.gui_reset = gui.add_button("Reset parameters")
            self.gui_reset.on_click(self._guard(self._on_reset))
        with gui.add_folder("Ground truth"):
            self.gui_gt = gui.add_upload_button("Load landmarks (.json)", mime_type="application/json",
                                                hint="a *.landmarks.json file: {landmarks: {name: [x, y, z]}}, file frame")
            self.gui_gt.on_upload(self._guard(self._on_ground_truth))
            self.gui_table = gui.add_markdown("")
        self._landmarks = None

    def _on_slider(self, name: str, event) -> None:
        if event.client is None:  # our own assignment from `_sync_sliders`
            return
        t0 = time.perf_counter()
        value = ViewerSession.from_display(name, self.sliders[name].value)
        with self._lock:
            self.session.set_param(name, value)
            self._push_skeleton()
            if name == "scale":
                self._sync_sliders()
        self._after_update(t0)

    def _sync_sliders(self) -> None:
        """Set every slider's range and value from the session (no callbacks act on it).

        A range is assigned only when it changed (it follows the scale, which a landmark
        drag holds): viser casts every assigned prop before it finds it unchanged, and
        three props on each of 32 sliders took a millisecond of every drag update.
        """
        for name, h in self.sliders.items():
            spec = self.session.slider(name)
            if (h.min, h.max, h.step) != (spec.lo, spec.hi, spec.step):
                h.min, h.max, h.step = spec.lo, spec.hi, spec.step
            h.value = spec.value

    def _on_reset(self, event) -> None:
        t0 = time.perf_counter()
        with self._lock:
            self.session.reset()
            self._push_skeleton()
            self._sync_sliders()
        self._after_update(t0)

    def _on_auto_fit(self, event) -> None:
        t0 = time.perf_counter()
        with self._lock:
            fit = self.session.auto_fit()
            self._push_skeleton()
            self._sync_sliders()
            self._move_handles()
        self._after_update(t0)
        self.gui_joint.content = f"Auto-fit in {fit.seconds * 1e3:.0f} ms · Σe to its targets {fit.total_sum:.4f}"

    def _on_landmark_mode(self, event) -> None:
        with self._lock:
            on = self.gui_landmark_mode.value
            if on and not self.handles:
                self._targets = self.session.landmark_targets()
                for name, p in self._targets.items():
                    h = self.server.scene.add_icosphere(
                        f"/landmarks/{name}", radius=1.4 * self._radius, color=_HANDLE_COLOR, subdivisions=1,
                        position=tuple(p), cast_shadow=False, receive_shadow=False)
                    h.on_drag(self._guard(functools.partial(self._on_handle_drag, name)))
                    self.handles[name] = h
            for h in self.handles.values():
                h.visible = on

    def _move_handles(self) -> None:
        """Put the landmark handles back on the skeleton's semantic joints."""
        if not self.handles:
            return
        self._targets = self.session.landmark_targets()
        for name, h in self.handles.items():
            h.position = tuple(self._targets[name])

    def _on_handle_drag(self, name: str, event) -> None:
        # The drag plane faces the camera through the grab point; the handle keeps its
        # offset from the pointer.
        with self._lock:
            if event.phase == "start" or name not in self._drag:
                self._drag[name] = (np.array(self.handles[name].position), np.array(event.end_position))
            p0, grab = self._drag[name]
            p = p0 + (np.array(event.end_position) - grab)
            if event.phase == "end":
                self._drag.pop(name, None)
            t0 = time.perf_counter()
            moved = {name: p}
            twin = mirror_name(name)  # the other side's joint; a midline joint's is itself
            if twin != name and self.gui_mirror.value and twin in self.handles:
                moved[twin] = self.session.mirror_point(p)
            for n, q in moved.items():
                self.handles[n].position = tuple(q)
                self._targets[n] = q
            fit = self.session.fit_to_landmarks(self._targets)
            self._push_skeleton()
            self._sync_sliders()
        self._after_update(t0)
        self.gui_joint.content = (f"Landmark fit in {fit.seconds * 1e3:.0f} ms · Σe {fit.total_sum:.4f}, "
                                  f"E {fit.total_rss:.4f} (mesh units)")

    def _on_ground_truth(self, event) -> None:
        f = self.gui_gt.value
        self._landmarks = read_landmarks(f.content, label=f"landmarks file {f.name!r}")
        self._show_table()

    def _show_table(self) -> None:
        table = self.session.error_table(self._landmarks)
        self.gui_table.content = table.markdown()

    # Skin tab.
    def _build_skin_tab(self) -> None:
        gui = self.server.gui
        self.gui_skin = gui.add_button("Compute weights", hint="automatic bone-heat weights for the current skeleton")
        self.gui_skin.on_click(self._guard(self._on_compute_weights))
        self.gui_skin_progress = gui.add_progress_bar(0.0, visible=False, animated=True)
        self.gui_skin_status = gui.add_markdown("No weights yet: the mesh is static.")
        bones = [n for n in self.session.skeleton.names if self.session.skeleton.children(self.session.skeleton.index(n))]
        self.gui_bone = gui.add_dropdown("Bone", bones, initial_value="hip_l" if "hip_l" in bones else bones[0])
        self.gui_bone.on_update(self._guard(self._on_heat))
        self.gui_heat = gui.add_checkbox("Heat map of its weights", initial_value=False)
        self.gui_heat.on_update(self._guard(self._on_heat))

    def _on_compute_weights(self, event) -> None:
        bar = self.gui_skin_progress
        bar.visible = True

        def progress(frac: float, text: str) -> None:
            bar.value = 100.0 * frac
            self.gui_skin_status.content = f"Weights: {text}"
            self.server.flush()

        t0 = time.perf_counter()
        with self._lock:
            w = self.session.compute_weights(progress)
            self._show_skinned()
        bar.visible = False
        self._weights_status(w, f"Weights in {time.perf_counter() - t0:.2f} s")

    def _weights_status(self, w, what: str) -> None:
        self.gui_skin_status.content = (f"{what} for {w.num_vertices} vertices ({w.components} component(s), "
                                        f"{w.fallback_vertices} fallback). The mesh now follows the skeleton.")

    def _show_skinned(self) -> None:
        """Show the mesh skinned to the session's weights (bind pose = the current skeleton).

        The first call adds the skinned mesh; later ones (new weights) update it
        in place. Removing a skinned mesh from viser's page (1.1.1) can take the
        whole page down: its unmount cleanup detaches the bones from the scene
        node that React has already reset to null ("Cannot read properties of
        null (reading 'remove')"), the React tree is torn down and the page
        stops responding. Replacing the weights and the bind pose as props
        keeps the node mounted, so that cleanup always finds it.
        """
        s = self.session
        w = s.weights
        wxyz, P = s.bind_poses_wxyz()
        with self._scene_lock:  # the animation stream may be posing the bones
            if self.skinned is None:
                self.skinned = self.server.scene.add_mesh_skinned(
                    "/skinned", s.vertices.astype(np.float32), s.faces.astype(np.uint32), bone_wxyzs=wxyz,
                    bone_positions=P, skin_weights=w.dense().astype(np.float32), color=_MESH_COLOR,
                    opacity=_SEE_THROUGH_OPACITY if self.gui_see_through.value else None, side="double",
                    cast_shadow=False, receive_shadow=False,
                )
            else:
                h = self.skinned
                with self.server.atomic():
                    h.bone_wxyzs, h.bone_positions = wxyz, P
                    h.skin_indices, h.skin_weights = w.indices.astype(np.uint16), w.weights.astype(np.float32)
                    for b, q, p in zip(h.bones, wxyz, P):  # the bones start at the new bind pose
                        b.wxyz, b.position = q, p
                self.server.flush()
            self._bones_sent = (np.array(wxyz, dtype=np.float64), np.array(P, dtype=np.float64))
            self._bones_used = np.zeros(len(wxyz), dtype=bool)
            self._bones_used[w.indices[w.weights > 0]] = True
            self.mesh.visible = False
        self._on_heat(None)

    def _on_heat(self, event) -> None:
        if self.heat is not None:
            self.heat.remove()
            self.heat = None
        if not self.gui_heat.value:
            if self.skinned is not None:
                self.skinned.visible = True
            return
        import trimesh

        s = self.session
        with self._lock:
            colors = s.weight_colors(self.gui_bone.value)
            V = s.skinned_vertices()
        tm = trimesh.Trimesh(V, s.faces, vertex_colors=np.c_[colors, np.full(len(colors), 255, np.uint8)],
                             process=False)
        self.heat = self.server.scene.add_mesh_trimesh("/heat", tm, cast_shadow=False, receive_shadow=False)
        if self.skinned is not None:
            self.skinned.visible = False

    # Animate tab.
    def _build_animate_tab(self) -> None:
        gui = self.server.gui
        self.gui_gait = gui.add_dropdown("Gait", ("auto",) + tuple(GAITS), initial_value="walk")
        self.gui_speed = gui.add_slider("Speed [m/s]", min=0.2, max=8.0, step=0.1, initial_value=1.0,
                                        hint="metres per second for a dog of the reference size, scaled to the mesh")
        self.gui_path = gui.add_text("Path", "straight", hint="straight · straight:DEG · circle:R · waypoints:x,z;x,z")
        self.gui_in_place = gui.add_checkbox("In place", initial_value=True,
                                             hint="a treadmill cycle that loops (straight path only); off: root motion")
        self.gui_duration = gui.add_slider("Duration [s]", min=1.0, max=10.0, step=0.5, initial_value=2.0)
        self.gui_generate = gui.add_button("Generate clip")
        self.gui_generate.on_click(self._guard(self._on_generate))
        buttons = gui.add_button_group("Playback", ("Play", "Pause"))
        buttons.on_click(self._guard(self._on_play_pause))
        self.gui_playback = buttons
        self.gui_time = gui.add_slider("Time [s]", min=0.0, max=2.0, step=1.0 / STREAM_HZ, initial_value=0.0)
        self.gui_time.on_update(self._guard(self._on_scrub))
        self.gui_anim_status = gui.add_markdown("No clip yet.")

    def _on_generate(self, event) -> None:
        with self._lock:
            pb = self.session.make_clip(self.gui_gait.value, self.gui_speed.value, self.gui_path.value.strip(),
                                        self.gui_duration.value, fps=STREAM_HZ, in_place=self.gui_in_place.value)
        self.gui_time.max = pb.clip.duration
        self.gui_time.value = 0.0
        self._play_t = 0.0
        self.gui_anim_status.content = (f"Clip **{pb.clip.name}**: {pb.clip.duration:.2f} s, {pb.num_frames} frames "
                                        f"at {pb.fps:.0f} fps, {len(pb.clip.tracks)} tracks.")
        self._show_frame(pb, 0)

    def _on_play_pause(self, event) -> None:
        if self.gui_playback.value == "Pause":
            self._playing = False
            return
        if not self.session.clip_is_current():  # none yet, or made before the skeleton changed
            self._on_generate(event)
        self.play()

    def play(self) -> None:
        """Start streaming the current clip to the page at `STREAM_HZ`."""
        if self.session.playback is None:
            raise ValueError("animation: no clip yet; press 'Generate clip' first")
        self._playing = True
        if self._stream_task is None or self._stream_task.done():
            self._stream_task = asyncio.run_coroutine_threadsafe(self._stream(), self.server.get_event_loop())

    def pause(self) -> None:
        self._playing = False

    async def _stream(self) -> None:
        """Send one pose per period from viser's event loop until paused.

        On the event loop, each pose is handed to the websocket sender before the
        next one is made (the sleep between them yields to it). From a thread,
        two poses made close together (the thread woke late on a busy machine)
        could both be queued before the sender ran, and viser would then send
        only the newer one.
        """
        loop = asyncio.get_running_loop()
        period = 1.0 / STREAM_HZ
        next_t = loop.time()
        last_gui = -math.inf
        while not self._stop.is_set() and self._playing:
            t0 = time.perf_counter()
            # A re-skin is replacing the mesh's weights: skip this pose rather than block the loop.
            if self._scene_lock.acquire(blocking=False):
                try:
                    pb = self.session.playback  # one clip for the whole step, even if a new one is made meanwhile
                    self._play_t = (self._play_t + period) % max(pb.clip.duration, period)
                    self._show_frame(pb, pb.frame(self._play_t))
                    if t0 - last_gui > READOUT_INTERVAL:  # the scrub slider at 4 Hz, not 60
                        self.gui_time.value = round(self._play_t, 4)
                        last_gui = t0
                    self._after_update(t0, skeleton_changed=False)
                except Exception as e:  # streaming must not die silently
                    self._playing = False
                    self._report_error(f"animation: {e}")
                    log.exception("animation streaming failed")
                    return
                finally:
                    self._scene_lock.release()
            next_t += period
            if loop.time() - next_t > 0.25:  # fell far behind: do not burst to catch up
                next_t = loop.time()
            # At least a short sleep, so the sender runs between two late poses.
            await asyncio.sleep(max(next_t - loop.time(), _MIN_STREAM_SLEEP))

    def _show_frame(self, pb, k: int) -> None:
        """Show frame ``k`` of the playback ``pb``."""
        self._show_pose(pb.positions[k], pb.wxyz[k])

    def _on_scrub(self, event) -> None:
        if event.client is None or self.session.playback is None:
            return
        self._playing = False
        self._play_t = float(self.gui_time.value)
        pb = self.session.playback
        self._show_frame(pb, pb.frame(self._play_t))

    # Export tab.
    def _build_export_tab(self) -> None:
        gui = self.server.gui
        gui.add_markdown("The GLB holds the mesh skinned to the skeleton and the current clip "
                         "(weights and a walk are made first if missing).")
        self.gui_export_glb = gui.add_button("Export GLB")
        self.gui_export_glb.on_click(self._guard(self._on_export_glb))
        self.gui_export_params = gui.add_button("Export params JSON")
        self.gui_export_params.on_click(self._guard(self._on_export_params))

    def _stem(self) -> str:
        return self.mesh_path.stem

    def _on_export_glb(self, event) -> None:
        with self._lock:
            had_weights = self.session.weights is not None
            data = self.session.rigged_glb()
            if not had_weights:
                self._show_skinned()
                self._weights_status(self.session.weights, "Weights made for the export")
        event.client.send_file_download(f"{self._stem()}.rigged.glb", data, save_immediately=True)

    def _on_export_params(self, event) -> None:
        with self._lock:
            text = self.session.params_json()
        event.client.send_file_download(f"{self._stem()}.params.json", text.encode("utf-8"), save_immediately=True)


def serve(mesh_path=None, host: str = "127.0.0.1", port: int = 8080, patched_client: bool = True) -> None:
    """Run the viewer until interrupted (Ctrl-C); arguments as for `ViewerApp`."""
    app = ViewerApp(mesh_path, host=host, port=port, verbose=False, patched_client=patched_client)
    print(f"quadrig viewer: open {app.url}  (Ctrl-C to stop)", flush=True)
    try:
        while True:
            time.sleep(3600)
    finally:
        app.stop()
