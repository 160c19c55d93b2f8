"""The viewer's Animate tab: a gait clip made and streamed to the page."""

from __future__ import annotations

import asyncio
import logging
import math
import time

from ..anim.gait import GAITS
from ._pacing import MIN_STREAM_SLEEP, READOUT_INTERVAL, STREAM_HZ

log = logging.getLogger(__name__)


class AnimateTab:
    """The viewer's Animate tab: a gait clip made and streamed to the page. (a part of `ViewerApp`)."""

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

        On the event loop each pose reaches the websocket sender before the next is made;
        from a thread, two late poses could be queued together and viser would send only the newer.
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
            await asyncio.sleep(max(next_t - loop.time(), MIN_STREAM_SLEEP))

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
