"""Hostile options: absurd numbers, bad spellings, sizes past the limits, terrain files, the viewer's port."""

from __future__ import annotations

import zipfile

import numpy as np
import pytest

from .conftest import HUSKY

ANIMATE_BAD = {
    "fps-zero": (["--fps", "0"], "--fps"),
    "fps-negative": (["--fps", "-1"], "--fps"),
    "fps-nan": (["--fps", "nan"], "--fps"),
    "fps-inf": (["--fps", "inf"], "--fps"),
    "fps-huge": (["--fps", "1e9"], "--fps"),
    "fps-text": (["--fps", "fast"], "--fps"),
    "speed-zero": (["--speed", "0"], "--speed"),
    "speed-negative": (["--speed", "-1"], "--speed"),
    "speed-nan": (["--speed", "nan"], "--speed"),
    "speed-inf": (["--speed", "inf"], "--speed"),
    "speed-1e300": (["--speed", "1e300"], "below 1e"),
    "speed-open-ramp": (["--speed", "1:"], "--speed"),
    "speed-ramp-from-nothing": (["--speed", ":1"], "--speed"),
    "speed-words": (["--speed", "a:b"], "--speed"),
    "speed-empty": (["--speed", ""], "--speed"),
    "duration-zero": (["--duration", "0"], "--duration"),
    "duration-negative": (["--duration", "-3"], "--duration"),
    "duration-nan": (["--duration", "nan"], "--duration"),
    "duration-inf": (["--duration", "inf"], "--duration"),
    "duration-1e6": (["--duration", "1e6"], "--max-frames"),
    "duration-1e300": (["--duration", "1e300"], "--max-frames"),
    "slow-fps-long-clip": (["--fps", "1", "--duration", "30000"], "--max-samples"),
    "fast-fps-long-clip": (["--fps", "1000", "--duration", "60"], "--max-frames"),
    "in-place-long": (["--in-place", "--duration", "1e5"], "--max-frames"),
    "path-circle-zero": (["--path", "circle:0"], "path"),
    "path-circle-nan": (["--path", "circle:nan"], "path"),
    "path-straight-nan": (["--path", "straight:nan"], "path"),
    "path-no-waypoints": (["--path", "waypoints:"], "path"),
    "path-one-coordinate": (["--path", "waypoints:1"], "path"),
    "path-unknown": (["--path", "spiral:3"], "path"),
    "look-at-two": (["--look-at", "1,2"], "--look-at"),
    "look-at-words": (["--look-at", "a,b,c"], "--look-at"),
    "look-at-nan": (["--look-at", "nan,0,0"], "--look-at"),
    "look-at-four": (["--look-at", "1,2,3,4"], "--look-at"),
    "gait-unknown": (["--gait", "moonwalk"], "moonwalk"),
    "gait-empty": (["--gait", ""], "gait"),
    "units-zero": (["--units-per-metre", "0"], "--units-per-metre"),
    "units-nan": (["--units-per-metre", "nan"], "--units-per-metre"),
    "max-frames-zero": (["--max-frames", "0"], "--max-frames"),
    "max-frames-text": (["--max-frames", "lots"], "--max-frames"),
    "unknown-option": (["--wings", "2"], "unrecognized"),
    "in-place-on-a-circle": (["--in-place", "--path", "circle:3"], "in_place"),
}


@pytest.mark.parametrize("name", list(ANIMATE_BAD))
def test_animate_refuses_bad_options(hq, name):
    args, match = ANIMATE_BAD[name]
    rig = hq.copy(hq.rigged, "in.glb")
    hq.run("animate", rig, "-o", hq.tmp / "o.glb", "--bvh", hq.tmp / "o.bvh", *args, match=match)


def test_raising_the_frame_limit_lets_a_longer_clip_through(hq):
    rig = hq.copy(hq.rigged, "in.glb")
    hq.run("animate", rig, "-o", hq.tmp / "o.glb", "--duration", "2", "--max-frames", "50", match="--max-frames")
    hq.run("animate", rig, "-o", hq.tmp / "o.glb", "--duration", "2", "--max-frames", "200", code=0)


@pytest.mark.parametrize("args", [["--speed", "1e-9"], ["--duration", "1e-9"], ["--fps", "1"],
                                  ["--units-per-metre", "1e-300"], ["--path", "waypoints:0,0;0,0;0,0"],
                                  ["--speed", "1e9"], ["--speed", "1e99"], ["--speed", "1:1e9"]],
                         ids=["crawl", "instant", "one-fps", "tiny-units", "waypoints-in-one-place", "speed-1e9",
                              "speed-1e99", "speed-ramp-to-1e9"])
def test_animate_extreme_options_work_or_refuse_cleanly(hq, args):
    """Under the memory cap: ``--speed 1e9`` grew to 12 GB before a MemoryError traceback."""
    rig = hq.copy(hq.rigged, "in.glb")
    hq.run_ok_or_refused("animate", rig, "-o", hq.tmp / "o.glb", *args)


