"""Which segments from a surface enter it: embree's first hits, front faces only."""

from __future__ import annotations

import functools

import numpy as np

__all__ = ["Occluder"]

# The rays leave their start and stop short of their target by _RAY_STEP mesh
# diagonals, and go on _RAY_STEP past a back face they hit (at most _RAY_PASSES times);
# segments shorter than _RAY_MIN diagonals are visible; a face blocks a ray when the
# cosine between its normal and the ray is below -_FRONT_COS.
_RAY_STEP = 1e-5
_RAY_PASSES = 8
_RAY_MIN = 1e-9
_FRONT_COS = 1e-5


@functools.lru_cache(maxsize=1)
def _embree_device():
    """One embree device for every scene."""
    from embreex import rtcore

    return rtcore.EmbreeDevice()


class Occluder:
    """First ray hits against a set of triangles, through embree (embreex).

    Parameters
    ----------
    V : (n, 3) float64 vertices; F : (m, 3) int64 triangles; normals : (m, 3) unit
    face normals; span : float, the mesh's diagonal (embree works in float32, so the
    triangles are moved to the origin and scaled to unit size first).
    """

    def __init__(self, V: np.ndarray, F: np.ndarray, normals: np.ndarray, span: float) -> None:
        from embreex import mesh_construction, rtcore_scene

        self.normals = normals
        self.origin = V.min(axis=0)
        self.scale = 1.0 / span
        self.span = span
        self.scene = rtcore_scene.EmbreeScene(_embree_device())
        mesh_construction.TriangleMesh(self.scene, ((V - self.origin) * self.scale).astype(np.float32),
                                       F.astype(np.int32))

    def visible(self, start: np.ndarray, targets: np.ndarray) -> np.ndarray:
        """(k,) bool, True where the segment start → target ((k, 3) each, mesh units)
        enters no surface: only front faces block (a ray passing into the surface from
        outside); leaving through a back face, as a ray from a thin part to a bone just
        outside it does, is allowed. This is Blender's test too.
        """
        span = self.span
        vis = np.ones(len(start), dtype=bool)
        d = targets - start
        dist = np.sqrt((d * d).sum(axis=1))
        ok = np.flatnonzero(dist > _RAY_MIN * span)
        if not len(ok):
            return vis
        d, dist = d[ok], dist[ok]
        eps = _RAY_STEP * span
        dirs = d / dist[:, None]
        origins = start[ok] + eps * dirs  # step off the surface the ray starts on
        left = dist - 2 * eps  # distance still to travel
        live = np.flatnonzero(left > 0)
        # First hits only; a ray whose first hit is a back face goes on from just past it.
        for _ in range(_RAY_PASSES):
            if not len(live):
                break
            ray_i, front, hit = self._first_hits(origins[live], dirs[live], left[live])
            r = live[ray_i]
            vis[ok[r[front]]] = False
            again = r[~front]
            step = hit[~front] + eps
            origins[again] += step[:, None] * dirs[again]
            left[again] -= step
            live = again[left[again] > 0]
        return vis

    def _first_hits(self, origins: np.ndarray, dirs: np.ndarray, limit: np.ndarray):
        """The rays (origins, unit dirs (k, 3)) that hit a triangle within ``limit`` (k,):
        their (h,) indices, whether each hit faces the ray, and its distance (mesh units)."""
        r = self.scene.run(((origins - self.origin) * self.scale).astype(np.float32), dirs.astype(np.float32),
                           dists=(limit * self.scale).astype(np.float32), output=1)
        rays = np.flatnonzero(r["primID"] >= 0)
        tri = r["primID"][rays]
        dist = r["tfar"][rays].astype(np.float64) / self.scale
        front = (self.normals[tri] * dirs[rays]).sum(axis=1) < -_FRONT_COS
        return rays, front, dist
