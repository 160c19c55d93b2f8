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

import concurrent.futures
import contextlib
import logging
import math
import threading
import time
from pathlib import Path

import numpy as np

from ..examples import example_path
from ..io.mesh import load_mesh
from ..skeleton import SEMANTIC_JOINTS, reference_skeleton
from ._deps import require_viser
from ._pacing import READOUT_INTERVAL, Rate, Trailing
from ._style import BONE_COLOR, JOINT_COLOR, MESH_COLOR, SEE_THROUGH_OPACITY, SEMANTIC_COLOR, sphere
from .animate_tab import AnimateTab
from .fit_tab import FitTab
from .session import ViewerSession
from .skin_tab import SkinTab

__all__ = ["ViewerApp", "serve"]

log = logging.getLogger(__name__)

class ViewerApp(FitTab, SkinTab, AnimateTab):
    """A running viewer: a viser server showing one mesh and its skeleton.

    Parameters
    ----------
    mesh_path : str or Path or None; None opens the bundled husky example.
    host : str, interface to listen on (127.0.0.1 by default: this machine only).
    port : int, the page's port (a busy one moves on to the next); 0 picks a free one (see `port`).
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
        from ._client import add_hover_input, start_viser_server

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
        self._rate = Rate()
        self._readout = Trailing(self._show_readout, READOUT_INTERVAL)
        self._table = Trailing(self._refresh_table, READOUT_INTERVAL)
        self.last_latency_ms = float("nan")
        self._playing = False
        self._play_t = 0.0
        self._stream_task: concurrent.futures.Future | None = None
        self._stop = threading.Event()
        start = start_viser_server(host, port, verbose, patched=patched_client)
        self._start = start
        self.server = start.server
        self.patched_client = start.patched
        self.server.gui.configure_theme(control_width="large", dark_mode=False, show_logo=False)
        self._build_scene()
        self._build_gui()
        self._push_skeleton()
        if self.patched_client:
            self.hover_input = add_hover_input(self.server, self._guard(self._on_hover))
        if startup_error:
            self._report_error(startup_error)

    @property
    def port(self) -> int:
        """The page's port."""
        return self._start.port

    @property
    def url(self) -> str:
        """The page's address, to open in a browser."""
        return self._start.url

    def stop(self) -> None:
        self._stop.set()
        self._playing = False
        if self._stream_task is not None:
            with contextlib.suppress(Exception):  # it ends within a frame; its errors were reported
                self._stream_task.result(timeout=2.0)
        self._readout.cancel()
        self._table.cancel()
        self._start.stop()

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

        It skips the thread hop of a slider update. The callback must be short; it gives up
        (with a message) rather than wait for a computation holding the lock, so the loop never stalls.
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
        # No shadows and no environment map: software renderers (headless CI) cannot draw them at 60 Hz.
        scene.configure_default_lights(enabled=True, cast_shadow=False)
        scene.configure_environment_map(None)
        cell = 10.0 ** math.floor(math.log10(size / 4.0))
        self.grid = scene.add_grid(
            "/floor", width=3.0 * size, height=3.0 * size, plane="xz", cell_size=cell, section_size=10 * cell,
            position=(float(0.5 * (lo[0] + hi[0])), float(lo[1]), float(0.5 * (lo[2] + hi[2]))),
        )
        self.mesh = scene.add_mesh_simple(
            "/mesh", s.vertices.astype(np.float32), s.faces.astype(np.uint32), color=MESH_COLOR,
            opacity=SEE_THROUGH_OPACITY, side="double", cast_shadow=False, receive_shadow=False,
        )
        self.skinned = None
        self._bones_sent: tuple[np.ndarray, np.ndarray] | None = None  # (wxyz, positions) the bones hold
        self._bones_used: np.ndarray | None = None  # (J,) bool, joints some vertex is weighted to
        self.heat = None
        names = s.skeleton.names
        semantic = np.array([n in SEMANTIC_JOINTS for n in names])
        colors = np.where(semantic[:, None], SEMANTIC_COLOR, JOINT_COLOR).astype(np.uint8)
        self._radius = radius = 0.016 * size
        sv, sf = sphere()
        P = s.joint_positions().astype(np.float32)
        self.joints = scene.add_batched_meshes_simple(
            "/skeleton/joints", sv, sf, batched_wxyzs=np.tile([1.0, 0.0, 0.0, 0.0], (len(names), 1)),
            batched_positions=P, batched_scales=np.where(semantic, radius, 0.7 * radius).astype(np.float32),
            batched_colors=colors, cast_shadow=False, receive_shadow=False,
        )
        self.bones = scene.add_line_segments(
            "/skeleton/bones", s.bone_segments(), colors=BONE_COLOR, thickness=5.0, thickness_units="screen",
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

    def _on_hover(self, event) -> None:
        """A `HoverEvent` from the page (on viser's event loop)."""
        if event.name == self.joints.name:
            self._hover_joint(event.instance_index if event.hovered else None)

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

        viser sends a message per assigned bone orientation or position, so only the values
        that changed are assigned, and only for joints some vertex is weighted to.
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
        opacity = SEE_THROUGH_OPACITY if self.gui_see_through.value else None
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
