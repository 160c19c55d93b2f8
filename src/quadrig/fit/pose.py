"""The pose stage: the fitted skeleton turned, joint by joint, into the mesh's own pose.

The control parameters describe the animal's *shape* standing (a symmetric skeleton,
legs under the body, head and neck in the midline plane). `pose_to_mesh` then poses
that skeleton to the mesh by local rotations only, so every bone keeps its length:

- each **leg** along its branch of the curve skeleton (`find_limbs`, found whatever
  the pose: raised, folded under a lying body, stretched forward in a play bow);
- the **neck and head** along the head–neck centreline traced from the nose
  (`AutoTargets.head_line`: centroids of rings of geodesic distance, so it follows a
  turned or lowered head).

A chain whose joints already lie in their limb (inside the mesh, within `IN_LIMB`
radii of the centre curve, in order down it) keeps the shape fit's rotations, so a
standing mesh keeps its fit. A leg that does not is laid on its axis from the paw up:
the paw joint its toe bone's length up the axis from the tip, each joint above it a
bone's length (chord) from the one below (`sphere_exit`); the bones are aimed from the
root at those points (which keeps their lengths) and FABRIK (`quadrig.ik.fabrik`)
closes the chain onto the paw; a posed leg that would leave more joints outside the
mesh than the standing one is not posed, nor a leg too short to reach the end of its
branch (the branch is another limb's: an ear, a horn). The neck and head turn as one about the neck
base's up axis when the snout leaves the skeleton's midline plane.

A trunk that is not level (a sitting animal's, a play bow's) or legs folded under it (lying):
`quadrig.fit.trunk` first fits the shape again in the trunk's levelled frame, and the fit
that meets its own targets best (standing or levelled) is the one posed. A pair of legs
that do not hang (folded, lying, bowing) first has the standing shape fitted again with
their roots where their axes widen into the trunk (`trunk.leg_roots`): the estimate's
roots, from heights over the floor, measure standing legs.

Frames: the skeleton is posed in the file frame (the frame of `FitResult.skeleton`);
curves come in quadrig's canonical frame (+Y up, +Z forward) and are mapped there.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.spatial import cKDTree

from ..geometry import Mesh
from ..ik import fabrik
from ..skeleton import Skeleton
from .bones import LEG_CHAINS, NECK_CHAIN, project_onto, shortest_arc, turn_subtree
from .errors import joint_errors
from .estimate_neck import _arc_lengths, _point_at_arc
from .landmarks import FitResult, fit_landmarks
from .limbs import find_limbs
from .orient import Orientation
from .trunk import LEG_JOINTS, hangs, leg_roots, levelled_fit

__all__ = ["pose_to_mesh", "sphere_exit"]

#: A joint within this many limb radii of the centre curve is in its limb (a radius is
#: the RMS distance of a ring's surface from its centre: a flattened limb reaches past it).
IN_LIMB = 1.5


def sphere_exit(curve: np.ndarray, start: float, centre: np.ndarray, radius: float):
    """Where the polyline ``curve`` (K, 3) first leaves the sphere (``centre``, ``radius``)
    beyond arc length ``start``; returns (point (3,), its arc length) or None when the
    curve ends inside the sphere (or never comes within it after ``start``)."""
    seg = np.diff(curve, axis=0)
    lens = np.linalg.norm(seg, axis=1)
    arc = np.concatenate([[0.0], np.cumsum(lens)])
    for k in range(len(seg)):
        if arc[k + 1] <= start or lens[k] == 0:
            continue
        t0 = max((start - arc[k]) / lens[k], 0.0)
        a, d = curve[k] - centre, seg[k]
        # |a + t d|² = r²: the larger root is where the segment leaves the sphere.
        A, B, C = float(d @ d), 2.0 * float(a @ d), float(a @ a) - radius * radius
        disc = B * B - 4 * A * C
        if disc < 0:
            continue
        t = (-B + np.sqrt(disc)) / (2 * A)
        if t0 <= t <= 1.0:
            return curve[k] + t * d, float(arc[k] + t * lens[k])
    return None


def _at_arc(curve: np.ndarray, s: float, values: np.ndarray) -> float:
    return float(np.interp(s, _arc_lengths(curve), values))


def _in_limb(skeleton: Skeleton, idx, curve: np.ndarray, radius: np.ndarray, mesh: Mesh) -> bool:
    """Do the joints ``idx`` below the chain's root all lie in their limb: inside the mesh
    and within `IN_LIMB` radii of the centre curve, in order down it?"""
    P = skeleton.world_positions()
    s, _ = project_onto(curve, P[idx[0]])
    for b in idx[1:]:
        s, d = project_onto(curve, P[b], s)
        if d > IN_LIMB * _at_arc(curve, s, radius):
            return False
    return bool(mesh.contains(P[idx[1:]]).all())


def _reaches(skeleton: Skeleton, idx, curve: np.ndarray, end: np.ndarray) -> bool:
    """Can the chain ``idx`` (root first) reach ``end`` (3,), the end of its ``curve``
    (K, 3), on its own side? (A chain too short for it lies along another branch: an
    ear, a horn; an end across the midline plane of the root's parent is the other
    leg's.)"""
    P = skeleton.world_positions()[idx]
    parent = skeleton.parents[idx[0]]
    if parent >= 0:
        left = skeleton.world_rotation_matrices()[parent][:, 0]
        mid = skeleton.world_positions()[parent]
        if float((end - mid) @ left) * float((P[0] - mid) @ left) < 0:
            return False
    return float(np.linalg.norm(end - P[0])) <= float(np.linalg.norm(np.diff(P, axis=0), axis=1).sum())


def _pose_chain(skeleton: Skeleton, chain, curve: np.ndarray, end: np.ndarray) -> Skeleton:
    """Pose one chain (joint names, root first) along ``curve`` (K, 3), file frame, from
    its tip (row 0) into the trunk; ``end`` (3,) is where the chain's last joint belongs.

    The joints are laid on the curve from ``end`` up, each a bone's length (chord)
    from the one below it (`sphere_exit`); the bones are then aimed from the root at
    those points, which keeps their lengths, and FABRIK (`quadrig.ik.fabrik`) closes the
    chain onto ``end``; each bone turns (shortest arc) onto its solved direction."""
    idx = [skeleton.index(n) for n in chain]
    P = skeleton.world_positions()[idx]
    lengths = np.linalg.norm(np.diff(P, axis=0), axis=1)
    s, _ = project_onto(curve, end)
    Q = [end]
    for k in range(len(idx) - 2, 0, -1):
        hit = sphere_exit(curve, s, Q[-1], float(lengths[k]))
        if hit is None:
            break
        Q.append(hit[0])
        s = hit[1]
    Q = Q[::-1]  # the curve's points for the last len(Q) joints
    aim = P.copy()
    first = len(idx) - len(Q)
    for k in range(1, len(idx)):
        goal = Q[k - first] if k >= first else P[k]
        u = goal - aim[k - 1]
        n = float(np.linalg.norm(u))
        aim[k] = aim[k - 1] + lengths[k - 1] * (u / n if n > 1e-12 * lengths[k - 1] else (P[k] - P[k - 1]) / lengths[k - 1])
    solved = fabrik(aim, end, tol=1e-4 * float(lengths.sum())).positions
    for k in range(len(idx) - 1):
        cur = skeleton.world_positions()[idx]
        a, b = cur[k + 1] - cur[k], solved[k + 1] - cur[k]
        if np.linalg.norm(b) > 1e-12 * lengths[k]:
            skeleton = turn_subtree(skeleton, idx[k], shortest_arc(a, b))
    return skeleton


def pose_to_mesh(mesh: Mesh, fit: FitResult, est, orientation: Orientation, keep=(), trunk=None) -> FitResult:
    """Pose ``fit``'s skeleton to ``mesh`` (see the module docstring).

    Parameters
    ----------
    mesh : Mesh, file frame. fit : FitResult of the shape fit (file frame).
    est : AutoTargets of the mesh (canonical frame): its head–neck centreline and samples.
    orientation : Orientation of the mesh (the one ``est`` was made in).
    keep : joint names not to move (landmarks): a chain holding one is left as it is.
    trunk : optional (rest Skeleton, function (Orientation, given=None) → AutoTargets
        (`estimate_targets`' ``given``), shape fit keyword arguments): read the trunk's
        pitch and, when it is not level, make the shape fit again in the trunk's levelled
        frame first (`quadrig.fit.trunk`); a pair of legs that do not hang
        (`trunk.hangs`) has the standing shape fitted again with their roots from their
        structure (`trunk.leg_roots`).

    Returns
    -------
    FitResult with ``skeleton`` posed, ``standing`` the skeleton before posing (standing
    on the floor), and ``errors`` measured again against ``fit.targets``.
    """
    if not isinstance(mesh, Mesh):
        raise TypeError(f"mesh: expected a quadrig Mesh, got {type(mesh).__name__}")
    if not isinstance(fit, FitResult):
        raise TypeError(f"fit: expected a FitResult, got {type(fit).__name__}")
    w = mesh.welded()
    limbs = find_limbs(orientation.to_canonical(w.vertices), w.faces, trace=tuple(LEG_CHAINS))
    if trunk is not None:
        # A trunk that is not level, or legs folded under it: the shape fitted again in the
        # trunk's levelled frame, its legs from their lengths (`quadrig.fit.trunk`), once
        # with the limbs matched where the animal stands and once matched there; the fit
        # that meets its own targets best is posed (E over the same mesh: the frame where
        # a standing skeleton explains the estimate best is the one the trunk stands in).
        best = (float(fit.total_rss), fit, est, orientation)
        # A pair of legs that do not hang (folded, lying, bowing): their roots from where their
        # axes widen into the trunk, not from heights over the floor (which measure a standing
        # leg). Legs rest in pairs: one leg that does not hang (a raised one, a short thick leg
        # that `hangs` cannot tell) keeps the estimate's root.
        found = leg_roots(limbs)
        given = {LEG_JOINTS[k][0]: p for k, p in found.items()
                 if all(f"{k[:-1]}{s}" in found and not hangs(limbs.legs[f"{k[:-1]}{s}"]) for s in "lr")}
        if given:
            skeleton, estimate, kw = trunk
            e = estimate(orientation, given)
            targets = {n: orientation.to_file(p) for n, p in e.targets.items() if skeleton.has(n)}
            f = fit_landmarks(skeleton, targets, {n: e.weights[n] for n in targets}, **kw)
            best = (float(f.total_rss), f, e, orientation)
        for matched in (True, False):
            got = levelled_fit(mesh, *trunk, limbs=limbs, orientation=orientation,
                               floor_y=float(fit.translation[1]), matched=matched)
            if got is None:
                break
            if float(got[0].total_rss) < best[0]:
                best = (float(got[0].total_rss), *got)
        _, fit, est, frame = best
        return _posed(mesh, fit, est, frame, orientation, limbs, keep)
    return _posed(mesh, fit, est, orientation, orientation, limbs, keep)


def _posed(mesh: Mesh, fit: FitResult, est, frame: Orientation, orientation: Orientation, limbs, keep) -> FitResult:
    """`pose_to_mesh` of one shape fit: ``est`` in ``frame``, ``limbs`` in ``orientation``'s
    canonical frame."""
    # Legs the trunk's turn carried with it hang where no leg is: they follow their axes.
    hung = frame is not orientation
    surface = cKDTree(frame.to_file(est.samples))
    keep = set(keep)
    chains = {}
    for key, chain in LEG_CHAINS.items():
        lb = limbs.legs.get(key)
        if lb is not None and lb.axis is not None and len(lb.axis) >= 2:
            # The axis traced from the paw up into the trunk, followed from the trunk out.
            # The paw joint sits its toe bone's length up the axis from the tip.
            sk = fit.skeleton
            toe = sk.children(sk.index(chain[-1])) if sk.has(chain[-1]) else []
            lt = float(sk.bone_lengths()[toe[0]]) if toe else 0.0
            ax = orientation.to_file(lb.axis)
            end = _point_at_arc(ax, lt)
            chains[key] = (chain, ax, lb.axis_radius, end)
    if len(est.head_line) >= 2:
        line = frame.to_file(est.head_line)
        # The nose joint sits inside the snout, one ring behind its tip (as the estimate's).
        chains["neck"] = (NECK_CHAIN, line, surface.query(line)[0], line[1])
    chains = {k: c for k, c in chains.items() if not keep & set(c[0]) and all(fit.skeleton.has(n) for n in c[0])}

    def posed(sk):
        # The chains the standing shape does not hold in their limbs; and a head out of
        # the skeleton's midline plane (the shape holds it there) is turned.
        out = set()
        for k, (chain, curve, radius, end) in chains.items():
            idx = [sk.index(n) for n in chain]
            if k != "neck" and not hung and not _reaches(sk, idx, curve, end):
                continue  # a branch this leg cannot lie along is not this leg (an ear, a horn)
            if not _in_limb(sk, idx, curve[::-1], radius[::-1], mesh):
                out.add(k)
            elif k == "neck":
                left = sk.world_rotation_matrices()[idx[0]][:, 0]
                if abs((end - sk.world_positions()[idx[0]]) @ left) > float(surface.query(end)[0]):
                    out.add(k)
        return out

    todo = posed(fit.skeleton)
    skeleton = fit.skeleton
    for k in sorted(todo):
        chain, curve, _, end = chains[k]
        if k == "neck":
            # The neck and head turn as one about the neck base's up axis, the nose towards
            # the centreline's snout: the shape fit's head (the skull joint high at the back
            # of the skull, off the centreline) keeps its place in the head, and its pitch
            # (the neck bend; a lowered head's most forward point is its brow, not its nose).
            a, b = skeleton.index(chain[0]), skeleton.index(chain[-1])
            P = skeleton.world_positions()
            up = skeleton.world_rotation_matrices()[a][:, 1]
            u, v = P[b] - P[a], end - P[a]
            u, v = u - (u @ up) * up, v - (v @ up) * up
            if min(np.linalg.norm(u), np.linalg.norm(v)) > 1e-12 * np.linalg.norm(P[b] - P[a]):
                skeleton = turn_subtree(skeleton, a, shortest_arc(u, v))
        else:
            posed_chain = _pose_chain(skeleton, chain, curve, end)
            # Do no harm: a leg the pose would leave with more joints outside the mesh stays.
            idx = [skeleton.index(n) for n in chain]
            inside = mesh.contains(np.vstack([posed_chain.world_positions()[idx], skeleton.world_positions()[idx]]))
            if hung or inside[:len(idx)].sum() >= inside[len(idx):].sum():
                skeleton = posed_chain
    P = skeleton.world_positions()
    errs = joint_errors({n: P[skeleton.index(n)] for n in fit.targets}, fit.targets)
    return dataclasses.replace(fit, skeleton=skeleton, standing=fit.skeleton if fit.standing is None else fit.standing,
                               errors=errs,
                               total_sum=errs.total_sum, total_rss=errs.total_rss)
