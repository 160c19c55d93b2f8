"""Hostile paths: outputs that are inputs or each other, missing folders, all-or-nothing writes, temp files."""

from __future__ import annotations

import json
import os
import socket
import re
from pathlib import Path

import pytest

from .conftest import HUSKY


def _animate_case(hq, name):
    """(args, match) for a bad animate path layout ``name``, built in hq.tmp."""
    t = hq.tmp
    rig = hq.copy(hq.rigged, "in.glb")
    keys = hq.file("keys.json", json.dumps({"duration": 1.0}))
    (t / "adir").mkdir()
    (t / "hard.glb").hardlink_to(rig)
    (t / "link.glb").symlink_to(rig)
    (t / "sub").mkdir()
    cases = {
        "footfall-is-input": (["-o", t / "o.glb", "--footfall", rig], "also an input"),
        "out-is-input": (["-o", rig], "also an input"),
        "bvh-is-out": (["-o", t / "x.glb", "--bvh", t / "x.glb"], "same file as -o"),
        "footfall-is-out": (["-o", t / "x.glb", "--footfall", t / "x.glb"], "same file as -o"),
        "footfall-is-bvh": (["-o", t / "x.glb", "--bvh", t / "y", "--footfall", t / "y"], "same file as --bvh"),
        "bvh-missing-folder": (["-o", t / "out.glb", "--bvh", t / "nodir" / "x.bvh"], "does not exist"),
        "footfall-missing-folder": (["-o", t / "out.glb", "--footfall", t / "nodir" / "f.png"], "does not exist"),
        "out-missing-folder": (["-o", t / "nodir" / "o.glb"], "does not exist"),
        "out-symlink-to-input": (["-o", t / "link.glb"], "also an input"),
        "out-hardlink-to-input": (["-o", t / "hard.glb"], "also an input"),
        "out-is-folder": (["-o", t / "adir"], "is a folder"),
        "out-through-dotdot": (["-o", t / "sub" / ".." / "in.glb"], "also an input"),
        "out-is-keys": (["--keys", keys, "-o", keys], "also an input"),
        "bvh-is-keys": (["--keys", keys, "-o", t / "o.glb", "--bvh", keys], "also an input"),
        "out-under-a-file": (["-o", t / "keys.json" / "o.glb"], "not a folder"),
        "sheet-is-input": (["-o", t / "o.glb", "--sheet", rig], "also an input"),
        "sheet-is-footfall": (["-o", t / "o.glb", "--footfall", t / "f.png", "--sheet", t / "f.png"],
                              "same file as --footfall"),
        "sheet-missing-folder": (["-o", t / "o.glb", "--sheet", t / "nodir" / "s.png"], "does not exist"),
    }
    args, match = cases[name]
    return ["animate", rig, *args], match


ANIMATE_CASES = ["footfall-is-input", "out-is-input", "bvh-is-out", "footfall-is-out", "footfall-is-bvh",
                 "bvh-missing-folder", "footfall-missing-folder", "out-missing-folder", "out-symlink-to-input",
                 "out-hardlink-to-input", "out-is-folder", "out-through-dotdot", "out-is-keys", "bvh-is-keys",
                 "out-under-a-file", "sheet-is-input", "sheet-is-footfall", "sheet-missing-folder"]


@pytest.mark.parametrize("name", ANIMATE_CASES)
def test_animate_refuses_bad_output_paths_before_any_work(hq, name):
    args, match = _animate_case(hq, name)
    hq.run(*args, match=match)


def test_animate_terrain_is_not_an_output(hq):
    import numpy as np

    rig = hq.copy(hq.rigged, "in.glb")
    ter = hq.tmp / "t.npz"
    np.savez(ter, x=np.linspace(-5, 5, 8), z=np.linspace(-5, 5, 8), heights=np.zeros((8, 8)))
    hq.run("animate", rig, "--terrain", ter, "-o", ter, match="also an input")


