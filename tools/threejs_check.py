"""Open a GLB in three.js (its GLTFLoader, in headless Chromium) and report what it made of it.

    .venv/bin/python tools/threejs_check.py FILE.glb [--sample CLIP:SECONDS]

Needs ``npm ci`` (the ``three`` package in node_modules), Debian's Chromium and
Playwright (the viewer extra). Serves the file, three.js and tools/threejs_check.html
on 127.0.0.1, loads the page, and prints one JSON object::

    {"three": "187", "animations": [{"name", "duration", "tracks"}],
     "skinned_meshes": [{"name", "vertices", "bones": [...]}],
     "sample": {"clip", "time", "bones": {name: [x, y, z]},
                "rest": [[x, y, z, ...] per skinned mesh], "posed": [...]},
     "lit_pixels": n, "pixels": n}

``--sample`` plays that clip with an AnimationMixer at that time and reports every
bone's world position and every skinned vertex as three.js skins it
(``SkinnedMesh.applyBoneTransform``, the CPU twin of its shader), so a test can compare
three.js's playback with quadrig's. ``lit_pixels`` counts the non-black pixels of one
rendered frame. Exit code 1 with one line on stderr when three.js fails to load the file.
"""

from __future__ import annotations

import argparse
import functools
import http.server
import io
import json
import sys
import tempfile
import threading
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PAGE = ROOT / "tools" / "threejs_check.html"
THREE = ROOT / "node_modules" / "three"
sys.path.insert(0, str(ROOT / "tests"))  # the Playwright harness (tests/browser.py)


class _Handler(http.server.SimpleHTTPRequestHandler):
    """Serves /check.html, /model.glb and /three/… only."""

    extensions_map = {**http.server.SimpleHTTPRequestHandler.extensions_map, ".js": "text/javascript",
                      ".glb": "model/gltf-binary"}

    def __init__(self, *args, model: Path, **kwargs) -> None:
        self.model = model
        super().__init__(*args, **kwargs)

    def translate_path(self, path: str) -> str:
        path = path.split("?", 1)[0]
        if path == "/check.html":
            return str(PAGE)
        if path == "/model.glb":
            return str(self.model)
        if path.startswith("/three/") and ".." not in path:
            return str(THREE / path[len("/three/"):])
        return str(ROOT / "nonexistent")

    def log_message(self, *args) -> None:  # keep stdout for the JSON
        pass


class _Server(http.server.ThreadingHTTPServer):
    """The page's server, silent about requests the browser abandons."""

    daemon_threads = True

    def handle_error(self, request, client_address) -> None:
        # The page is closed as soon as it reports, while three.js may still be fetching: a
        # reset or broken pipe then is the browser leaving, not an error of the check.
        if isinstance(sys.exc_info()[1], ConnectionError):
            return
        super().handle_error(request, client_address)


def check(path: Path, sample: str | None = None, timeout_s: float = 120.0) -> dict:
    """Load ``path`` in three.js and return the page's report (see the module docstring)."""
    import numpy as np
    from PIL import Image
    from playwright.sync_api import sync_playwright

    from browser import CHROMIUM_ARGS, chromium_path

    exe = chromium_path()
    if exe is None:
        raise FileNotFoundError("no Chromium found (looked at $QUADRIG_CHROMIUM and /usr/bin/chromium)")
    if not (THREE / "build" / "three.module.js").is_file():
        raise FileNotFoundError(f"three.js is not installed in {THREE} (run `npm ci`)")
    handler = functools.partial(_Handler, model=Path(path).resolve())
    server = _Server(("127.0.0.1", 0), handler)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    url = f"http://127.0.0.1:{server.server_address[1]}/check.html?file=/model.glb"
    if sample:
        url += f"&sample={sample}"
    try:
        with tempfile.TemporaryDirectory(prefix="quadrig-threejs-") as profile, sync_playwright() as pw:
            ctx = pw.chromium.launch_persistent_context(profile, executable_path=str(exe), args=list(CHROMIUM_ARGS),
                                                        headless=True, viewport={"width": 320, "height": 240})
            try:
                page = ctx.new_page()
                page.goto(url)
                page.wait_for_function("window.__result !== undefined || window.__error !== undefined",
                                       timeout=timeout_s * 1000)
                error = page.evaluate("window.__error")
                if error:
                    raise RuntimeError(f"three.js could not load {path}: {error.splitlines()[0]}")
                result = page.evaluate("window.__result")
                shot = Image.open(io.BytesIO(page.locator("canvas").screenshot())).convert("L")
            finally:
                ctx.close()
    finally:
        server.shutdown()
        server.server_close()
    lum = np.asarray(shot)
    result["lit_pixels"] = int((lum > 8).sum())
    result["pixels"] = int(lum.size)
    return result


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("file", type=Path)
    ap.add_argument("--sample", metavar="CLIP:SECONDS")
    args = ap.parse_args(argv)
    try:
        doc = check(args.file, args.sample)
    except (RuntimeError, FileNotFoundError) as e:
        print(f"threejs_check: {e}", file=sys.stderr)
        return 1
    json.dump(doc, sys.stdout)
    print()
    return 0


if __name__ == "__main__":
    sys.exit(main())
