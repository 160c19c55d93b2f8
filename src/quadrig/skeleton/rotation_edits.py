"""The parameter model's rotation edits: neck bend and pitch, tail curl and pitch.

Each edit joint k turns its subtree about itself, about its rest-frame local x axis:
G_k(x) = W_k (x − P_k) + P_k. A joint's new position is the composition of the edits
of its edited strict ancestors, outermost first, applied to its unrotated position;
this equals forward kinematics with the edits composed into the local rotations
(paper eqs. 4–7). The edits are linear in the positions they turn, pivots included,
so displacement fields go through them too (`RotationEdits.rotate_fields`).
"""

from __future__ import annotations

import numpy as np

from .skeleton import Skeleton

__all__ = ["RotationEdits"]


class RotationEdits:
    """The rotation edits of one rest skeleton, precomputed.

    Parameters
    ----------
    skeleton : Skeleton.
    Rw0 : (J, 3, 3) float64, its rest world rotation matrices.
    bend_joints : joint indices the neck bend turns (withers first: the neck pitch turns it).
    curl_joints : joint indices the tail curl is spread over (tail base first: the tail
        pitch turns it).
    """

    def __init__(self, skeleton: Skeleton, Rw0: np.ndarray, bend_joints, curl_joints) -> None:
        self.n_bend = len(bend_joints)
        self.n_curl = len(curl_joints)
        edit_idx = np.concatenate([np.asarray(bend_joints), np.asarray(curl_joints)]).astype(np.int64)
        self.edit_idx = edit_idx
        n = len(edit_idx)
        where = {int(j): k for k, j in enumerate(edit_idx)}
        parents = skeleton.parents

        def nearest_edit(j: int) -> int:
            while j >= 0:
                if j in where:
                    return where[j]
                j = parents[j]
            return n

        # Each edit joint's nearest edited strict ancestor (n: none), and its depth in edits.
        edit_parent = [nearest_edit(parents[int(j)]) for j in edit_idx]
        level = [0] * n
        for k in range(n):  # parents come first, so their level is known
            level[k] = 0 if edit_parent[k] == n else level[edit_parent[k]] + 1
        self._levels = [(np.array([k for k in range(n) if level[k] == L]),
                         np.array([edit_parent[k] for k in range(n) if level[k] == L]))
                        for L in range(max(level, default=-1) + 1)]
        # For every joint, the edit whose composite moves it (position: strict ancestors;
        # rotation: the joint itself too).
        J = skeleton.num_joints
        pos_group = np.array([nearest_edit(parents[i]) if parents[i] >= 0 else n for i in range(J)])
        rot_group = np.array([nearest_edit(i) for i in range(J)])
        self._pos_joints = np.flatnonzero(pos_group < n)
        self._pos_group = pos_group[self._pos_joints]
        self._rot_joints = np.flatnonzero(rot_group < n)
        self._rot_group = rot_group[self._rot_joints]
        # Rodrigues terms of each edit joint's rest local x axis, in world.
        k = Rw0[edit_idx][:, :, 0]
        Kx = np.zeros((n, 3, 3))
        Kx[:, 0, 1], Kx[:, 0, 2], Kx[:, 1, 2] = -k[:, 2], k[:, 1], -k[:, 0]
        self._Kx = Kx - Kx.transpose(0, 2, 1)
        self._KKx = np.einsum("ka,kb->kab", k, k)
        # When every edit axis is the same world axis u, the edits of a chain compose in
        # closed form in the plane ⊥ u: basis e1, e2 = u × e1, chain membership C[k, j]
        # (edit j on k's chain, k itself included; row n all zero), each edit's parent slot.
        self._planar = None
        if n and np.allclose(k, k[0], atol=1e-12):
            u = k[0] / np.linalg.norm(k[0])
            e1 = np.cross(u, [1.0, 0.0, 0.0] if abs(u[0]) < 0.9 else [0.0, 1.0, 0.0])
            e1 /= np.linalg.norm(e1)
            e2 = np.cross(u, e1)
            C = np.zeros((n + 1, n))
            for j in range(n):
                q = j
                while q != n:
                    C[j, q] = 1.0
                    q = edit_parent[q]
            self._planar = (e1, e2, C, np.array(edit_parent), e1 + 1j * e2)

    def angles(self, neck_bend: float, tail_curl: float, tail_pitch: float, neck_pitch: float) -> np.ndarray | None:
        """Angle (radians) about the local x axis of each edit joint, or None when all are 0."""
        if neck_bend == 0.0 and tail_curl == 0.0 and tail_pitch == 0.0 and neck_pitch == 0.0:
            return None
        ang = np.zeros(len(self.edit_idx))
        nb = self.n_bend
        ang[:nb] = neck_bend
        # A positive turn about +X bends a forward-pointing neck down: the pitch lifts
        # the whole neck at the withers (the first bend joint) by turning it the other way.
        ang[0] -= neck_pitch
        # A positive turn about +X lifts a tail that points backwards (-Z); the pitch turns
        # the whole tail at its base, the curl is spread along it.
        if self.n_curl:
            ang[nb:] = tail_curl / self.n_curl
            ang[nb] += tail_pitch
        return ang

    def rotate(self, P: np.ndarray, angles: np.ndarray, Rw: np.ndarray | None) -> None:
        """Apply the edits to world positions P (J, 3), and world rotations Rw (J, 3, 3)
        unless None, in place."""
        if Rw is None and self._planar is not None:
            return self._rotate_planar(P, angles)
        c, s = np.cos(angles), np.sin(angles)
        I3 = np.eye(3)
        W = c[:, None, None] * I3 + s[:, None, None] * self._Kx + (1.0 - c)[:, None, None] * self._KKx
        piv = P[self.edit_idx]
        off = piv - np.einsum("kab,kb->ka", W, piv)
        n = len(angles)
        A = np.empty((n + 1, 3, 3))
        t = np.empty((n + 1, 3))
        A[n], t[n] = I3, 0.0  # slot n: no edited ancestor
        for k, q in self._levels:  # all edits with the same number of edited ancestors at once
            Aq = A[q]
            A[k] = Aq @ W[k]
            t[k] = np.einsum("kab,kb->ka", Aq, off[k]) + t[q]
        g = self._pos_group
        P[self._pos_joints] = np.einsum("jab,jb->ja", A[g], P[self._pos_joints]) + t[g]
        if Rw is not None:
            Rw[self._rot_joints] = A[self._rot_group] @ Rw[self._rot_joints]

    def _rotate_planar(self, P: np.ndarray, angles: np.ndarray) -> None:
        """`rotate` for positions when every edit turns about one world axis u (the
        reference dog: all about +X). With ψ_k the summed angle down to edit k,

            x ↦ R(ψ_k) x + Σ_j (R(ψ_parent(j)) − R(ψ_j)) p_j      (j along k's chain),

        all in the plane ⊥ u.
        """
        e1, e2, C, parent, e = self._planar
        # In the plane, as complex numbers q = q·e1 + i q·e2: a turn by ψ is e^{iψ} q.
        z = np.exp(1j * (C @ angles))  # slot n (C's zero row): no edited ancestor
        t = C @ ((z[parent] - z[:-1]) * (P[self.edit_idx] @ e))
        g, J = self._pos_group, self._pos_joints
        Q = P[J]
        dq = (z[g] - 1.0) * (Q @ e) + t[g]
        P[J] = Q + dq.real[:, None] * e1 + dq.imag[:, None] * e2

    def rotate_fields(self, D: np.ndarray, angles: np.ndarray) -> np.ndarray:
        """The edits applied to k displacement fields D (k, J, 3) at once (their
        derivative, since they are linear in what they turn). Returns a new array."""
        if self._planar is None:
            out = D.copy()
            for X in out:
                self.rotate(X, angles, None)
            return out
        e1, e2, C, parent, _ = self._planar
        psi = C @ angles  # slot n (C's zero row): 0
        psi_par, psi_k = psi[parent], psi[:-1]
        piv = D[:, self.edit_idx]
        py, pz = piv @ e1, piv @ e2
        cp, sp, ck, sk = np.cos(psi_par), np.sin(psi_par), np.cos(psi_k), np.sin(psi_k)
        ty = ((cp - ck) * py - (sp - sk) * pz) @ C.T
        tz = ((sp - sk) * py + (cp - ck) * pz) @ C.T
        g, Jj = self._pos_group, self._pos_joints
        Q = D[:, Jj]
        qy, qz = Q @ e1, Q @ e2
        c, s = np.cos(psi[g]), np.sin(psi[g])
        dy = c * qy - s * qz + ty[:, g] - qy
        dz = s * qy + c * qz + tz[:, g] - qz
        out = D.copy()
        out[:, Jj] = Q + dy[..., None] * e1 + dz[..., None] * e2
        return out

    def turn_rotations(self, q: np.ndarray, angles: np.ndarray) -> np.ndarray:
        """Local rotations q (J, 4) xyzw with each edit composed in: q_rest ⊗ (sin a/2, 0,
        0, cos a/2), a turn about the joint's local x axis. Returns a new array."""
        q = q.copy()
        idx = self.edit_idx
        half = angles * 0.5
        sx, cw = np.sin(half), np.cos(half)
        x, y, z, w = q[idx].T
        q[idx] = np.stack([w * sx + x * cw, y * cw + z * sx, z * cw - y * sx, w * cw - x * sx], axis=1)
        return q
