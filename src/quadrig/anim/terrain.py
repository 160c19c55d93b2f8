"""Ground for gaits and metrics: a height function y = h(x, z) or a heightfield.

Heights are in the skeleton's units, in the animation frame (+Y up). A heightfield is
sampled bilinearly and held constant beyond its edges; a mesh becomes a heightfield
by casting rays straight down.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .. import limits

__all__ = ["Terrain", "load_terrain"]


class Terrain:
    """Height y = h(x, z) of the ground.

    Parameters
    ----------
    height : callable (x, z) → y on float64 arrays of the same shape (vectorised),
        skeleton units.
    name : str, for messages.
    """

    def __init__(self, height, name: str = "terrain") -> None:
        if not callable(height):
            raise TypeError(f"height: expected a callable (x, z) -> y, got {type(height).__name__}")
        self._h = height
        self.name = name
        self.is_flat = False  # set by `flat`: lets callers skip normals

    @classmethod
    def flat(cls, y: float = 0.0) -> "Terrain":
        """The floor y = ``y``."""
        y = float(y)
        out = cls(lambda x, z: np.full(np.shape(x), y), name=f"flat y={y:g}")
        out.is_flat = True
        return out

    @classmethod
    def from_heightfield(cls, x, z, heights, name: str = "heightfield") -> "Terrain":
        """Bilinear heightfield.

        Parameters
        ----------
        x : (nx,) strictly increasing float64, grid x coordinates.
        z : (nz,) strictly increasing float64, grid z coordinates.
        heights : (nz, nx) float64, y at each (z, x) grid point.
        """
        x = np.asarray(x, dtype=np.float64)
        z = np.asarray(z, dtype=np.float64)
        H = np.asarray(heights, dtype=np.float64)
        if x.ndim != 1 or z.ndim != 1 or x.size < 2 or z.size < 2:
            raise ValueError(f"x, z: expected 1-D grids of at least 2 points, got shapes {x.shape} and {z.shape}")
        if (np.diff(x) <= 0).any() or (np.diff(z) <= 0).any():
            raise ValueError("x, z: grid coordinates must be strictly increasing")
        if H.shape != (z.size, x.size):
            raise ValueError(f"heights: expected shape (nz, nx) = ({z.size}, {x.size}), got {H.shape}")
        if not np.isfinite(H).all():
            raise ValueError("heights: expected finite values")

        def h(px, pz):
            px = np.clip(np.asarray(px, dtype=np.float64), x[0], x[-1])
            pz = np.clip(np.asarray(pz, dtype=np.float64), z[0], z[-1])
            i = np.clip(np.searchsorted(x, px) - 1, 0, x.size - 2)
            k = np.clip(np.searchsorted(z, pz) - 1, 0, z.size - 2)
            u = (px - x[i]) / (x[i + 1] - x[i])
            v = (pz - z[k]) / (z[k + 1] - z[k])
            return ((1 - u) * (1 - v) * H[k, i] + u * (1 - v) * H[k, i + 1]
                    + (1 - u) * v * H[k + 1, i] + u * v * H[k + 1, i + 1])

        return cls(h, name=name)

    @classmethod
    def from_mesh(cls, mesh, spacing: float | None = None, name: str = "mesh") -> "Terrain":
        """Heightfield of the highest surface of a trimesh mesh, by rays cast down.

        Parameters
        ----------
        mesh : trimesh.Trimesh in the animation frame (+Y up).
        spacing : grid step in mesh units; default 1/256 of the larger horizontal extent.
        """
        import trimesh

        if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
            raise TypeError(f"mesh: expected a non-empty trimesh.Trimesh, got {type(mesh).__name__}")
        lo, hi = mesh.bounds
        ext = max(hi[0] - lo[0], hi[2] - lo[2])
        if ext <= 0:
            raise ValueError("mesh: terrain mesh has no horizontal extent")
        step = ext / 256 if spacing is None else float(spacing)
        if not step > 0:
            raise ValueError(f"spacing: expected > 0, got {spacing!r}")
        xs = np.arange(lo[0], hi[0] + step, step)
        zs = np.arange(lo[2], hi[2] + step, step)
        X, Z = np.meshgrid(xs, zs)
        origins = np.stack([X.ravel(), np.full(X.size, hi[1] + step), Z.ravel()], axis=1)
        dirs = np.broadcast_to([0.0, -1.0, 0.0], origins.shape)
        loc, ray, _ = mesh.ray.intersects_location(origins, dirs, multiple_hits=False)
        H = np.full(X.size, np.nan)
        H[ray] = loc[:, 1]
        if np.isnan(H).all():
            raise ValueError("mesh: no ray hit the terrain mesh from above")
        # Holes (no hit) take the nearest hit so the field stays finite.
        miss = np.isnan(H)
        if miss.any():
            from scipy.spatial import cKDTree

            tree = cKDTree(origins[~miss][:, [0, 2]])
            H[miss] = H[~miss][tree.query(origins[miss][:, [0, 2]])[1]]
        return cls.from_heightfield(xs, zs, H.reshape(X.shape), name=name)

    def height(self, x, z) -> np.ndarray:
        """Ground height at (x, z), same shape as ``x``."""
        x = np.asarray(x, dtype=np.float64)
        return np.broadcast_to(np.asarray(self._h(x, np.asarray(z, dtype=np.float64)), dtype=np.float64), x.shape)

    def normal(self, x, z, eps: float = 1e-3) -> np.ndarray:
        """Unit up-facing ground normals at (x, z), shape ``x.shape + (3,)``, by central differences."""
        x = np.asarray(x, dtype=np.float64)
        z = np.asarray(z, dtype=np.float64)
        dx = (self.height(x + eps, z) - self.height(x - eps, z)) / (2 * eps)
        dz = (self.height(x, z + eps) - self.height(x, z - eps)) / (2 * eps)
        n = np.stack([-dx, np.ones_like(dx), -dz], axis=-1)
        return n / np.linalg.norm(n, axis=-1, keepdims=True)


def load_terrain(path) -> Terrain:
    """Terrain from a file: ``.npz`` with arrays ``x``, ``z``, ``heights`` (nz, nx), or a mesh trimesh reads."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"terrain file {str(path)!r}: no such file")
    if path.suffix.lower() == ".npz":
        with np.load(path) as f:
            missing = [k for k in ("x", "z", "heights") if k not in f]
            if missing:
                raise ValueError(f"terrain file {str(path)!r}: missing array(s) {missing}; expected x, z, heights")
            for k in ("x", "z", "heights"):  # sizes from the .npy headers, before anything is decompressed
                with f.zip.open(f"{k}.npy") as member:
                    fmt = np.lib.format
                    major, _ = fmt.read_magic(member)
                    shape = (fmt.read_array_header_1_0 if major == 1 else fmt.read_array_header_2_0)(member)[0]
                limits.check("samples", math.prod(shape), f"terrain file {str(path)!r}: array {k} of shape {shape}")
            return Terrain.from_heightfield(f["x"], f["z"], f["heights"], name=path.name)
    import trimesh

    try:
        mesh = trimesh.load(path, force="mesh")
    except Exception as e:  # trimesh raises many types for unreadable files
        raise ValueError(f"terrain file {str(path)!r}: cannot read as a mesh ({e})") from None
    return Terrain.from_mesh(mesh, name=path.name)
