"""Skin weights as glTF stores them (`SkinWeights`), and bone segments from joints (`joint_bones`).

The weights themselves come from `quadrig.skin.solver.BoneHeatSolver` (bone heat,
Baran & Popović 2007, made robust to islands, seams and fur shells).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["Bones", "SkinWeights", "joint_bones", "MAX_INFLUENCES"]

#: Influences kept per vertex (what glTF's JOINTS_0 / WEIGHTS_0 hold).
MAX_INFLUENCES = 4


@dataclass(frozen=True, eq=False)
class SkinWeights:
    """Sparse skin weights: at most 4 influences per vertex.

    Attributes
    ----------
    indices : (V, 4) int64
        Influence indices (bones for `skin_weights`, joints after `to_joints`).
        Unused slots repeat the first index with weight 0.
    weights : (V, 4) float64
        Influence weights in [0, 1], sorted largest first; each row sums to 1.
    num_influences : int
        Number of columns of the dense matrix (B bones or J joints).
    fallback_vertices : int
        Vertices that got their nearest bone because heat gave them nothing
        (unreferenced vertices, components that see no bone, numerical zeros).
    components : int
        Connected components of the welded mesh.
    blind_components : int
        Components in which no vertex could see a bone; they used nearest bones.
    seconds : float
        Wall time of the solver's setup plus this solve.
    """

    indices: np.ndarray
    weights: np.ndarray
    num_influences: int
    fallback_vertices: int = 0
    components: int = 1
    blind_components: int = 0
    seconds: float = field(default=0.0, compare=False)

    @property
    def num_vertices(self) -> int:
        return int(self.indices.shape[0])

    def dense(self) -> np.ndarray:
        """The (V, num_influences) float64 weight matrix; rows sum to 1."""
        W = np.zeros((self.num_vertices, self.num_influences))
        rows = np.repeat(np.arange(self.num_vertices), self.indices.shape[1])
        np.add.at(W, (rows, self.indices.ravel()), self.weights.ravel())
        return W

    def to_joints(self, joint_index, num_joints: int) -> "SkinWeights":
        """Re-index bone influences to joints.

        Parameters
        ----------
        joint_index : (B,) int array, the joint of each bone (``Skeleton.bone_segments().joint_index``).
        num_joints : int, J, the number of joints (columns of the result).
        """
        ji = np.asarray(joint_index, dtype=np.int64)
        if ji.shape != (self.num_influences,):
            raise ValueError(f"joint_index: expected shape ({self.num_influences},) (one joint per bone), got {ji.shape}")
        if ji.size and (ji.min() < 0 or ji.max() >= num_joints):
            raise ValueError(f"joint_index: expected values in [0, {num_joints - 1}], got [{ji.min()}, {ji.max()}]")
        return SkinWeights(ji[self.indices], self.weights, int(num_joints), self.fallback_vertices,
                           self.components, self.blind_components, self.seconds)


@dataclass(frozen=True, eq=False)
class Bones:
    """Bone segments for skinning.

    Attributes
    ----------
    joint_index : (B,) int64, the joint each bone moves with.
    heads, tails : (B, 3) float64, segment end points, same frame as the mesh.
    """

    joint_index: np.ndarray
    heads: np.ndarray
    tails: np.ndarray


def joint_bones(positions, parents, joints=None, axes=None) -> Bones:
    """One bone per chosen joint, for rigs whose leaves carry weight (artist rigs).

    Without ``axes``, a joint with chosen children runs to the mean of their
    positions, and a leaf (a head, an ear tip) continues its parent's direction for
    half the parent bone's length.

    With ``axes`` (each joint's bone direction, e.g. the local +Y axis of its bind
    transform, which is where Blender-made rigs keep the bone), every bone runs along
    its axis, as long as the distance to its nearest child joint, or for a leaf as
    long as its parent's bone. That is Blender's glTF importer's default bone
    heuristic, so both tools then weight the very same segments.

    Parameters
    ----------
    positions : (J, 3) float64, world joint positions (same frame as the mesh).
    parents : (J,) int, parent index per joint, -1 for roots.
    joints : (K,) int or bool mask, the joints that get a bone (default all).
    axes : (J, 3) float64 or None, bone direction of each joint (need not be unit).

    Returns
    -------
    Bones with B = K segments.
    """
    P = np.asarray(positions, dtype=np.float64)
    par = np.asarray(parents, dtype=np.int64)
    if P.ndim != 2 or P.shape[1] != 3:
        raise ValueError(f"positions: expected shape (J, 3), got {P.shape}")
    if par.shape != (len(P),):
        raise ValueError(f"parents: expected shape ({len(P)},), got {par.shape}")
    if joints is None:
        chosen = np.arange(len(P))
    else:
        j = np.asarray(joints)
        chosen = np.flatnonzero(j) if j.dtype == bool else j.astype(np.int64)
    if chosen.size == 0:
        raise ValueError("joints: expected at least one joint to make a bone from, got none")
    span = float(np.linalg.norm(P.max(axis=0) - P.min(axis=0))) or 1.0
    tiny = 1e-6 * span
    if axes is not None:
        A = np.asarray(axes, dtype=np.float64)
        if A.shape != P.shape:
            raise ValueError(f"axes: expected shape {P.shape} (one direction per joint), got {A.shape}")
        n = np.linalg.norm(A, axis=1)
        if not (np.isfinite(n).all() and (n > 0).all()):
            raise ValueError("axes: expected finite non-zero directions for every joint")
        A = A / n[:, None]
        length = np.zeros(len(P))
        for i in range(len(P)):  # parents first, so a leaf can take its parent's length
            d = [np.linalg.norm(P[c] - P[i]) for c in np.flatnonzero(par == i)]
            d = [x for x in d if x > tiny]
            if d:
                length[i] = min(d)
            elif par[i] >= 0 and length[par[i]] > 0:
                length[i] = length[par[i]]
            else:
                length[i] = np.linalg.norm(P[i] - P[par[i]]) if par[i] >= 0 else 0.0
        length = np.where(length > tiny, length, 0.05 * span)
        heads = P[chosen].copy()
        return Bones(chosen.astype(np.int64), heads, heads + A[chosen] * length[chosen, None])
    is_chosen = np.zeros(len(P), dtype=bool)
    is_chosen[chosen] = True
    heads, tails = P[chosen].copy(), P[chosen].copy()
    for k, j in enumerate(chosen):
        kids = [c for c in np.flatnonzero(par == j) if is_chosen[c]]
        if kids:
            tails[k] = P[kids].mean(axis=0)
        if not kids or np.linalg.norm(tails[k] - heads[k]) < tiny:
            p = par[j]
            d = P[j] - P[p] if p >= 0 else np.zeros(3)
            tails[k] = P[j] + 0.5 * d if np.linalg.norm(d) > tiny else P[j]
    return Bones(chosen.astype(np.int64), heads, tails)
