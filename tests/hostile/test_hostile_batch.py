"""Hostile batches: resume keyed on content and options, corrupt finished-markers, bad input lists."""

from __future__ import annotations

import json
import shutil

import pytest

from .conftest import HUSKY

OPTIONS = {"gaits": (), "report": False}


@pytest.fixture(scope="module")
def ray_session():
    """One local Ray for the module (run_batch reuses a running Ray instead of starting its own)."""
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=1, include_dashboard=False, log_to_driver=False, configure_logging=False)
    yield ray
    ray.shutdown()


def _statuses(res):
    return [i.status for i in res.items]


def _write_obj(path, V, F):
    lines = [f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in V] + [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in F]
    path.write_text("\n".join(lines) + "\n")


def test_resume_is_keyed_on_content_and_options_not_the_folder_name(tmp_path, ray_session):
    from quadrig.batch import run_batch
    from quadrig.io.mesh import load_mesh

    m = load_mesh(HUSKY)
    src = tmp_path / "in" / "dog.obj"
    src.parent.mkdir()
    _write_obj(src, m.vertices, m.faces)
    out = tmp_path / "out"
    assert _statuses(run_batch([src], out, options=OPTIONS)) == ["ok"]
    assert _statuses(run_batch([src], out, options=OPTIONS)) == ["skipped"]
    # A different mesh under the same name is not "done" (it was skipped before).
    _write_obj(src, m.vertices * 2.0, m.faces)
    assert _statuses(run_batch([src], out, options=OPTIONS)) == ["ok"]
    # The same mesh with other options is not "done" either.
    assert _statuses(run_batch([src], out, options={**OPTIONS, "fps": 24.0})) == ["ok"]
    assert _statuses(run_batch([src], out, options={**OPTIONS, "fps": 24.0})) == ["skipped"]


@pytest.mark.parametrize("marker", ["{not json", "[1, 2]", "[" * 100_000 + "]" * 100_000, ""],
                         ids=["garbage", "list", "deep", "empty"])
def test_a_corrupt_finished_marker_is_named_and_its_item_redone(tmp_path, ray_session, marker):
    from quadrig.batch import run_batch

    src = tmp_path / "Husky.glb"
    shutil.copyfile(HUSKY, src)
    (tmp_path / "out" / "Husky").mkdir(parents=True)
    done = tmp_path / "out" / "Husky" / "done.json"
    done.write_text(marker)
    with pytest.warns(UserWarning, match="done.json"):
        res = run_batch([src], tmp_path / "out", options=OPTIONS)
    assert _statuses(res) == ["ok"]
    assert json.loads(done.read_text())["key"]


def test_batch_cli_reports_a_corrupt_marker_on_one_line_and_carries_on(hq, ray_session):
    src = hq.copy(HUSKY)
    (hq.tmp / "out" / "Husky").mkdir(parents=True)
    (hq.tmp / "out" / "Husky" / "done.json").write_text("{oops")
    from quadrig.cli import main

    hq.capsys.readouterr()
    assert main(["batch", str(src), "-o", str(hq.tmp / "out"), "--gaits", "walk", "--fps", "10"]) == 0
    err = hq.capsys.readouterr().err
    assert "Traceback" not in err
    assert sum("done.json" in line and "unreadable" in line for line in err.splitlines()) == 1, err


@pytest.mark.parametrize("content, match", [(b"\xff\xfe\x00bin", "UTF-8"), (None, "does not exist")],
                         ids=["binary-list", "missing-list"])
def test_bad_input_lists(hq, content, match):
    lst = hq.tmp / "list.txt"
    if content is not None:
        lst.write_bytes(content)
    hq.run("batch", f"@{lst}", "-o", hq.tmp / "out", match=match)


def test_a_folder_without_meshes(hq):
    (hq.tmp / "empty").mkdir()
    hq.run("batch", hq.tmp / "empty", "-o", hq.tmp / "out", match="no mesh files")
