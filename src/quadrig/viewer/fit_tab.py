"""The viewer's Fit tab: a slider per control parameter, auto-fit, landmark drags, ground truth."""

from __future__ import annotations

import functools
import time

import numpy as np

from ..skeleton import PARAM_NAMES, mirror_name
from ._style import HANDLE_COLOR
from .session import ViewerSession, read_landmarks


class FitTab:
    """The viewer's Fit tab: a slider per control parameter, auto-fit, landmark drags, ground truth. (a part of `ViewerApp`)."""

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

        A range is assigned only when it changed: viser casts every assigned prop, changed or not.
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
                        f"/landmarks/{name}", radius=1.4 * self._radius, color=HANDLE_COLOR, subdivisions=1,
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
