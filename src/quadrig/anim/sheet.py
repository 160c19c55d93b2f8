"""A side-view contact sheet of one stride: eight phases of a gait clip, for people to look at.

The stride is the whole one nearest the middle of the clip, from a left-hind
touchdown (measured on the clip's paws) to the next; its eight phases are drawn as
panels seen from the animal's left (+X), forward (+Z) to the right, each centred on
the body. A skinned mesh (when given) is filled with flat shading, drawn far faces
first; the skeleton's bones are drawn over it (not the floor-level root's link to the pelvis), planted paws as red dots on the floor
line, and each panel names its phase and the legs on the ground.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..ik.leg import LEGS, leg_chains
from ..files.atomic import atomic_path
from .clip import Clip
from .metrics import contact_events
from .pose import poses_world

__all__ = ["SheetMesh", "contact_sheet", "stride_times", "cycle_time"]


@dataclass(frozen=True, eq=False)
class SheetMesh:
    """A skinned mesh in the clip's frame, for `contact_sheet`.

    Attributes
    ----------
    vertices : (V, 3) float64, bind-pose positions (the clip's frame).
    faces : (F, 3) int64.
    weights : (V, J) float64, skin weights over the skeleton's joints (rows sum to 1).
    inverse_bind : (J, 4, 4) float64, inverse bind matrices of the skeleton's joints (same frame).
    """

    vertices: np.ndarray
    faces: np.ndarray
    weights: np.ndarray
    inverse_bind: np.ndarray


def stride_times(clip: Clip, skeleton, phases: int = 8) -> np.ndarray:
    """``phases`` evenly spaced times (s) over the whole stride nearest the clip's middle.

    A looping clip shorter than two left-hind touchdowns is one whole stride (a cycle
    holds whole strides): its stride starts at its touchdown and wraps past the end
    (sample it with `cycle_time`). Any other clip shorter than a stride gives its
    phases over the whole clip.
    """
    times = clip.times()
    return _stride(clip, skeleton, phases, times, poses_world(skeleton, clip.sample(skeleton, times))[1])[0]


def _stride(clip: Clip, skeleton, phases: int, times: np.ndarray, P: np.ndarray) -> tuple[np.ndarray, bool]:
    """`stride_times` and whether they span a whole stride (not a shorter clip), from the
    clip's key ``times`` and the joints' world positions ``P`` (T, J, 3) at them."""
    ch = leg_chains(skeleton)[0]
    _, td, _ = contact_events(P[:, ch.joints[3], 1], times, 1e-3 * 0.025 * ch.length)
    if td.size >= 2:
        k = int(np.argmin(np.abs(0.5 * (td[:-1] + td[1:]) - 0.5 * times[-1])))
        return td[k] + (td[k + 1] - td[k]) * np.arange(phases) / phases, True
    start = float(td[0]) if td.size and clip.loop else 0.0
    return start + clip.duration * np.arange(phases) / phases, clip.loop


def cycle_time(clip: Clip, t: np.ndarray) -> np.ndarray:
    """Times ``t`` (s) taken into the clip: a looping clip's wrap around its duration."""
    return np.mod(t, clip.duration) if clip.loop and clip.duration > 0 else np.minimum(t, clip.duration)


def contact_sheet(clip: Clip, skeleton, out, *, mesh: SheetMesh | None = None, phases: int = 8,
                  title: str = "", panel: tuple[int, int] = (360, 260)) -> None:
    """Write the contact sheet of ``clip`` on ``skeleton`` (canonical frame: +Y up, +Z forward) to ``out`` (PNG)."""
    from PIL import Image, ImageDraw

    if not isinstance(clip, Clip):
        raise TypeError(f"clip: expected a Clip, got {type(clip).__name__}")
    if not (isinstance(phases, int) and 1 <= phases <= 32):
        raise ValueError(f"phases: expected an integer in [1, 32], got {phases!r}")
    times = clip.times()
    _, P_all = poses_world(skeleton, clip.sample(skeleton, times))
    ts, whole = _stride(clip, skeleton, phases, times, P_all)
    ts = cycle_time(clip, ts)
    R, P = poses_world(skeleton, clip.sample(skeleton, ts))
    chains = leg_chains(skeleton)
    paws = [c.joints[3] for c in chains]
    eps = 1e-3 * 0.025 * np.array([c.length for c in chains])
    # Contact just after each phase's instant (at a touchdown instant the paw is just landing).
    after = np.minimum(ts + 0.5 * float(np.diff(times).mean()), times[-1])
    planted = np.stack([np.interp(after, times, (P_all[:, j, 1] <= e).astype(float)) > 0.5
                        for j, e in zip(paws, eps)], axis=1)
    verts = None
    if mesh is not None:
        T = np.zeros(R.shape[:2] + (4, 4))
        T[..., :3, :3], T[..., :3, 3], T[..., 3, 3] = R, P, 1.0
        S = (T @ mesh.inverse_bind)[..., :3, :].reshape(ts.size, -1, 12)
        blended = np.einsum("vj,tjk->tvk", mesh.weights, S).reshape(ts.size, -1, 3, 4)
        verts = np.einsum("tvij,vj->tvi", blended[..., :3], mesh.vertices) + blended[..., 3]
    rest = skeleton.world_positions()
    length = float(np.ptp(rest[:, 2])) if mesh is None else float(np.ptp(mesh.vertices[:, 2]))
    height = float(max(rest[:, 1].max(), 1e-9) if mesh is None else np.ptp(mesh.vertices[:, 1]))
    pw, ph = panel
    scale = min(0.8 * pw / max(length, 1e-9), 0.7 * ph / max(height, 1e-9))
    cols = min(4, phases)
    rows = -(-phases // cols)
    top = 28 if title else 0
    img = Image.new("RGB", (cols * pw, rows * ph + top), "white")
    d = ImageDraw.Draw(img)
    if title:
        d.text((8, 8), title, fill="black")
    par = skeleton.parents
    light = np.array([0.5, 0.6, 0.3]) / np.linalg.norm([0.5, 0.6, 0.3])
    for k in range(ts.size):
        ox, oy = (k % cols) * pw, top + (k // cols) * ph
        cz = float(P[k, [c.joints[0] for c in chains], 2].mean())
        floor = oy + ph - 24

        def xy(p):
            return ox + pw / 2 + (p[..., 2] - cz) * scale, floor - p[..., 1] * scale

        d.rectangle([ox, oy, ox + pw - 1, oy + ph - 1], outline=(200, 200, 200))
        d.line([ox + 4, floor, ox + pw - 4, floor], fill=(120, 120, 120), width=2)
        if verts is not None:
            V = verts[k]
            tri = V[mesh.faces]
            n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
            n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-30)
            shade = 0.35 + 0.6 * np.abs(n @ light)
            X, Y = xy(V)
            for f in np.argsort(tri[:, :, 0].mean(axis=1)):  # far side (−X) first
                g = int(255 * shade[f] * 0.85)
                d.polygon([(X[i], Y[i]) for i in mesh.faces[f]], fill=(g, int(g * 0.92), int(g * 0.8)))
        X, Y = xy(P[k])
        for j, p in enumerate(par):
            if p >= 0 and par[p] >= 0:  # a floor-level root joint has no bone to its child
                d.line([X[p], Y[p], X[j], Y[j]], fill=(30, 60, 160), width=2)
        for i, j in enumerate(paws):
            if planted[k, i]:
                d.ellipse([X[j] - 4, Y[j] - 4, X[j] + 4, Y[j] + 4], fill=(220, 30, 30))
        legs = " ".join(key if planted[k, i] else key.lower() for i, key in enumerate(LEGS))
        d.text((ox + 6, oy + 4), f"{k}/{ts.size} of the {'stride' if whole else 'clip'}   ground: {legs}", fill="black")
    with atomic_path(out) as tmp:
        img.save(tmp, format="PNG")
