"""`ViewerApp`: the browser viewer on viser, a thin layer over `ViewerSession`.

Open it with ``quadrig view [MESH]``. The page shows the mesh (see-through), the
skeleton (bones as lines, joints as spheres; click a joint for its name) and a floor
grid, with tabs to fit, skin, animate and export. Every callback goes through
`_guard`, so an error becomes a message in the page and the server keeps running.
"""

from __future__ import annotations

import functools
import logging
import math
import threading
import time
from collections import deque
from pathlib import Path

import numpy as np

from ..examples import example_path
from ..io.mesh import load_mesh
from ..skeleton import PARAM_NAMES, SEMANTIC_JOINTS, reference_skeleton
from ._deps import require_viser
from .session import ViewerSession, read_landmarks

__all__ = ["ViewerApp", "serve"]

log = logging.getLogger(__name__)

_MESH_COLOR = (190, 120, 60)
_BONE_COLOR = (20, 50, 210)
_JOINT_COLOR = (255, 170, 0)
_SEMANTIC_COLOR = (230, 40, 60)
_SEE_THROUGH_OPACITY = 0.4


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
        self.times.append(now)
        while self.times and now - self.times[0] > self.window:
            self.times.popleft()
        if len(self.times) < 2:
            return 0.0
        return (len(self.times) - 1) / max(self.times[-1] - self.times[0], 1e-9)


