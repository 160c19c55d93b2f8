"""The machinery under the suite, called directly: the output plan, the size guard, the GLB container check."""

from __future__ import annotations

import math
import struct

import pytest

from .conftest import HUSKY


# -- quadrig.limits ------------------------------------------------------------------------------------
@pytest.mark.parametrize("count", [math.nan, math.inf, -math.inf, 36_001, 1e300, "many", None],
                         ids=["nan", "inf", "-inf", "one-over", "1e300", "text", "none"])
def test_limit_check_refuses_what_is_not_a_size_within_the_limit(count):
    from quadrig.limits import SizeLimitError, check

    with pytest.raises(SizeLimitError, match=r"clip: .* above the limit of 36,000 frames \(raise it with --max-frames\)"):
        check("frames", count, "clip")


def test_limit_check_passes_and_raised_limits_nest():
    from quadrig.limits import check, current, raised

    assert check("frames", 36_000.0, "clip") == 36_000
    with raised(frames=10):
        assert current().frames == 10
        with raised(samples=5):
            assert (current().frames, current().samples) == (10, 5)
    assert current().frames == 36_000


@pytest.mark.parametrize("kw, match", [({"pixels": 3}, "unknown limit"), ({"frames": 0}, "--max-frames"),
                                       ({"frames": 2.5}, "--max-frames"), ({"samples": True}, "--max-samples")],
                         ids=["unknown", "zero", "float", "bool"])
def test_raised_checks_its_arguments(kw, match):
    from quadrig.limits import raised

    with pytest.raises(ValueError, match=match):
        with raised(**kw):
            pass


# -- quadrig.files.atomic.OutputPlan ------------------------------------------------------------------------
def test_plan_commits_every_output_together(tmp_path):
    from quadrig.files.atomic import OutputPlan, atomic_write_text

    with OutputPlan({"-o": tmp_path / "a.txt", "--x": tmp_path / "b.txt"}):
        atomic_write_text(tmp_path / "a.txt", "A")
        assert not (tmp_path / "a.txt").exists()  # staged, not yet in place
        atomic_write_text(tmp_path / "b.txt", "B")
    assert (tmp_path / "a.txt").read_text() + (tmp_path / "b.txt").read_text() == "AB"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt", "b.txt"]


def test_plan_discards_everything_on_an_error(tmp_path):
    from quadrig.files.atomic import OutputPlan, atomic_write_text

    (tmp_path / "a.txt").write_text("old")
    with pytest.raises(RuntimeError):
        with OutputPlan({"-o": tmp_path / "a.txt"}, dirs={"--report": tmp_path / "rep"}):
            atomic_write_text(tmp_path / "a.txt", "new")
            atomic_write_text(tmp_path / "rep" / "r.txt", "report")
            raise RuntimeError("late failure")
    assert (tmp_path / "a.txt").read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt"]  # the report folder it made is gone too


def test_nested_plans_commit_with_the_outer_one_and_can_read_their_staged_files(tmp_path):
    from quadrig.files.atomic import OutputPlan, atomic_write_text, staged_path

    with OutputPlan({"-o": tmp_path / "outer.txt"}, {"in": HUSKY}):
        with OutputPlan({"inner": tmp_path / "inner.txt"}):
            atomic_write_text(tmp_path / "inner.txt", "I")
        assert not (tmp_path / "inner.txt").exists()
        assert staged_path(tmp_path / "inner.txt").read_text() == "I"
        with pytest.raises(ValueError, match="also an input"):  # the outer plan's inputs hold inside
            OutputPlan({"x": HUSKY}).__enter__()
    assert (tmp_path / "inner.txt").read_text() == "I"


def test_a_plan_refuses_the_same_output_written_twice(tmp_path):
    from quadrig.files.atomic import OutputPlan, atomic_write_text

    (tmp_path / "sub").mkdir()
    with pytest.raises(ValueError, match="written twice"):
        with OutputPlan():
            atomic_write_text(tmp_path / "a.txt", "1")
            atomic_write_text(tmp_path / "sub" / ".." / "a.txt", "2")
    assert not (tmp_path / "a.txt").exists()


def test_atomic_write_outside_a_plan_refuses_its_inputs(tmp_path):
    from quadrig.files.atomic import atomic_write_bytes

    f = tmp_path / "in.bin"
    f.write_bytes(b"keep")
    with pytest.raises(ValueError, match="also an input"):
        atomic_write_bytes(f, b"lost", inputs=[f])
    assert f.read_bytes() == b"keep" and [p.name for p in tmp_path.iterdir()] == ["in.bin"]


# -- io.gltf_read.check_glb ----------------------------------------------------------------------------------
def _patched(offset, value) -> bytes:
    b = bytearray(HUSKY.read_bytes())
    struct.pack_into("<I", b, offset, value)
    return bytes(b)


@pytest.mark.parametrize("data, code", [
    (b"glTF", "GLB_LENGTH_TOO_SMALL"), (b"JSON" + HUSKY.read_bytes()[4:], "GLB_INVALID_MAGIC"),
    (_patched(4, 1), "GLB_INVALID_VERSION"), (_patched(8, 12), "GLB_LENGTH_MISMATCH"),
    (HUSKY.read_bytes() + b"\0\0\0\0", "GLB_LENGTH_MISMATCH"), (_patched(12, 2), "GLB_CHUNK_LENGTH_UNALIGNED"),
    (_patched(12, 2 ** 31), "GLB_CHUNK_TOO_BIG"), (_patched(16, 0x004E4942), "GLB_UNEXPECTED_FIRST_CHUNK")],
    ids=["short", "magic", "version", "length-small", "length-trailing", "unaligned", "too-big", "bin-first"])
def test_check_glb_gives_the_validators_issue_code(tmp_path, data, code):
    from quadrig.io.gltf_read import check_glb

    p = tmp_path / "m.glb"
    p.write_bytes(data)
    with pytest.raises(ValueError, match=f"m.glb.*{code}"):
        check_glb(p)


def test_check_glb_accepts_every_shared_glb(models_dir):
    from quadrig.io.gltf_read import check_glb

    files = sorted(models_dir.glob("*/*.glb")) + [HUSKY]
    for f in files:
        check_glb(f)
    assert len(files) > 10


def test_batch_inputs_skip_the_output_folder(tmp_path):
    from quadrig.cli.batch_cmd import expand_inputs

    (tmp_path / "out" / "Husky").mkdir(parents=True)
    (tmp_path / "a.obj").write_text("v 0 0 0\n")
    (tmp_path / "out" / "Husky" / "Husky.rigged.glb").write_bytes(b"glTF")
    assert expand_inputs([str(tmp_path)], skip_under=tmp_path / "out") == [str(tmp_path / "a.obj")]
