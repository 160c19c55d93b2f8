"""Gaits against real dog motion (issue 13), on the shared models: strides from speed, suspension,
one gathered flight, head bob phase, a moving tail, seeded variation, the contact sheet."""

from __future__ import annotations

import functools
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from quadrig import reference_skeleton
from quadrig.anim.gait import GAITS, G, gait_params, generate_gait, hip_height
from quadrig.anim.metrics import motion_metrics
from quadrig.anim.motion_stats import STAT_NAMES, motion_stats

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import bench_motion  # noqa: E402

SK = reference_skeleton()


@functools.lru_cache(maxsize=None)
def _model(key: str):
    return bench_motion.load_model(key)


@functools.lru_cache(maxsize=None)
def _clip(key: str, gait: str, fr: float, strides: float = 6.0, seed: int = 0):
    sk = _model(key)
    v = math.sqrt(fr * G * hip_height(sk))
    return generate_gait(sk, gait, v, strides / gait_params(sk, gait, v).frequency, seed=seed)


@pytest.mark.parametrize("key", ["husky", "fox", "pug"])
def test_the_real_dogs_statistics_on_the_shared_models(models_dir, key):
    """Issue 13's acceptance: ≥ 80 % of the cells inside the real dog's spread, all within ±50 % of its median."""
    sk = _model(key)
    inside = near = n = 0
    for gait, fr in bench_motion.FROUDE.items():
        values = motion_stats(_clip(key, gait, fr).clip, sk).values
        for name in STAT_NAMES:
            m, lo, hi = bench_motion.spread(name, bench_motion.REAL[gait][name])
            inside += lo <= values[name] <= hi
            near += abs(values[name] - m) <= 0.5 * abs(m)
            n += 1
    assert inside >= 0.8 * n, (key, inside, n)
    assert near == n, (key, near, n)


@pytest.mark.parametrize("key", ["husky", "fox", "pug"])
def test_strides_grow_with_speed_within_a_gait(models_dir, key):
    """A faster trot has longer strides, not only quicker ones (measured on the clip's footholds)."""
    sk = _model(key)
    h = hip_height(sk)
    for gait in ("walk", "trot", "rotary_gallop"):
        lo, hi = GAITS[gait].froude_range
        ps = [gait_params(sk, gait, math.sqrt(fr * G * h)) for fr in np.geomspace(lo, min(hi, 4.0), 4)]
        assert np.all(np.diff([p.stride for p in ps]) > 0) and np.all(np.diff([p.frequency for p in ps]) > 0)
    slow = motion_stats(_clip(key, "trot", 0.6).clip, sk).values["stride"]
    fast = motion_stats(_clip(key, "trot", 1.0).clip, sk).values["stride"]
    assert fast > slow * 1.1


def _flights(contact: np.ndarray) -> list[tuple[int, int]]:
    """(start, end) frame spans with no paw on the ground."""
    air = (~contact.any(axis=1)).astype(int)
    edges = np.flatnonzero(np.diff(np.concatenate([[0], air, [0]])))
    return list(zip(edges[::2], edges[1::2]))


def test_the_trot_has_suspension(models_dir):
    sk = _model("husky")
    res = _clip("husky", "trot", 1.0)
    m = motion_metrics(res.clip, sk)
    spans = [s for s in _flights(m.contact) if s[0] > 0 and s[1] < m.contact.shape[0]]
    f = res.frequency.mean()
    # Two suspensions per stride (one after each diagonal pair), each a few hundredths of the stride.
    assert len(spans) >= 2 * (res.times[-1] * f) - 3
    assert all((b - a) / 60.0 * f >= 0.04 for a, b in spans)


def test_the_rotary_gallop_has_one_gathered_flight_after_the_fore_pair(models_dir):
    sk = _model("husky")
    res = _clip("husky", "rotary_gallop", 2.4)
    m = motion_metrics(res.clip, sk)
    f = res.frequency.mean()
    spans = [s for s in _flights(m.contact) if s[0] > 0 and s[1] < m.contact.shape[0]]
    long = [s for s in spans if (s[1] - s[0]) / 60.0 * f >= 0.1]
    assert len(long) >= res.times[-1] * f - 2  # about one per stride
    for a, _ in long:  # each begins as a fore paw lifts off (the other fore is already up)
        assert m.contact[a - 1, [1, 3]].any() and not m.contact[a - 1, [0, 2]].any()


@pytest.mark.parametrize("gait,fr", [("walk", 0.22), ("trot", 1.0), ("rotary_gallop", 2.4)])
def test_head_is_lowest_a_set_time_after_the_fore_touchdowns(models_dir, gait, fr):
    sk = _model("husky")
    stats = motion_stats(_clip("husky", gait, fr).clip, sk)
    assert stats.values["head_low_after_fore"] == pytest.approx(GAITS[gait].head_lag, abs=0.05)
    assert stats.values["head_bob"] > 0.5 * GAITS[gait].head_bob


