"""Screenshots of the viewer's main states, for the documentation.

    .venv/bin/python tools/viewer_screenshots.py OUT_DIR [--landmarks Husky.landmarks.json]

Opens the viewer on the bundled husky in headless Chromium and saves palette PNGs
(small enough for a README): the fit, a hovered joint's name, the landmark mode with the
ground-truth table, the weight heat map, a gait frame, and the skinned mesh adapted to a
lowered h.
"""

from __future__ import annotations

import argparse
import io
import sys
from pathlib import Path

# The Playwright harness lives with the tests.
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

__all__ = ["take_screenshots"]


def _save_png(png: bytes, path: Path, colors: int = 128) -> int:
    """Save screenshot bytes as a palette PNG; returns its size in bytes."""
    from PIL import Image

    img = Image.open(io.BytesIO(png)).convert("RGB").quantize(colors=colors, method=Image.Quantize.MEDIANCUT)
    img.save(path, optimize=True)
    return path.stat().st_size


def take_screenshots(out_dir, landmarks=None, width: int = 1280, height: int = 800) -> dict[str, int]:
    """Save the screenshots into ``out_dir``; returns file name → size in bytes."""
    from browser import open_page

    from quadrig.viewer.app import ViewerApp

    out = Path(out_dir)
    if not out.is_dir():
        raise ValueError(f"out_dir: expected an existing folder, got {str(out)!r}")
    sizes = {}
    app = ViewerApp(port=0)
    try:
        with open_page(app.url, width, height) as d:
            pg = d.page

            def shot(name: str) -> None:
                pg.wait_for_timeout(1500)
                sizes[name] = _save_png(pg.screenshot(), out / name)

            shot("viewer-fit.png")
            # Hover the withers: its name appears beside it.
            camera = next(iter(app.server.get_clients().values())).camera
            j = app.session.skeleton.index("withers")
            pg.mouse.move(*d.canvas_xy(app.shown_positions[j], camera)[0], steps=5)
            shot("viewer-hover.png")
            pg.mouse.move(5, height - 5)
            if landmarks is not None:
                with pg.expect_file_chooser() as fc:
                    pg.get_by_role("button", name="Load landmarks (.json)").click()
                fc.value.set_files(str(landmarks))
                pg.wait_for_selector("td:has-text('withers')", timeout=15000)
            pg.get_by_text("Landmark mode").click()
            pg.get_by_text("All joint names").click()
            pg.locator("text=Control parameters").first.click()  # fold the sliders to show the table
            shot("viewer-landmarks.png")
            pg.get_by_text("All joint names").click()
            pg.get_by_text("Landmark mode").click()
            pg.locator("text=Control parameters").first.click()
            pg.get_by_role("tab", name="Skin").click()
            pg.get_by_role("button", name="Compute weights").click()
            pg.wait_for_selector("text=now follows", timeout=60000)
            pg.get_by_text("Heat map of its weights").click()
            shot("viewer-heatmap.png")
            pg.get_by_text("Heat map of its weights").click()
            pg.get_by_role("tab", name="Animate").click()
            app.gui_gait.value = "trot"
            pg.get_by_role("button", name="Generate clip").click()
            pg.wait_for_selector("text=Clip trot", timeout=15000)
            app._play_t = 0.3
            pb = app.session.playback
            app._show_frame(pb, pb.frame(0.3))
            shot("viewer-animate.png")
            pg.get_by_role("tab", name="Fit").click()
            # Lower h by a fifth, or to near its lower bound if that is closer (typed into the
            # number box: arrow keys would also orbit the camera).
            h, lo = app.session.params.pelvis_height, app.session.slider("pelvis_height").lo
            box = d.slider_input("pelvis height")
            box.fill(f"{max(0.8 * h, lo + 0.1 * (h - lo)):.4f}")
            box.press("Enter")
            shot("viewer-adapt.png")
    finally:
        app.stop()
    return sizes


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="tools/viewer_screenshots.py", description=__doc__.split("\n")[0])
    ap.add_argument("out_dir")
    ap.add_argument("--landmarks", help="a ground-truth landmarks file to show the error table")
    args = ap.parse_args(argv)
    for name, size in take_screenshots(args.out_dir, args.landmarks).items():
        print(f"{name}: {size / 1024:.0f} KiB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
