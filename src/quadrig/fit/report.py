"""Fit reports: a Table-1-like text table and three orthographic views drawn with Pillow.

Views are drawn in quadrig's canonical frame (side: +Z right, +Y up; front: +X
right, +Y up; top: +X right, +Z up) so every animal reads the same way, whatever
its file's axes. Mesh triangles are flat-shaded back to front (painter's
algorithm); the fitted skeleton's bones are red, its joints blue, targets green.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from ..files.atomic import atomic_write_bytes, atomic_write_text
from .errors import joint_errors
from .landmarks import FitResult

__all__ = ["truth_table", "render_views", "write_report"]

_VIEWS = (  # title, horizontal axis, vertical axis, depth axis (towards the viewer = larger)
    ("side (+Z right, +Y up)", 2, 1, 0),
    ("front (+X right, +Y up)", 0, 1, 2),
    ("top (+X right, +Z up)", 0, 2, 1),
)
_MAX_FACES = 30000


def truth_table(fit: FitResult, truth: dict, digits: int = 4) -> str:
    """Per-joint ideal, actual and error for the joints in ``truth`` (file frame), with Σe and E."""
    if not isinstance(truth, dict) or not truth:
        raise ValueError("truth: expected a non-empty dict of joint name → (3,) position")
    unknown = [n for n in truth if not fit.skeleton.has(n)]
    if unknown:
        raise ValueError(f"truth: unknown joint name(s) {unknown}")
    actual = {n: fit.skeleton.position(n) for n in truth}
    ideal = {n: np.asarray(v, dtype=np.float64) for n, v in truth.items()}
    return joint_errors(actual, ideal).table(actual=actual, ideal=ideal, digits=digits)


def render_views(mesh, fit: FitResult, size: int = 420, targets: dict | None = None):
    """A PIL image (3·size × size) with three orthographic views of mesh and skeleton.

    Parameters
    ----------
    mesh : Mesh in the file frame. fit : FitResult for it.
    size : int, pixels per view. targets : optional dict name → (3,) file-frame points.
    """
    from PIL import Image, ImageDraw

    o = fit.orientation
    w = mesh.welded()
    V = o.to_canonical(w.vertices)
    F = w.faces
    if len(F) > _MAX_FACES:
        F = F[np.linspace(0, len(F) - 1, _MAX_FACES).astype(int)]
    J = o.to_canonical(fit.skeleton.world_positions())
    parents = fit.skeleton.parents
    T = None if not targets else o.to_canonical(np.array(list(targets.values())))
    img = Image.new("RGB", (3 * size, size + 24), "white")
    draw = ImageDraw.Draw(img)
    tri = V[F]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    normal /= np.linalg.norm(normal, axis=1, keepdims=True) + 1e-300
    for k, (title, ax_h, ax_v, ax_d) in enumerate(_VIEWS):
        pts = np.concatenate([V, J] + ([T] if T is not None else []))
        lo, hi = pts[:, [ax_h, ax_v]].min(axis=0), pts[:, [ax_h, ax_v]].max(axis=0)
        scale = 0.9 * size / max(float((hi - lo).max()), 1e-300)
        off = np.array([k * size + size / 2, 24 + size / 2])
        mid = (lo + hi) / 2

        def px(P, ax_h=ax_h, ax_v=ax_v, scale=scale, off=off, mid=mid):
            q = (P[..., [ax_h, ax_v]] - mid) * scale
            return np.stack([off[0] + q[..., 0], off[1] - q[..., 1]], axis=-1)

        depth = tri[:, :, ax_d].mean(axis=1)
        shade = np.abs(normal[:, ax_d])
        P2 = px(tri)
        for i in np.argsort(depth):
            g = int(150 + 90 * shade[i])
            draw.polygon([tuple(p) for p in P2[i]], fill=(g, g, g))
        Jp = px(J)
        for j, p in enumerate(parents):
            if p >= 0 and parents[p] >= 0:  # the root is a placement joint on the floor, not a bone
                draw.line([tuple(Jp[p]), tuple(Jp[j])], fill=(220, 30, 30), width=2)
        for q in Jp:
            draw.ellipse([q[0] - 3, q[1] - 3, q[0] + 3, q[1] + 3], fill=(30, 60, 220))
        if T is not None:
            for q in px(T):
                draw.rectangle([q[0] - 2, q[1] - 2, q[0] + 2, q[1] + 2], outline=(20, 150, 40))
        draw.text((k * size + 6, 4), title, fill=(0, 0, 0))
    return img


def write_report(directory, mesh, fit: FitResult, truth: dict | None = None, name: str | None = None) -> dict:
    """Write ``<name>.fit.txt`` (the table) and ``<name>.fit.png`` (three views) into ``directory``.

    Returns
    -------
    dict with the paths written ("table", "image").
    """
    d = Path(directory)
    if d.exists() and not d.is_dir():
        raise ValueError(f"report: {str(d)!r} exists and is not a directory")
    d.mkdir(parents=True, exist_ok=True)
    stem = name or (Path(mesh.path).stem if mesh.path else "mesh")
    lines = [f"quadrig fit report: {mesh.path or stem}",
             f"orientation: {fit.orientation.describe()}; fit time {fit.seconds:.3f} s, {fit.iterations} evaluations",
             "", "params:"]
    lines += [f"  {k:<20} {v:.6g}" for k, v in fit.params.to_dict().items()]
    lines += ["", "fit to its targets (file frame):",
              fit.errors.table(actual={n: fit.skeleton.position(n) for n in fit.targets}, ideal=fit.targets, digits=4)]
    if truth:
        lines += ["", "against the truth (ideal = truth, actual = fitted):", truth_table(fit, truth)]
    table = d / f"{stem}.fit.txt"
    image = d / f"{stem}.fit.png"
    atomic_write_text(table, "\n".join(lines) + "\n")
    buf = io.BytesIO()
    render_views(mesh, fit, targets=fit.targets).save(buf, format="PNG")
    atomic_write_bytes(image, buf.getvalue())
    return {"table": str(table), "image": str(image)}
