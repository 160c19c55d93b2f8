"""Viewer latency and streaming rate, measured in the page (headless Chromium).

1. Slider → bone transforms: the viewer runs as ``quadrig view`` in its own process
   on the bundled husky. The h slider is changed from the page by mouse clicks on
   its track (alternately either side of the middle) and by the Home / End keys on
   its thumb. A probe in the page timestamps each input event, the page's next
   animation frame, the moment the page sends the new value to its websocket
   worker, the arrival of the message carrying the new joint positions
   (``/skeleton/joints``) in that worker, its delivery to the page's main thread,
   and the end of the next animation frame. Target: median ≤ 16 ms (one 60 Hz
   frame).

   The "next animation frame" row is the start of the frame after delivery, in
   which viser's message drain applies the new transforms to the three.js
   objects (then it draws them).

   Where the time goes. The page is quadrig's patched viser client
   (``quadrig/viewer/client``). It sends a slider change at once, leaves the DOM
   untouched until the server's answer is queued (any DOM change makes Chromium
   draw a frame first, and only then deliver the worker's message), and does
   not start an idle "settle" frame while the answer is awaited (with software
   WebGL one frame blocks the main thread for 50-100 ms). viser's stock page
   re-renders the slider on the press and sends the value only in the next
   animation frame (Mantine's ``useMove``). From the new value to the bones in
   the worker is the websocket round trip plus the server's work (about 1.3 ms
   for the slider callback with a skinned mesh). See docs/viewer.md, "Speed".
2. Animation streaming: the koala (49,999 vertices) is skinned from the page, a
   walk is played, and the page counts the batches of bone transforms
   (``/skinned``) it receives per second. Target: ≥ 60 updates/s; the server
   sends 64 a second (``quadrig.viewer._pacing.STREAM_HZ``). Chromium's software
   renderer draws this mesh at about 2 frames/s and takes every CPU it can, so on
   a small machine the server loses poses to CPU starvation (the load average is
   printed for that reason).

Koala model: "Koala" by Yahoo! JAPAN (https://www.thingiverse.com/thing:182245),
CC BY 3.0, from ../shared/models/koala-yahoojapan-thingiverse.

Run: ``.venv/bin/python benchmarks/bench_viewer.py [--steps 40] [--input both] [--no-slider] [--no-stream]
[--page patched|stock] [--width 960 --height 640]``.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))  # the Playwright harness (tests/browser.py)
KOALA = ROOT.parent / "shared" / "models" / "koala-yahoojapan-thingiverse" / "koala.obj"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def viewer_process(mesh: Path | None, page: str = "patched"):
    """``quadrig view [mesh] --port P`` in a child process; yields its URL.

    ``page="stock"`` serves viser's stock page instead of quadrig's patched one
    (`quadrig.viewer.app.serve` with ``patched_client=False``).
    """
    port = _free_port()
    if page == "stock":
        cmd = [sys.executable, "-c", "import sys; from quadrig.viewer.app import serve; "
               "serve(sys.argv[1] or None, port=int(sys.argv[2]), patched_client=False)", str(mesh or ""), str(port)]
    else:
        cmd = [sys.executable, "-m", "quadrig", "view", "--port", str(port)] + ([str(mesh)] if mesh else [])
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        for line in proc.stdout:  # viser's banner comes first, then our "open http://..." line
            if "open http" in line:
                break
        else:
            raise RuntimeError(f"viewer did not start (exit status {proc.wait()})")
        yield f"http://127.0.0.1:{port}/"
    finally:
        proc.terminate()
        proc.wait(timeout=20)


def bench_slider(steps: int, width: int, height: int, idle_ms: float, how: str, page_kind: str) -> dict:
    """Time ``steps`` changes of the h slider; ``how`` is "mouse" (track clicks) or "keys" (Home / End)."""
    from browser import open_page

    with viewer_process(None, page_kind) as url, open_page(url, width, height) as page:
        if how == "mouse":
            page.time_slider_clicks("pelvis height", [0.4, 0.6])  # warm up
            # Click the h slider's track alternately left and right of the middle, as a mouse does.
            timings = page.time_slider_clicks("pelvis height", [0.4 if k % 2 == 0 else 0.6 for k in range(steps)],
                                              idle_ms=idle_ms)
        else:
            page.time_slider_steps("pelvis height", 2, key=("Home", "End"))  # warm up
            timings = page.time_slider_steps("pelvis height", steps, key=("Home", "End"), idle_ms=idle_ms)
    legs = {key: np.array([getattr(t, f"to_{key}_ms") for t in timings])
            for key in ("raf", "send", "socket", "batch", "frame")}
    # From the moment the page has the new value (and sends it), not from the input event.
    legs["value_socket"] = legs["socket"] - legs["send"]
    legs["value_batch"] = legs["batch"] - legs["send"]
    out = {"n": len(timings)}
    for key, a in legs.items():
        out[f"{key}_median"], out[f"{key}_p90"] = float(np.nanmedian(a)), float(np.nanpercentile(a, 90))
    return out


def bench_stream(seconds: float, width: int, height: int, page_kind: str) -> dict:
    from browser import open_page

    with viewer_process(KOALA, page_kind) as url, open_page(url, width, height) as page:
        pg = page.page
        pg.get_by_role("tab", name="Skin").click()
        pg.get_by_role("button", name="Compute weights").click()
        pg.wait_for_selector("text=now follows", timeout=300000)
        pg.get_by_role("tab", name="Animate").click()
        pg.get_by_role("button", name="Play").click()
        pg.wait_for_timeout(1500)  # settle
        rec0 = page.probe()
        n0 = len(rec0["batches"])
        t0 = pg.evaluate("performance.timeOrigin + performance.now()")
        frames0 = pg.evaluate("""() => new Promise(r => { let n = 0; const t = performance.now();
            (function f() { n++; if (performance.now() - t < %d) requestAnimationFrame(f); else r(n); })(); })"""
                              % int(seconds * 1000))
        t1 = pg.evaluate("performance.timeOrigin + performance.now()")
        readout = pg.locator("p", has_text="updates/s").first.inner_text()
        pg.get_by_role("button", name="Pause").click()
        pg.wait_for_timeout(3000)  # let the page's main thread drain what its worker received
        batches = page.probe()["batches"][n0:]
    # One pose update is one "/skeleton/joints" message plus the skinned mesh's bone
    # messages; viser may split an update over two websocket messages, or drop an
    # older pose when a newer one is queued, so count the joints messages.
    def count(sel):
        return sum(b["names"].count("/skeleton/joints") for b in sel if "/skinned" in b["names"])

    main_sel = [b for b in batches if t0 <= b["t"] <= t1]
    ws_sel = [b for b in batches if b["ws"] is not None and t0 <= b["ws"] <= t1]
    span = (t1 - t0) / 1e3
    times = np.array([b["ws"] for b in ws_sel if "/skeleton/joints" in b["names"]])
    gaps = np.diff(times) if len(times) > 1 else np.array([np.nan])
    return {"seconds": span, "updates_per_s": count(main_sel) / span, "socket_updates_per_s": count(ws_sel) / span,
            "readout": readout, "frames_per_s": frames0 / span, "gap_median_ms": float(np.median(gaps)),
            "gap_p90_ms": float(np.percentile(gaps, 90))}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=40, help="slider changes to time")
    ap.add_argument("--seconds", type=float, default=5.0, help="streaming window")
    ap.add_argument("--idle-ms", type=float, default=None,
                    help="wait this long after each drawn update before the next click "
                         "(default: two runs, 0 and 600 ms, i.e. back to back and on a page at rest)")
    ap.add_argument("--input", choices=("mouse", "keys", "both"), default="both",
                    help="slider changes by mouse clicks on its track, by the Home/End keys, or both")
    ap.add_argument("--no-stream", action="store_true", help="skip the koala streaming part")
    ap.add_argument("--no-slider", action="store_true", help="skip the slider part")
    ap.add_argument("--page", choices=("patched", "stock"), default="patched",
                    help="quadrig's patched viser page (default) or viser's stock page, for comparison")
    ap.add_argument("--width", type=int, default=960)
    ap.add_argument("--height", type=int, default=640)
    args = ap.parse_args(argv)
    from browser import chromium_path

    if chromium_path() is None:
        print("bench_viewer: no Chromium at /usr/bin/chromium; nothing measured", file=sys.stderr)
        return 1
    print(f"{args.page} page, viewport {args.width}x{args.height}, headless Chromium (software WebGL), "
          f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs")
    t = time.perf_counter()
    hows = () if args.no_slider else ("mouse", "keys") if args.input == "both" else (args.input,)
    for how in hows:
        for idle in ([args.idle_ms] if args.idle_ms is not None else [0.0, 600.0]):
            s = bench_slider(args.steps, args.width, args.height, idle, how, args.page)
            what = "back to back" if idle == 0 else f"{idle:.0f} ms after the page came to rest"
            inputs = "clicks on its track" if how == "mouse" else "Home/End presses"
            print(f"slider → bone transforms in the page (husky, {s['n']} {inputs} on the h slider, {what}; "
                  "median / p90):")
            rows = (("raf", "input → the page's next animation frame"),
                    ("send", "input → the page sends the new value"),
                    ("socket", "input → bones arrived in the page's websocket worker"),
                    ("batch", "input → bones delivered to the page's main thread"),
                    ("frame", "input → the next animation frame (applies them)"),
                    ("value_socket", "new value in the page → bones in its worker"),
                    ("value_batch", "new value in the page → bones on its main thread"))
            for key, text in rows:
                m, p90 = s[f"{key}_median"], s[f"{key}_p90"]
                verdict = f" [target ≤ 16 ms: {'PASS' if m <= 16 else 'FAIL'}]" if key in ("socket", "batch") else ""
                print(f"  {text:<52} {m:6.1f} / {p90:6.1f} ms{verdict}")
    if KOALA.is_file() and not args.no_stream:
        a = bench_stream(args.seconds, args.width, args.height, args.page)
        ok = lambda v: "PASS" if v >= 60 else "FAIL"  # noqa: E731
        print(f"animation streaming (koala, 49,999 vertices, skinned, {a['seconds']:.1f} s window):")
        print(f"  pose updates arriving in the page's websocket worker: {a['socket_updates_per_s']:.1f}/s "
              f"[target ≥ 60: {ok(a['socket_updates_per_s'])}] (arrival gaps: median {a['gap_median_ms']:.1f} ms, "
              f"p90 {a['gap_p90_ms']:.1f} ms)")
        print(f"  pose updates delivered to the page's main thread:     {a['updates_per_s']:.1f}/s "
              f"[target ≥ 60: {ok(a['updates_per_s'])}]")
        print(f"  frames drawn by the page (software WebGL):             {a['frames_per_s']:.1f}/s")
        print(f"  the viewer's own readout while streaming:              {a['readout']}")
    elif not args.no_stream:
        print(f"animation streaming: skipped, {KOALA} not found")
    print(f"total {time.perf_counter() - t:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