class ViewerApp:
    """A running viewer: a viser server showing one mesh and its skeleton.

    Parameters
    ----------
    mesh_path : str or Path or None; None opens the bundled husky example.
    host : str, interface to listen on (127.0.0.1 by default: this machine only).
    port : int, HTTP and websocket port; 0 picks a free one (see `port`).
    verbose : bool, let viser print its banner.
    """

    def __init__(self, mesh_path=None, host: str = "127.0.0.1", port: int = 8080, verbose: bool = False) -> None:
        viser = require_viser()
        if not isinstance(port, int) or isinstance(port, bool) or not 0 <= port <= 65535:
            raise ValueError(f"port: expected an integer in 0..65535, got {port!r}")
        path = Path(mesh_path) if mesh_path is not None else example_path()
        mesh = load_mesh(path)
        self.mesh_path = path
        self.session = ViewerSession(mesh.vertices, mesh.faces, reference_skeleton())
        self._lock = threading.RLock()
        self._rate = _Rate()
        self.last_latency_ms = float("nan")
        self.errors: list[str] = []
        self.server = viser.ViserServer(host=host, port=port, verbose=verbose)
        self.server.gui.configure_theme(control_width="large", dark_mode=False, show_logo=False)
        self._build_scene()
        self._build_gui()
        self._push_skeleton()

    @property
    def port(self) -> int:
        return self.server.get_port()

    @property
    def url(self) -> str:
        return f"http://{self.server.get_host()}:{self.port}/"

    def stop(self) -> None:
        self.server.stop()

    # -- errors -----------------------------------------------------------------------------
    def _guard(self, fn):
        """Wrap a GUI callback: any exception becomes a message in the page."""

        @functools.wraps(fn)
        def wrapper(*args, **kwargs):
            try:
                return fn(*args, **kwargs)
            except Exception as e:  # the GUI boundary: report it and keep serving
                self._report_error(f"{fn.__name__.strip('_').replace('_', ' ')}: {e}")
                log.exception("viewer callback %s failed", fn.__name__)
                return None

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
        self._size = size
        scene.set_up_direction("+y")
        # No shadows and no environment map: each costs more than the rest of the
        # frame, and software renderers (headless CI) fall far below 60 Hz with them.
        scene.configure_default_lights(enabled=True, cast_shadow=False)
        scene.configure_environment_map(None)
        cell = 10.0 ** math.floor(math.log10(size / 4.0))
        self.grid = scene.add_grid(
            "/floor", width=3.0 * size, height=3.0 * size, plane="xz", cell_size=cell, section_size=10 * cell,
            position=(float(0.5 * (lo[0] + hi[0])), float(s.T_mesh_skel[1, 3]), float(0.5 * (lo[2] + hi[2]))),
        )
        self.mesh = scene.add_mesh_simple(
            "/mesh", s.vertices.astype(np.float32), s.faces.astype(np.uint32), color=_MESH_COLOR,
            opacity=_SEE_THROUGH_OPACITY, side="double", cast_shadow=False, receive_shadow=False,
        )
        names = s.skeleton.names
        semantic = np.array([n in SEMANTIC_JOINTS for n in names])
        colors = np.where(semantic[:, None], _SEMANTIC_COLOR, _JOINT_COLOR).astype(np.uint8)
        radius = 0.016 * size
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
        label.position = tuple(self.session.joint_positions()[j])
        label.visible = not label.visible
        self.gui_joint.content = f"Joint **{name}**" + (" (semantic)" if name in SEMANTIC_JOINTS else "")

    def _push_skeleton(self) -> None:
        """Send the current skeleton to the page in one atomic batch, then flush."""
        s = self.session
        P = s.joint_positions().astype(np.float32)
        with self.server.atomic():
            self.joints.batched_positions = P
            self.bones.points = s.bone_segments()
            for j, (n, label) in enumerate(self.labels.items()):
                if label.visible:
                    label.position = tuple(P[j])
        self.server.flush()

    # -- GUI --------------------------------------------------------------------------------
    def _build_gui(self) -> None:
        gui = self.server.gui
        gui.add_markdown(f"**quadrig** · {self.mesh_path.name} · {len(self.session.vertices)} vertices")
        self.gui_readout = gui.add_markdown("update latency: – · updates/s: –")
        self.gui_error = gui.add_markdown("", visible=False)
        self.gui_joint = gui.add_markdown("Click a joint to see its name.")
        self.gui_see_through = gui.add_checkbox("See-through mesh", initial_value=True)
        self.gui_see_through.on_update(self._guard(self._on_see_through))
        self.gui_names = gui.add_checkbox("All joint names", initial_value=False)
        self.gui_names.on_update(self._guard(self._on_all_names))
        tabs = gui.add_tab_group()
        with tabs.add_tab("Fit"):
            self._build_fit_tab()
        with tabs.add_tab("Export"):
            self._build_export_tab()

    def _on_see_through(self, event) -> None:
        self.mesh.opacity = _SEE_THROUGH_OPACITY if self.gui_see_through.value else None

    def _on_all_names(self, event) -> None:
        P = self.session.joint_positions()
        with self.server.atomic():
            for j, label in enumerate(self.labels.values()):
                label.position = tuple(P[j])
                label.visible = self.gui_names.value

    # Fit tab.
    def _build_fit_tab(self) -> None:
        gui = self.server.gui
        self.sliders = {}
        with gui.add_folder("Control parameters"):
            for name in PARAM_NAMES:
                spec = self.session.slider(name)
                h = gui.add_slider(spec.label, min=spec.lo, max=spec.hi, step=spec.step, initial_value=spec.value,
                                   hint=f"{name}, in {'degrees' if spec.unit == '°' else 'mesh units' if spec.unit == 'u' else 'times the reference size'}")
                h.on_update(self._guard(functools.partial(self._on_slider, name)))
                self.sliders[name] = h
            self.gui_reset = gui.add_button("Reset parameters", icon=None)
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

    def _after_update(self, t0: float) -> None:
        now = time.perf_counter()
        self.last_latency_ms = (now - t0) * 1e3
        rate = self._rate.tick(now)
        self._clear_error()
        self.gui_readout.content = f"update latency: {self.last_latency_ms:.2f} ms · updates/s: {rate:.0f}"
        if self._landmarks is not None:
            self._show_table()

    def _sync_sliders(self) -> None:
        """Set every slider's range and value from the session (no callbacks act on it)."""
        for name, h in self.sliders.items():
            spec = self.session.slider(name)
            h.min, h.max, h.step = spec.lo, spec.hi, spec.step
            h.value = spec.value

    def _on_reset(self, event) -> None:
        t0 = time.perf_counter()
        with self._lock:
            self.session.reset()
            self._push_skeleton()
            self._sync_sliders()
        self._after_update(t0)

    def _on_ground_truth(self, event) -> None:
        f = self.gui_gt.value
        self._landmarks = read_landmarks(f.content, label=f"landmarks file {f.name!r}")
        self._show_table()

    def _show_table(self) -> None:
        table = self.session.error_table(self._landmarks)
        self.gui_table.content = table.markdown()

    # Export tab.
    def _build_export_tab(self) -> None:
        gui = self.server.gui
        self.gui_export_glb = gui.add_button("Export GLB")
        self.gui_export_glb.on_click(self._guard(self._on_export_glb))
        self.gui_export_params = gui.add_button("Export params JSON")
        self.gui_export_params.on_click(self._guard(self._on_export_params))

    def _stem(self) -> str:
        return self.mesh_path.stem

    def _on_export_glb(self, event) -> None:
        with self._lock:
            data = self.session.skeleton_glb()
        event.client.send_file_download(f"{self._stem()}.rigged.glb", data, save_immediately=True)

    def _on_export_params(self, event) -> None:
        with self._lock:
            text = self.session.params_json()
        event.client.send_file_download(f"{self._stem()}.params.json", text.encode("utf-8"), save_immediately=True)


def serve(mesh_path=None, host: str = "127.0.0.1", port: int = 8080) -> None:
    """Run the viewer until interrupted (Ctrl-C)."""
    app = ViewerApp(mesh_path, host=host, port=port, verbose=False)
    print(f"quadrig viewer: open {app.url}  (Ctrl-C to stop)", flush=True)
    try:
        while True:
            time.sleep(3600)
    finally:
        app.stop()