@pytest.mark.parametrize("args, match", [
    (["--up", "w"], "--up|up"), (["--forward", "+q"], "forward"), (["--up", "+y", "--forward", "+y"], "forward|up"),
    (["--up", "1"], "up")], ids=["up-w", "forward-q", "same-axes", "up-number"])
def test_fit_refuses_bad_axes(hq, args, match):
    hq.run("fit", HUSKY, *args, match=match)


@pytest.mark.parametrize("args, match", [
    (["--workers", "0"], "--workers"), (["--gaits", "moonwalk"], "moonwalk"), (["--gaits", ","], "--gaits"),
    (["--fps", "0"], "--fps"), (["--fps", "100000"], "--fps"), (["--workers", "many"], "--workers")],
    ids=["workers-0", "gait-moonwalk", "no-gaits", "fps-0", "fps-huge", "workers-text"])
def test_batch_checks_options_before_any_work(hq, args, match):
    """Each of these failed every item after its rigging (leaving five files per item) before."""
    hq.run("batch", HUSKY, "-o", hq.tmp / "out", *args, match=match)


# -- terrain files ---------------------------------------------------------------------------
def _npz(path, **arrays):
    np.savez(path, **arrays)
    return path


def _bomb(path):
    """An .npz whose heights header claims 10^10 float64 values over a few bytes of data."""
    header = b"{'descr': '<f8', 'fortran_order': False, 'shape': (100000, 100000), }"
    header += b" " * (63 - (10 + len(header)) % 64) + b"\n"
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("x.npy", _npy(np.linspace(-1, 1, 4)))
        z.writestr("z.npy", _npy(np.linspace(-1, 1, 4)))
        z.writestr("heights.npy", b"\x93NUMPY\x01\x00" + len(header).to_bytes(2, "little") + header + b"\0" * 64)
    return path


def _npy(a) -> bytes:
    import io

    buf = io.BytesIO()
    np.save(buf, a)
    return buf.getvalue()


TERRAIN_BAD = {
    "not-a-zip": (lambda p: p.write_bytes(b"PK\x03\x04 not really a zip"), "BadZipFile|zip"),
    "empty": (lambda p: p.write_bytes(b""), "terrain|t.npz"),
    "missing-heights": (lambda p: _npz(p, x=np.arange(3.0), z=np.arange(3.0)), "missing array"),
    "wrong-shape": (lambda p: _npz(p, x=np.arange(3.0), z=np.arange(4.0), heights=np.zeros((3, 3))), "heights"),
    "nan-heights": (lambda p: _npz(p, x=np.arange(3.0), z=np.arange(3.0), heights=np.full((3, 3), np.nan)),
                    "finite"),
    "header-bomb": (_bomb, "--max-samples"),
    "pickled-object": (lambda p: _npz(p, x=np.array([{}], dtype=object), z=np.arange(3.0),
                                      heights=np.zeros((3, 3))), "pickle|terrain|t.npz"),
}


@pytest.mark.parametrize("name", list(TERRAIN_BAD))
def test_animate_refuses_bad_terrain_files(hq, name):
    make, match = TERRAIN_BAD[name]
    ter = hq.tmp / "t.npz"
    make(ter)
    rig = hq.copy(hq.rigged, "in.glb")
    hq.run("animate", rig, "--terrain", ter, "-o", hq.tmp / "o.glb", match=match)


def test_animate_refuses_a_terrain_mesh_that_is_not_one(hq):
    ter = hq.file("t.obj", "this is not an obj file\n")
    rig = hq.copy(hq.rigged, "in.glb")
    hq.run("animate", rig, "--terrain", ter, "-o", hq.tmp / "o.glb", match="t.obj")


# -- the viewer's port and host ---------------------------------------------------------------------
@pytest.mark.parametrize("port", ["70000", "-1", "http"])
def test_view_refuses_bad_ports(hq, port):
    hq.run("view", HUSKY, "--port", port, match="--port")


class _FakeApp:
    def __init__(self, mesh, host, port, verbose):
        self.port = 8123 if port == 8080 else port
        self.url = f"http://{host}:{self.port}/"

    def stop(self):
        pass


@pytest.mark.parametrize("host, port, expect", [
    ("127.0.0.1", "8080", ["port 8080 is busy; using port 8123"]),
    ("0.0.0.0", "9000", ["reachable from the network"]),
    ("127.0.0.1", "9000", [])], ids=["busy-port", "all-interfaces", "local"])
def test_view_says_when_the_port_moved_or_the_viewer_is_public(capsys, monkeypatch, host, port, expect):
    import quadrig.viewer.app as app
    from quadrig.cli import main

    monkeypatch.setattr(app, "ViewerApp", _FakeApp)
    monkeypatch.setattr("time.sleep", lambda s: (_ for _ in ()).throw(KeyboardInterrupt()))
    monkeypatch.setattr("quadrig.viewer._deps.require_viser", lambda: None)
    assert main(["view", str(HUSKY), "--host", host, "--port", port]) == 130
    err = capsys.readouterr().err
    for e in expect:
        assert e in err, err
    assert len(err.strip().splitlines()) == len(expect) + 1  # and "interrupted"