@pytest.mark.parametrize("layout", ["mesh", "symlink", "missing-folder", "suffix", "folder"])
def test_rig_refuses_bad_output_paths(hq, layout):
    mesh = hq.copy(HUSKY, "m.glb")
    (hq.tmp / "ln.glb").symlink_to(mesh)
    (hq.tmp / "d.glb").mkdir()
    out, match = {"mesh": (mesh, "also an input"), "symlink": (hq.tmp / "ln.glb", "also an input"),
                  "missing-folder": (hq.tmp / "no" / "o.glb", "does not exist"),
                  "suffix": (hq.tmp / "o.obj", "expected a .glb"), "folder": (hq.tmp / "d.glb", "is a folder")}[layout]
    hq.run("rig", mesh, "-o", out, match=match)


@pytest.mark.parametrize("layout", ["mesh", "landmarks", "truth", "report-is-file", "report-missing-parent",
                                    "suffix", "report-is-input-folder"])
def test_fit_refuses_bad_output_paths(hq, layout):
    mesh = hq.copy(HUSKY, "m.glb")
    marks = hq.file("l.json", json.dumps({"landmarks": {}}))
    t = hq.tmp
    args, match = {
        "mesh": (["-o", mesh], "also an input"),
        "landmarks": (["--truth", marks, "-o", marks], "also an input"),
        "truth": (["--truth", marks, "-o", t / "l.json"], "also an input"),
        "report-is-file": (["-o", t / "p.json", "--report", marks], "not a folder"),
        "report-missing-parent": (["-o", t / "p.json", "--report", t / "a" / "b"], "does not exist"),
        "suffix": (["-o", t / "p.txt"], "expected a .json"),
        "report-is-input-folder": (["-o", t / "p.json", "--report", mesh], "not a folder"),
    }[layout]
    hq.run("fit", mesh, *args, match=match)


@pytest.mark.parametrize("layout", ["params", "missing-folder", "folder", "under-file"])
def test_skeleton_refuses_bad_output_paths(hq, layout):
    from quadrig.cli import main

    p = hq.tmp / "p.json"
    assert main(["fit", str(HUSKY), "-o", str(p)]) == 0
    (hq.tmp / "d").mkdir()
    out, match = {"params": (p, "also an input"), "missing-folder": (hq.tmp / "x" / "s.glb", "does not exist"),
                  "folder": (hq.tmp / "d", "is a folder"), "under-file": (p / "s.glb", "not a folder")}[layout]
    hq.run("skeleton", "--params", p, "-o", out, match=match)


@pytest.mark.parametrize("layout", ["file", "under-file", "missing-parent"])
def test_demo_and_batch_refuse_an_output_folder_that_cannot_be(hq, layout):
    f = hq.file("f", "x")
    out = {"file": f, "under-file": f / "sub", "missing-parent": hq.tmp / "a" / "b"}[layout]
    match = "does not exist" if layout == "missing-parent" else "not a folder"
    hq.run("demo", "--out", out, match=match)
    hq.run("batch", HUSKY, "-o", out, match=match)


def test_an_output_that_is_a_fifo_is_not_replaced(hq):
    """Renaming a temp file onto a FIFO (or, as root, onto /dev/null: not tried here, since the code
    before the check would replace the machine's /dev/null) replaces it with a regular file."""
    import stat

    fifo = hq.tmp / "pipe"
    os.mkfifo(fifo)
    hq.run("skeleton", "-o", fifo, match="not a regular file")
    assert stat.S_ISFIFO(os.stat(fifo).st_mode)


# -- all or nothing --------------------------------------------------------------------------
def test_fit_writes_nothing_when_the_report_fails_after_the_params(hq):
    """The params file is staged first; a report image that cannot be written leaves neither."""
    rep = hq.tmp / "rep"
    (rep / "m.fit.png").mkdir(parents=True)
    mesh = hq.copy(HUSKY, "m.glb")
    hq.run("fit", mesh, "-o", hq.tmp / "p.json", "--report", rep, match="m.fit.png")
    assert not (hq.tmp / "p.json").exists()


