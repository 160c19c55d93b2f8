"""Signals and real processes: SIGTERM/SIGINT mid-write, SIGKILL's leftovers, the real stderr, a memory cap."""

from __future__ import annotations

import signal
import time

import pytest

from .conftest import popen_capped, run_capped


def _kill_when_writing(tmp, proc, sig, timeout=90.0):
    """Send ``sig`` to ``proc`` as soon as a file appears in ``tmp/out`` (its first staged output).

    Returns (returncode, stderr); returncode 0 means it finished before the signal came.
    """
    out = tmp / "out"
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout and proc.poll() is None:
        if any(out.iterdir()):
            break
        time.sleep(0.002)
    proc.send_signal(sig)
    stdout, stderr = proc.communicate(timeout=60)
    return proc.returncode, stderr


def _animate(rigged, tmp, seconds=20):
    (tmp / "out").mkdir(exist_ok=True)
    o = tmp / "out"
    return ["animate", rigged, "-o", o / "a.glb", "--bvh", o / "a.bvh", "--footfall", o / "f.png",
            "--duration", str(seconds)]


OUTPUTS = ["a.bvh", "a.glb", "f.png"]


@pytest.mark.parametrize("sig, code, word", [(signal.SIGTERM, 143, "terminated"), (signal.SIGINT, 130, "interrupted")],
                         ids=["sigterm", "sigint"])
def test_a_signal_mid_write_leaves_no_output_and_no_temp_file(tmp_path, rigged_husky, sig, code, word):
    """Longer clips (a longer write) until the signal lands before the end; every try leaves all or nothing."""
    before = rigged_husky.read_bytes()
    for seconds in (20, 80, 240):
        for p in (tmp_path / "out").glob("*"):
            p.unlink()
        proc = popen_capped(_animate(rigged_husky, tmp_path, seconds))
        rc, err = _kill_when_writing(tmp_path, proc, sig)
        left = sorted(p.name for p in (tmp_path / "out").iterdir())
        assert left in ([], OUTPUTS), left  # never some outputs, never a temp file
        if rc == 0:
            continue  # it finished before the signal: try a longer write
        assert rc == code, err
        assert err.strip().splitlines() == [f"quadrig animate: {word}"], err
        if left == []:
            break
    else:
        pytest.fail("no signal landed while the outputs were being written")
    assert rigged_husky.read_bytes() == before


def test_sigterm_before_any_write(tmp_path, rigged_husky):
    proc = popen_capped(_animate(rigged_husky, tmp_path, 500))
    time.sleep(2.5)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode in (143, -signal.SIGTERM) and "Traceback" not in err, err  # -15: still importing
    assert list((tmp_path / "out").iterdir()) == []


def test_sigkill_leftovers_are_removed_by_the_next_run(tmp_path, rigged_husky):
    for seconds in (80, 240, 600):  # longer writes until the kill lands before the commit
        for p in (tmp_path / "out").glob("*"):
            p.unlink()
        args = _animate(rigged_husky, tmp_path, seconds)
        rc, _ = _kill_when_writing(tmp_path, popen_capped(args), signal.SIGKILL)
        left = [p.name for p in (tmp_path / "out").iterdir()]
        if rc == -9 and left and all(n.startswith(".") and n.endswith(".tmp") for n in left):
            break
    else:
        pytest.fail("the kill never landed while the outputs were staged")
    again = run_capped(args[:-1] + ["2"])
    assert again.returncode == 0, again.stderr
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == OUTPUTS


@pytest.mark.parametrize("text, match", [
    ('{"format_version": 1, "params": {"scale": ' + "9" * 400 + "}}", "too large"),
    ("[" * 100_000 + "]" * 100_000, "nested too deeply|JSON object")], ids=["400-digit-int", "deep-nesting"])
def test_the_real_command_prints_one_line(tmp_path, text, match):
    p = tmp_path / "p.json"
    p.write_text(text)
    r = run_capped(["skeleton", "--params", p, "-o", tmp_path / "s.glb"])
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr, r.stderr
    assert "p.json" in r.stderr
    assert sorted(x.name for x in tmp_path.iterdir()) == ["p.json"]


@pytest.mark.parametrize("args", [["--speed", "1e9"], ["--duration", "1e6"]], ids=["speed-1e9", "duration-1e6"])
def test_size_guard_under_a_2gb_cap(tmp_path, rigged_husky, args):
    """Before the guard these grew to 12 GB (speed) and asked for 3.6 GiB (duration)."""
    r = run_capped(["animate", rigged_husky, "-o", tmp_path / "o.glb", *args], cap_bytes=2 << 30, timeout=60)
    assert r.returncode in (0, 2) and len(r.stderr.strip().splitlines()) <= 1, r.stderr
    if r.returncode == 2:
        assert "--max-" in r.stderr and not list(tmp_path.iterdir())
