"""The viewer's Skin tab: bone-heat weights, the mesh skinned live, a bone's heat map."""

from __future__ import annotations

import time

import numpy as np

from ._style import MESH_COLOR, SEE_THROUGH_OPACITY


class SkinTab:
    """The viewer's Skin tab: bone-heat weights, the mesh skinned live, a bone's heat map. (a part of `ViewerApp`)."""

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

        The first call adds the skinned mesh; later ones update it in place, because removing a
        skinned mesh crashes viser 1.1.1's stock page (its cleanup; see docs/viewer.md).
        """
        s = self.session
        w = s.weights
        wxyz, P = s.bind_poses_wxyz()
        with self._scene_lock:  # the animation stream may be posing the bones
            if self.skinned is None:
                self.skinned = self.server.scene.add_mesh_skinned(
                    "/skinned", s.vertices.astype(np.float32), s.faces.astype(np.uint32), bone_wxyzs=wxyz,
                    bone_positions=P, skin_weights=w.dense().astype(np.float32), color=MESH_COLOR,
                    opacity=SEE_THROUGH_OPACITY if self.gui_see_through.value else None, side="double",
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
