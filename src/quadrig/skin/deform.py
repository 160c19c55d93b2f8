"""Skinning deformation: linear blend skinning (what glTF stores) and dual quaternions.

Both take the same arguments. The skinning matrix of joint j is

    S_j = T_world_joint[j] @ inverse_bind[j]

which maps a bind-pose vertex (mesh frame) to its posed place if it moved rigidly
with joint j. In the bind pose ``T_world_joint = inv(inverse_bind)`` and every
``S_j`` is the identity.

Weights are one representation everywhere: a dense ``(V, J)`` float array whose rows
sum to 1 (column j is joint j). A `SkinWeights` converts with ``.dense()``.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

__all__ = ["deform_lbs", "deform_dqs", "skinning_matrices"]


def _check(vertices, weights, T_world_joint, inverse_bind):
    V = np.asarray(vertices, dtype=np.float64)
    if V.ndim != 2 or V.shape[1] != 3:
        raise ValueError(f"vertices: expected shape (V, 3), got {V.shape}")
    if hasattr(weights, "dense") and not isinstance(weights, np.ndarray):
        raise TypeError("weights: expected a dense (V, J) array; call SkinWeights.dense() (or .to_joints(...).dense())")
    W = np.asarray(weights, dtype=np.float64)
    T = np.asarray(T_world_joint, dtype=np.float64)
    IB = np.asarray(inverse_bind, dtype=np.float64)
    if T.ndim != 3 or T.shape[1:] != (4, 4):
        raise ValueError(f"T_world_joint: expected shape (J, 4, 4), got {T.shape}")
    J = T.shape[0]
    if IB.shape != (J, 4, 4):
        raise ValueError(f"inverse_bind: expected shape ({J}, 4, 4) (one per joint), got {IB.shape}")
    if W.shape != (V.shape[0], J):
        raise ValueError(f"weights: expected shape ({V.shape[0]}, {J}) (vertices × joints), got {W.shape}")
    return V, W, T, IB


def skinning_matrices(T_world_joint, inverse_bind) -> np.ndarray:
    """``S_j = T_world_joint[j] @ inverse_bind[j]``, (J, 4, 4) float64."""
    return np.asarray(T_world_joint, dtype=np.float64) @ np.asarray(inverse_bind, dtype=np.float64)


def deform_lbs(vertices, weights, T_world_joint, inverse_bind) -> np.ndarray:
    """Linear blend skinning: v' = Σ_j w_j S_j v.

    Parameters
    ----------
    vertices : (V, 3) float, bind-pose positions in the mesh frame.
    weights : (V, J) float, rows sum to 1.
    T_world_joint : (J, 4, 4) float, posed world transform of each joint.
    inverse_bind : (J, 4, 4) float, inverse of each joint's bind-pose world
        transform (glTF ``inverseBindMatrices``, expressed for the mesh frame).

    Returns
    -------
    (V, 3) float64, posed positions in the world frame.
    """
    V, W, T, IB = _check(vertices, weights, T_world_joint, inverse_bind)
    S = (T @ IB)[:, :3, :].reshape(len(T), 12)  # (J, 12): rows of [R | t]
    blended = (W @ S).reshape(-1, 3, 4)  # (V, 3, 4)
    return np.einsum("vij,vj->vi", blended[:, :, :3], V) + blended[:, :, 3]


def deform_dqs(vertices, weights, T_world_joint, inverse_bind) -> np.ndarray:
    """Dual-quaternion skinning (Kavan et al. 2007, "Skinning with dual quaternions").

    Each skinning matrix's rigid part becomes a unit dual quaternion q0 + ε qe with
    qe = ½ (t, 0) q0; these are blended with the weights (each flipped to the
    hemisphere of the vertex's strongest joint), normalised, and applied. Scale or
    shear in ``S_j`` is not representable and is dropped.

    Parameters and return value as in `deform_lbs`.
    """
    V, W, T, IB = _check(vertices, weights, T_world_joint, inverse_bind)
    S = T @ IB
    # Orthonormalise through scipy (nearest rotation) so slightly scaled input is tolerated.
    q0 = Rotation.from_matrix(S[:, :3, :3]).as_quat()  # (J, 4) xyzw
    t = S[:, :3, 3]
    x0, w0 = q0[:, :3], q0[:, 3]
    qe = np.concatenate([0.5 * (w0[:, None] * t + np.cross(t, x0)), -0.5 * np.einsum("ji,ji->j", t, x0)[:, None]], axis=1)
    # Antipodality: q and -q are the same rotation; blend on the pivot's hemisphere.
    pivot = np.argmax(W, axis=1)
    sign = np.where(q0[pivot] @ q0.T < 0, -1.0, 1.0)  # (V, J)
    Ws = W * sign
    b0 = Ws @ q0  # (V, 4)
    be = Ws @ qe
    norm = np.linalg.norm(b0, axis=1)
    norm = np.where(norm > 1e-12, norm, 1.0)
    c0, ce = b0 / norm[:, None], be / norm[:, None]
    x0, w0, xe, we = c0[:, :3], c0[:, 3], ce[:, :3], ce[:, 3]
    trans = 2.0 * (w0[:, None] * xe - we[:, None] * x0 + np.cross(x0, xe))
    return Rotation.from_quat(c0).apply(V) + trans
