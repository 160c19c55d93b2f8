"""Paths the animal's body root follows on the ground plane: straight, circle, waypoints.

A path is a dense polyline in (x, z) with an arc-length table. `Path.at(s)` gives the
position and heading at arc length ``s`` (skeleton units); beyond its end a path
carries on along its last tangent (a circle keeps turning). Heading ψ is the yaw
about +Y: the direction (sin ψ, 0, cos ψ), so ψ = 0 faces +Z.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["Path", "PathSample", "parse_path"]


@dataclass(frozen=True)
class PathSample:
    """Points on a path.

    Attributes
    ----------
    xz : (N, 2) float64, ground-plane positions (x, z).
    heading : (N,) float64, yaw ψ in radians.
    """

    xz: np.ndarray
    heading: np.ndarray


class Path:
    """A ground-plane path.

    Parameters
    ----------
    points : (N, 2) float64 polyline (x, z), N ≥ 2, dense enough to be smooth.
    periodic : bool, the path repeats after its length (a closed circle).
    kind : str, for messages.
    """

    def __init__(self, points, periodic: bool = False, kind: str = "path") -> None:
        P = np.asarray(points, dtype=np.float64)
        if P.ndim != 2 or P.shape[1] != 2 or P.shape[0] < 2 or not np.isfinite(P).all():
            raise ValueError(f"points: expected a finite (N, 2) polyline with N >= 2, got shape {P.shape}")
        seg = np.linalg.norm(np.diff(P, axis=0), axis=1)
        keep = np.concatenate([[True], seg > 1e-12])
        P = P[keep]
        if P.shape[0] < 2:
            raise ValueError("points: the path has zero length")
        self.points = P
        self.s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(P, axis=0), axis=1))])
        self.length = float(self.s[-1])
        d = np.gradient(P, self.s, axis=0)
        self._heading = np.unwrap(np.arctan2(d[:, 0], d[:, 1]))
        self.periodic = periodic
        self.kind = kind

    @classmethod
    def straight(cls, heading: float = 0.0, start=(0.0, 0.0)) -> "Path":
        """A straight line from ``start`` (x, z) along yaw ``heading`` (radians)."""
        d = np.array([math.sin(heading), math.cos(heading)])
        s = np.asarray(start, dtype=np.float64)
        return cls(np.stack([s, s + d]), kind="straight")

    @classmethod
    def circle(cls, radius: float, left: bool = True, start=(0.0, 0.0), heading: float = 0.0) -> "Path":
        """A circle of ``radius`` (skeleton units, > 0) starting at ``start`` facing ``heading``, turning left or right."""
        r = float(radius)
        if not (math.isfinite(r) and r > 0):
            raise ValueError(f"radius: expected a turning radius > 0, got {radius!r}")
        sign = 1.0 if left else -1.0  # +X is the animal's left: a left turn increases ψ
        a = np.linspace(0.0, 2 * math.pi, 721)
        # Centre on the turning side (left = up × forward = (cos ψ, −sin ψ) in x, z), then sweep.
        fwd = np.array([math.sin(heading), math.cos(heading)])
        side = sign * np.array([fwd[1], -fwd[0]])
        c = np.asarray(start, dtype=np.float64) + r * side
        ang0 = math.atan2(-side[0], -side[1])
        ang = ang0 + sign * a
        pts = c + r * np.stack([np.sin(ang), np.cos(ang)], axis=1)
        return cls(pts, periodic=True, kind=f"circle r={r:g}")

    @classmethod
    def waypoints(cls, points, samples_per_segment: int = 64) -> "Path":
        """A Catmull-Rom (centripetal) curve through the (x, z) ``points`` (at least 2)."""
        W = np.asarray(points, dtype=np.float64)
        if W.ndim != 2 or W.shape[1] != 2 or W.shape[0] < 2:
            raise ValueError(f"waypoints: expected at least 2 (x, z) points, got shape {W.shape}")
        if (np.linalg.norm(np.diff(W, axis=0), axis=1) < 1e-12).any():
            raise ValueError("waypoints: two consecutive waypoints coincide")
        ext = np.vstack([2 * W[0] - W[1], W, 2 * W[-1] - W[-2]])
        out = [W[:1]]
        for i in range(1, ext.shape[0] - 2):
            p0, p1, p2, p3 = ext[i - 1], ext[i], ext[i + 1], ext[i + 2]
            t0 = 0.0
            t1 = t0 + np.linalg.norm(p1 - p0) ** 0.5
            t2 = t1 + np.linalg.norm(p2 - p1) ** 0.5
            t3 = t2 + np.linalg.norm(p3 - p2) ** 0.5
            t = np.linspace(t1, t2, samples_per_segment + 1)[1:, None]
            a1 = (t1 - t) / (t1 - t0) * p0 + (t - t0) / (t1 - t0) * p1
            a2 = (t2 - t) / (t2 - t1) * p1 + (t - t1) / (t2 - t1) * p2
            a3 = (t3 - t) / (t3 - t2) * p2 + (t - t2) / (t3 - t2) * p3
            b1 = (t2 - t) / (t2 - t0) * a1 + (t - t0) / (t2 - t0) * a2
            b2 = (t3 - t) / (t3 - t1) * a2 + (t - t1) / (t3 - t1) * a3
            out.append((t2 - t) / (t2 - t1) * b1 + (t - t1) / (t2 - t1) * b2)
        return cls(np.vstack(out), kind="waypoints")

    def at(self, s) -> PathSample:
        """Positions and headings at arc lengths ``s`` (N,) (skeleton units, may be < 0 or > length)."""
        s = np.atleast_1d(np.asarray(s, dtype=np.float64))
        if self.periodic:
            turns = np.floor(s / self.length)
            u = s - turns * self.length
            xz = np.stack([np.interp(u, self.s, self.points[:, 0]), np.interp(u, self.s, self.points[:, 1])], axis=1)
            per = self._heading[-1] - self._heading[0]
            return PathSample(xz, np.interp(u, self.s, self._heading) + turns * per)
        xz = np.stack([np.interp(s, self.s, self.points[:, 0]), np.interp(s, self.s, self.points[:, 1])], axis=1)
        psi = np.interp(s, self.s, self._heading)
        for end, sel in ((0, s < 0), (-1, s > self.length)):
            if sel.any():
                ds = s[sel] - self.s[end]
                h = self._heading[end]
                xz[sel] = self.points[end] + ds[:, None] * np.array([math.sin(h), math.cos(h)])
        return PathSample(xz, psi)


def parse_path(text: str) -> Path:
    """A path from its CLI spelling.

    ``straight`` · ``straight:HEADING_DEG`` · ``circle:RADIUS`` (left turn) ·
    ``circle:-RADIUS`` (right turn) · ``waypoints:x1,z1;x2,z2;...``.
    """
    if not isinstance(text, str):
        raise TypeError(f"path: expected a string, got {type(text).__name__}")
    kind, _, arg = text.partition(":")
    try:
        if kind == "straight":
            return Path.straight(math.radians(float(arg)) if arg else 0.0)
        if kind == "circle":
            r = float(arg)
            if r == 0:
                raise ValueError("radius 0")
            return Path.circle(abs(r), left=r > 0)
        if kind == "waypoints":
            pts = [[float(v) for v in p.split(",")] for p in arg.split(";") if p.strip()]
            if any(len(p) != 2 for p in pts):
                raise ValueError("each waypoint needs x,z")
            return Path.waypoints(np.array(pts))
    except ValueError as e:
        raise ValueError(f"path: cannot read {text!r} ({e}); expected straight[:DEG], circle:RADIUS "
                         "or waypoints:x1,z1;x2,z2;...") from None
    raise ValueError(f"path: unknown kind {kind!r} in {text!r}; expected straight[:DEG], circle:RADIUS "
                     "or waypoints:x1,z1;x2,z2;...")