def test_animate_writes_nothing_when_a_late_output_breaks(hq, monkeypatch):
    """A bug while drawing the footfall diagram (the last output): no GLB, no BVH, one line and a log."""
    def broken(*a, **k):
        raise RuntimeError("drawing failed")

    monkeypatch.setattr("quadrig.anim.metrics.footfall_diagram", broken)  # animate_cmd imports it when it runs
    monkeypatch.setenv("QUADRIG_LOG_DIR", str(hq.tmp.parent / f"{hq.tmp.name}-logs"))
    rig = hq.copy(hq.rigged, "in.glb")
    hq.run("animate", rig, "-o", hq.tmp / "o.glb", "--bvh", hq.tmp / "o.bvh", "--footfall", hq.tmp / "f.png",
           "--duration", "1", code=3, match=r"internal error: RuntimeError: drawing failed; traceback in .*\.log")
    logs = list((hq.tmp.parent / f"{hq.tmp.name}-logs").glob("*.log"))
    assert len(logs) == 1 and "Traceback" in logs[0].read_text() and "drawing failed" in logs[0].read_text()


def test_animate_writes_every_output_together(hq):
    rig = hq.copy(hq.rigged, "in.glb")
    outs = [hq.tmp / "o.glb", hq.tmp / "o.bvh", hq.tmp / "f.png"]
    hq.run("animate", rig, "-o", outs[0], "--bvh", outs[1], "--footfall", outs[2], "--duration", "1", code=0)
    assert all(p.stat().st_size > 0 for p in outs)
    assert sorted(p.name for p in hq.tmp.iterdir()) == ["f.png", "in.glb", "o.bvh", "o.glb"]


def test_fit_report_folder_is_made_and_filled(hq):
    mesh = hq.copy(HUSKY, "m.glb")
    hq.run("fit", mesh, "-o", hq.tmp / "p.json", "--report", hq.tmp / "rep", code=0)
    assert sorted(p.name for p in (hq.tmp / "rep").iterdir()) == ["m.fit.png", "m.fit.txt"]


def test_an_existing_output_is_replaced_whole(hq):
    out = hq.file("s.glb", b"old contents")
    hq.run("skeleton", "-o", out, code=0)
    assert out.read_bytes()[:4] == b"glTF"


def test_a_long_output_name_that_the_file_system_allows(hq):
    out = hq.tmp / ("s" * 250 + ".glb")
    hq.run("skeleton", "-o", out, code=0)
    assert out.read_bytes()[:4] == b"glTF"


def test_an_output_name_the_file_system_refuses(hq):
    hq.run("skeleton", "-o", hq.tmp / ("s" * 300 + ".glb"), match="too long")


def test_unicode_and_spaces_in_paths(hq):
    out = hq.tmp / "dossier é" / "squelette ü.glb"
    out.parent.mkdir()
    hq.run("skeleton", "-o", out, code=0)
    assert out.read_bytes()[:4] == b"glTF"


# -- temporary files of ours -------------------------------------------------------------------
def _host() -> str:
    return re.sub(r"[^A-Za-z0-9_]", "_", socket.gethostname())[:40] or "host"


def _dead_pid() -> int:
    pid = 4_000_000
    while True:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return pid
        except OSError:
            pass
        pid += 1


def test_stale_temp_files_of_dead_processes_are_removed(hq):
    stale = hq.file(f".s.glb.quadrig-{_host()}-{_dead_pid()}-abc123.tmp", b"half a file")
    hq.run("skeleton", "-o", hq.tmp / "s.glb", code=0)
    assert not stale.exists()


@pytest.mark.parametrize("who", ["live-process", "other-host", "not-ours"])
def test_temp_files_that_may_still_be_in_use_are_kept(hq, who):
    name = {"live-process": f".s.glb.quadrig-{_host()}-1-abc.tmp",
            "other-host": f".s.glb.quadrig-otherhost-{_dead_pid()}-abc.tmp",
            "not-ours": ".s.glb.abc.tmp"}[who]
    keep = hq.file(name, b"busy")
    hq.run("skeleton", "-o", hq.tmp / "s.glb", code=0, watch=[])
    assert keep.read_bytes() == b"busy"
