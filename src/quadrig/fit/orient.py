"""Orientation detection: which file axis is up (the side the feet stand on) and which is forward.

quadrig's canonical frame is glTF's: +Y up, +Z forward (the head end), +X the
animal's left, floor y = 0. Files come in any axis-aligned orientation (the cat and
koala files run along X or sit below y = 0), so `detect_orientation` picks, among
the six signed file axes:

- **up**: the down side is the one the animal stands on. Its lowest slab (4 % of the
  extent) holds several separate contact patches (paws) whose convex hull covers a
  large share of the footprint, and little of the surface lies near that floor
  (legs are thin). Score = support ratio × min(patches, 4)/4 × (1 − ½ · low-fraction).
- **forward**: the body runs along the longer horizontal axis. The head end is the
  end whose surface sits higher on average (the head and neck rise above the legs;
  a tail is thin and carries little surface), unless one end's top is a thin tube
  (a raised tail) and the other's is not: then that end is the back.

Both can be overridden (``up=``, ``forward=``, as ``"+y"``, ``"-x"``, …).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage
from scipy.spatial import ConvexHull, QhullError

from ..geometry import Mesh, parse_axis

__all__ = ["Orientation", "detect_orientation", "surface_samples", "axis_name"]

_AXES = np.eye(3)
_SLAB = 0.04  # contact slab, fraction of the up extent
_LOW = 0.3  # "near the floor" band, fraction of the up extent
_END = 0.25  # end regions, fraction of the body length
_THIN_TOP = 0.12  # a top narrower than this fraction of the height is a tail


def axis_name(v) -> str:
    """``"+y"`` for (0, 1, 0) and so on (the nearest signed axis)."""
    v = np.asarray(v, dtype=np.float64)
    i = int(np.argmax(np.abs(v)))
    return ("+" if v[i] > 0 else "-") + "xyz"[i]


@dataclass(frozen=True)
class Orientation:
    """A rigid map between the file frame and quadrig's canonical frame.

    ``p_canonical = R_canon_file @ p_file + t_canon_file``; canonical is +Y up, +Z
    forward, +X the animal's left, floor at y = 0, the bounding box centred on x = z = 0.

    Attributes
    ----------
    up, forward : (3,) float64 unit vectors in the file frame.
    R_canon_file : (3, 3) float64 rotation (det +1), rows = file vectors of canonical X, Y, Z.
    t_canon_file : (3,) float64, mesh units.
    floor : float, the floor level along ``up`` in the file frame (mesh units).
    detected : tuple of str, which of "up", "forward" were detected (not overridden).
    """

    up: np.ndarray
    forward: np.ndarray
    R_canon_file: np.ndarray
    t_canon_file: np.ndarray
    floor: float
    detected: tuple = ("up", "forward")

    @property
    def R_file_canon(self) -> np.ndarray:
        return self.R_canon_file.T

    @property
    def t_file_canon(self) -> np.ndarray:
        return -self.R_canon_file.T @ self.t_canon_file

    def to_canonical(self, points) -> np.ndarray:
        """(N, 3) or (3,) file-frame points → canonical frame."""
        p = np.asarray(points, dtype=np.float64)
        return p @ self.R_canon_file.T + self.t_canon_file

    def to_file(self, points) -> np.ndarray:
        """(N, 3) or (3,) canonical points → file frame."""
        p = np.asarray(points, dtype=np.float64)
        return (p - self.t_canon_file) @ self.R_canon_file

    def describe(self) -> str:
        return f"up {axis_name(self.up)}, forward {axis_name(self.forward)}"


def surface_samples(vertices: np.ndarray, faces: np.ndarray, n: int = 6000, seed: int = 0,
                    with_faces: bool = False):
    """Points spread uniformly by area over the triangles (deterministic for a seed).

    Returns
    -------
    (n, 3) float64 points; with ``with_faces``, also the (n,) face index and the (n, 3)
    barycentric coordinates of each point.
    """
    T = vertices[faces]
    area = np.linalg.norm(np.cross(T[:, 1] - T[:, 0], T[:, 2] - T[:, 0]), axis=1)
    total = area.sum()
    if not total > 0:
        raise ValueError("mesh: every triangle has zero area; cannot sample its surface")
    rng = np.random.default_rng(seed)
    fi = rng.choice(len(faces), n, p=area / total)
    u = rng.random((n, 2))
    flip = u.sum(axis=1) > 1
    u[flip] = 1 - u[flip]
    bary = np.column_stack([1 - u.sum(axis=1), u])
    P = np.einsum("nk,nkd->nd", bary, T[fi])
    return (P, fi, bary) if with_faces else P


def _hull_area(Q: np.ndarray) -> float:
    if len(Q) < 3:
        return 0.0
    try:
        return float(ConvexHull(Q).volume)
    except QhullError:  # collinear contact points
        return 0.0


def _up_score(P: np.ndarray, up: np.ndarray) -> float:
    h = P @ up
    h = h - h.min()
    ext = h.max()
    others = [a for a in _AXES if abs(a @ up) < 0.5]
    Q = P @ np.array(others).T
    full = _hull_area(Q)
    slab = Q[h < _SLAB * ext]
    support = _hull_area(slab) / full if full > 0 else 0.0
    g = 32  # separate contact patches on a coarse occupancy grid
    lo = Q.min(axis=0)
    cell = max(float((Q.max(axis=0) - lo).max()) / g, 1e-300)
    grid = np.zeros((g + 3, g + 3), dtype=bool)
    ij = np.clip(((slab - lo) / cell).astype(int) + 1, 0, g + 2)
    grid[ij[:, 0], ij[:, 1]] = True
    _, patches = ndimage.label(ndimage.binary_dilation(grid))
    low = float((h < _LOW * ext).mean())
    return support * min(patches, 4) / 4.0 * (1.0 - 0.5 * low)


def _thin_top(P: np.ndarray, sel: np.ndarray, y: np.ndarray, H: float, lat: np.ndarray, ax: np.ndarray) -> bool:
    """Is the top of this end region a thin tube (a tail), judged on its 3 highest slabs?"""
    widths = []
    for b in range(10):
        s = sel & (y > (0.5 + 0.05 * b) * H) & (y <= (0.55 + 0.05 * b) * H)
        if s.sum() >= 5:
            widths.append(max(np.ptp(P[s] @ lat), np.ptp(P[s] @ ax)) / H)
    return len(widths) >= 3 and float(np.mean(widths[-3:])) < _THIN_TOP


def _forward_sign(P: np.ndarray, up: np.ndarray, axis: np.ndarray) -> float:
    """+1 if the head is at the +axis end, −1 otherwise."""
    y = P @ up
    y = y - y.min()
    H = y.max()
    s = P @ axis
    t = (s - s.min()) / max(np.ptp(s), 1e-300)
    lat = np.cross(up, axis)
    back, front = t < _END, t > 1 - _END
    thin_b, thin_f = _thin_top(P, back, y, H, lat, axis), _thin_top(P, front, y, H, lat, axis)
    if thin_b != thin_f:
        return 1.0 if thin_b else -1.0
    return 1.0 if y[front].mean() >= y[back].mean() else -1.0


def detect_orientation(mesh: Mesh, up=None, forward=None, samples: int = 6000) -> Orientation:
    """Detect (or take) the up and forward axes of ``mesh`` and the floor level.

    Parameters
    ----------
    mesh : Mesh in its file frame.
    up, forward : optional overrides (``"+y"``, ``"-x"``, …); default to ``mesh.up`` /
        ``mesh.forward`` and else are detected among the six signed file axes.
    samples : int, surface samples used by the detection.

    Returns
    -------
    Orientation mapping the file frame to the canonical frame (+Y up, +Z forward, floor y = 0).

    Raises
    ------
    ValueError when ``up`` and ``forward`` are given along the same axis.
    """
    if not isinstance(mesh, Mesh):
        raise TypeError(f"mesh: expected a quadrig Mesh (load_mesh), got {type(mesh).__name__}")
    u = parse_axis(up if up is not None else mesh.up, "up")
    f = parse_axis(forward if forward is not None else mesh.forward, "forward")
    if u is not None and f is not None and abs(u @ f) > 0.5:
        raise ValueError(f"up, forward: expected two different axes, got up={axis_name(u)} and forward={axis_name(f)}")
    w = mesh.welded()
    P = surface_samples(w.vertices, w.faces, samples)
    detected = []
    if u is None:
        detected.append("up")
        cands = [s * a for a in _AXES for s in (1.0, -1.0) if f is None or abs(a @ f) < 0.5]
        u = max(cands, key=lambda c: _up_score(P, c))
    if f is None:
        detected.append("forward")
        horiz = [a for a in _AXES if abs(a @ u) < 0.5]
        axis = max(horiz, key=lambda a: np.ptp(P @ a))
        f = _forward_sign(P, u, axis) * axis
    left = np.cross(u, f)
    R = np.stack([left, u, f])
    V = w.vertices @ R.T
    lo, hi = V.min(axis=0), V.max(axis=0)
    t = np.array([-(lo[0] + hi[0]) / 2, -lo[1], -(lo[2] + hi[2]) / 2])
    floor = float((w.vertices @ u).min())
    return Orientation(u.copy(), f.copy(), R, t, floor, tuple(detected))