@pytest.mark.parametrize("key", ["husky", "fox", "pug"])
def test_the_tail_swings_for_any_tail_length(models_dir, key):
    sk = _model(key)
    clip = _clip(key, "walk", 0.22).clip
    stats = motion_stats(clip, sk)
    assert stats.values["tail_lateral"] > 40 and stats.values["tail_vertical"] > 15
    # The tip lags the base: its sideways swing peaks later in the stride.
    from quadrig.anim.pose import poses_world

    P = poses_world(sk, clip.sample(sk))[1]
    base, mid = sk.index("tail_1"), sk.index("tail_3")
    xb = P[:, base, 0] - P[:, sk.index("pelvis"), 0]
    xm = P[:, mid, 0] - P[:, sk.index("pelvis"), 0]
    per = int(round(60.0 / _clip(key, "walk", 0.22).frequency.mean()))  # frames per stride
    c = np.correlate(xm - xm.mean(), xb - xb.mean(), mode="full")[xb.size - 1 - per // 2: xb.size + per // 2]
    lag = (np.argmax(c) - per // 2) / per
    assert -0.05 <= lag <= 0.25, lag


def test_seeded_left_right_variation_is_reproducible():
    a = generate_gait(SK, "trot", 1.5, 1.0, seed=3)
    b = generate_gait(SK, "trot", 1.5, 1.0, seed=3)
    c = generate_gait(SK, "trot", 1.5, 1.0, seed=4)
    for x, y in zip(a.clip.tracks, b.clip.tracks):
        np.testing.assert_array_equal(x.values, y.values)
    assert any(not np.array_equal(x.values, y.values) for x, y in zip(a.clip.tracks, c.clip.tracks))
    want = np.array(GAITS["trot"].offsets)
    for r in (a, c):
        err = (r.offsets[0] - want + 0.5) % 1.0 - 0.5
        assert np.abs(err).max() <= 0.005 and r.offsets[0, 0] == 0.0
        assert not np.allclose(err, 0.0)  # left and right are not mirror-perfect
    with pytest.raises(TypeError, match="seed"):
        generate_gait(SK, "trot", 1.5, 1.0, seed=1.5)


def test_a_speed_ramp_blends_the_stride_without_a_pop():
    h = hip_height(SK)
    v0, v1 = math.sqrt(0.6 * G * h), math.sqrt(1.4 * G * h)
    res = generate_gait(SK, "trot", [(0.0, v0), (1.0, v0), (1.6, v1), (3.0, v1)], 3.0)
    step = np.abs(np.diff(res.frequency)).max()
    assert step < 0.05 * res.frequency.max()  # the frequency changes over many frames
    root = res.clip.sample(SK).translations[:, 0]
    v = np.diff(root[:, 2]) * 60.0
    assert np.abs(np.diff(v)).max() < 0.05 * v1  # no jump in the body's speed


def test_motion_stats_need_whole_strides():
    res = generate_gait(SK, "walk", 0.6, 0.3)
    with pytest.raises(ValueError, match="strides"):
        motion_stats(res.clip, SK)
    with pytest.raises(TypeError, match="clip"):
        motion_stats(res, SK)


def test_cli_contact_sheet(husky_rig, tmp_path):
    from PIL import Image

    from quadrig.cli import main

    out, sheet = tmp_path / "trot.glb", tmp_path / "trot.png"
    assert main(["animate", str(husky_rig), "--gait", "trot", "--speed", "3.9", "--duration", "4", "-o", str(out),
                 "--sheet", str(sheet)]) == 0
    img = np.asarray(Image.open(sheet).convert("L"))
    assert img.shape[1] == 4 * 360 and img.shape[0] > 2 * 260
    panels = [img[28 + r * 260: 28 + (r + 1) * 260, c * 360:(c + 1) * 360] for r in range(2) for c in range(4)]
    assert all((p < 200).mean() > 0.05 for p in panels)  # every panel shows the shaded animal
    assert any(not np.array_equal(panels[0], p) for p in panels[1:])


def test_a_clip_of_one_stride_has_a_contact_sheet(tmp_path):
    from quadrig.anim.metrics import contact_events
    from quadrig.anim.pose import poses_world
    from quadrig.anim.sheet import contact_sheet, cycle_time, stride_times
    from quadrig.ik.leg import leg_chains

    res = generate_gait(SK, "walk", 0.6, 1.2, in_place=True)  # about one stride: one left-hind touchdown
    clip = res.clip
    ch = leg_chains(SK)[0]
    times = clip.times()
    _, P = poses_world(SK, clip.sample(SK, times))
    _, td, _ = contact_events(P[:, ch.joints[3], 1], times, 1e-3 * 0.025 * ch.length)
    assert clip.loop and td.size == 1
    ts = stride_times(clip, SK, 8)
    # The cycle is the stride: it starts at the touchdown and wraps past the clip's end.
    assert ts[0] == pytest.approx(td[0]) and np.allclose(np.diff(ts), clip.duration / 8)
    assert cycle_time(clip, ts).max() < clip.duration and (ts > clip.duration).any()
    contact_sheet(clip, SK, tmp_path / "one.png")
    root = generate_gait(SK, "walk", 0.6, 1.2).clip  # root motion: the phases span the clip
    assert np.allclose(stride_times(root, SK, 4), root.duration * np.arange(4) / 4)


def test_cli_sheet_of_a_short_walk(husky_rig, tmp_path):
    from quadrig.cli import main

    for extra in ([], ["--in-place"]):
        sheet = tmp_path / f"walk{len(extra)}.png"
        assert main(["animate", str(husky_rig), "--gait", "walk", "--duration", "2", "-o", str(tmp_path / "w.glb"),
                     "--sheet", str(sheet), *extra]) == 0
        assert sheet.stat().st_size > 0
