"""The trunk's pose: a sitting, bowing or lying animal's trunk and legs read from structure, the shape fit levelled.

The estimate (`estimate_targets`) measures a standing animal: heights over the floor,
depths along +Z. A sitting dog's trunk rises ~40° from the rump to the withers, so it
measures a squat, level body with its head in the chest; a lying dog's folded legs
measure as short legs. This stage reads the trunk's pitch and the legs' folding from
the curve skeleton (`find_limbs`, in the mesh's own frame) and, where the trunk is not
level beyond what the reading can tell or a pair of legs is folded, fits the shape
again in a frame turned with the trunk (`levelled`), its legs from pose-invariant
lengths:

- **Pitch** (`trunk_pitch`): two readings of the trunk's direction in the midline plane,
  both from the branches that leave it at its ends (the head–neck in front, the tail
  behind): the chord between the two branches' junctions with the trunk, and the
  principal axis of the trunk part of their centre lines (junction → the torso's
  centre). The pitch is their mean; it counts only beyond `GATE` times the larger of
  their half-difference (this mesh's own disagreement) and `NOISE` (what the reading
  scatters by on standing animals), and only when the legs at the trunk's high end hang
  (`hangs`): a trunk at rest is pitched by folding the legs at its low end, and is held
  up at the other (a sitting animal's forelegs, a bowing one's hind legs).
- **Folded legs** (`folded`, `folded_pairs`): a leg whose junction with the trunk rises
  less than half its free part's length above its tip does not hang; it is folded when
  its paw is also raised above the part where the leg lies. A standing paw is its leg's
  lowest point, whatever the leg's proportions: the rings of distance from the trunk cut
  a short, thick leg obliquely, so its free part is little more than its sole, which runs
  along the floor. Legs fold in pairs (both hind legs of a sitting animal, both forelegs
  lying or bowing): one folded leg, or two of different pairs (a raised leg, a bump taken
  for a leg), leave the trunk standing on the others.
- **Legs** (`unposed_legs`): the levelled frame's leg targets are the reference
  skeleton's own leg, hung from the leg root and scaled to the length of the
  leg's axis traced from the paw (`Limb.axis`, arc length from the tip to the root's
  nearest point): a length that holds in any pose. The root is where that axis widens
  into the trunk (`leg_root`), read from the leg's structure whatever its pose (the
  estimate's root, from heights over the floor, measures a standing leg), or the
  estimate's where the axis does not widen so.
- **Fit and pose** (`levelled_fit`): eq. 12 against those targets in the levelled frame,
  the root's height free (the floor there is not the animal's). The standing skeleton (`FitResult.standing`, on the floor
  of the mesh's frame) and the posed one share every bone: the posed one's root turns
  about its place on the floor to put the pelvis where the levelled fit has it, and the
  pelvis turns the trunk onto the levelled fit's. The pose stage (`pose_to_mesh`) keeps
  the fit that meets its own targets best, standing or levelled, then lays the legs
  along their axes and turns the head.

Frames: canonical (+Y up, +Z forward, floor y = 0) of the mesh's `Orientation` unless
said; the levelled frame is that one turned about +X (the animal's left) by the pitch,
its floor at the mesh's lowest point there.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from ..geometry import Mesh
from ..skeleton import Skeleton
from .bones import project_onto, shortest_arc, turn_subtree
from .estimate_neck import _arc_lengths
from .landmarks import FitResult, _T_file_skel, fit_landmarks, place_skeleton
from .limbs import Limbs, forget_limbs, match_limbs_as
from .orient import Orientation

__all__ = ["TrunkPitch", "trunk_pitch", "hangs", "folded", "folded_legs", "folded_pairs", "levelled", "leg_root", "leg_roots", "own_radius", "ROOT_RADII", "unposed_legs", "levelled_fit", "NOISE", "GATE", "LEG_JOINTS"]

#: Scatter (radians) of the trunk's reading on standing animals, whose trunk is level: the
#: RMS of the mean reading over the shared standing rigs and their x0.01/x100 copies
#: (`benchmarks/bench_trunk.py` section 1).
NOISE = np.radians(4.5)
#: A pitch counts beyond this many times the readings' noise (three standard deviations).
GATE = 3.0
#: A leg's axis has entered the trunk where its ring is this many times the leg's own radius
#: wide: the leg root (shoulder, hip joint) sits there, whatever the leg's pose.
ROOT_RADII = 3.0
#: Each leg's joints, root to paw, by `find_limbs` leg key (the toe below the paw follows it).
LEG_JOINTS = {f"{end}_{s}": tuple(f"{j}_{s}" for j in joints)
              for end, joints in (("front", ("shoulder", "elbow", "wrist", "front_paw")),
                                  ("hind", ("hip", "knee", "hock", "hind_paw")))
              for s in "lr"}


@dataclass(frozen=True)
class TrunkPitch:
    """The trunk's pitch read from structure (canonical frame of the mesh's orientation).

    Attributes
    ----------
    pitch : float, radians, + = front end up: the mean of the two readings when it passes
        the gate, else 0.0.
    chord, axis : float, radians, the two readings (junction chord, principal axis of the
        trunk's centre line); nan when not measurable (no head–neck or tail branch).
    noise : float, radians, the larger of their half-difference and `NOISE`.
    """

    pitch: float
    chord: float
    axis: float
    noise: float

    @property
    def level(self) -> bool:
        """True when the trunk reads as level (no turn of the shape fit is called for)."""
        return self.pitch == 0.0


def _elevation(d) -> float:
    """Pitch (radians, + = up) of a midline-plane direction d (3,), canonical, heading +Z."""
    return float(np.arctan2(d[1], d[2]))


def trunk_pitch(limbs: Limbs) -> TrunkPitch:
    """The trunk's pitch from the head–neck and tail branches of ``limbs`` (see the module
    docstring); level (0.0) when either branch is missing or the readings do not agree
    beyond their noise."""
    if not isinstance(limbs, Limbs):
        raise TypeError(f"limbs: expected quadrig.fit.limbs.Limbs, got {type(limbs).__name__}")
    head, tail = limbs.head, limbs.tail
    if head is None or tail is None:
        return TrunkPitch(0.0, np.nan, np.nan, NOISE)
    front, back = head.line[head.free - 1], tail.line[tail.free - 1]
    d = front - back
    chord = _elevation(d) if d[2] > 0 else np.nan  # the head's junction behind the tail's: no trunk read
    # The trunk's centre line: both branches' lines from their junction to the torso's centre.
    P = np.vstack([head.line[head.free - 1:], tail.line[tail.free - 1:]])[:, 1:]
    if len(P) < 3:
        return TrunkPitch(0.0, chord, np.nan, NOISE)
    u = np.linalg.svd(P - P.mean(axis=0), full_matrices=False)[2][0]  # (y, z)
    u = u if u[1] >= 0 else -u
    axis = float(np.arctan2(u[0], u[1]))
    if not np.isfinite(chord):
        return TrunkPitch(0.0, chord, axis, NOISE)
    noise = max(abs(chord - axis) / 2, NOISE)
    mean = (chord + axis) / 2
    # A trunk at rest is pitched by folding the legs at its low end; those at its high end
    # hold it up, so they hang (a sitting animal's forelegs, a bowing one's hind legs).
    high = [limbs.legs.get(f"{'front' if mean > 0 else 'hind'}_{s}") for s in "lr"]
    held = all(lb is not None and hangs(lb) for lb in high)
    return TrunkPitch(mean if held and abs(mean) > GATE * noise else 0.0, chord, axis, noise)


def hangs(leg) -> bool:
    """Whether ``leg`` (a `Limb`, canonical) hangs: its junction with the trunk rises at least
    half its free part's length (its centre line's arc from the tip) above its tip."""
    line = np.vstack([leg.tip, leg.free_line])
    return bool(line[-1, 1] - line[0, 1] >= 0.5 * float(_arc_lengths(line)[-1]))


def folded(leg, band: float) -> bool:
    """Whether ``leg`` (a `Limb`, canonical) is folded: it does not `hangs`, and its paw is
    raised: the tip's ring lies more than ``band`` (mesh units, the rings' spacing) above
    the free part's lowest ring. A standing paw is its leg's lowest point, so a short,
    thick leg whose free part is little more than its sole (the rings of distance from the
    trunk cut such a leg obliquely and close only near the foot) stands."""
    line = leg.free_line
    return not hangs(leg) and float(line[0, 1] - line[:, 1].min()) > band


def folded_legs(limbs: Limbs) -> int:
    """How many of ``limbs``' legs are `folded`."""
    return sum(folded(lb, limbs.band) for lb in limbs.legs.values())


def folded_pairs(limbs: Limbs) -> tuple:
    """The leg pairs ("front", "hind") of ``limbs`` with both legs `folded`: a lying, sitting
    or bowing animal folds its legs in pairs; a single folded leg, or two of different
    pairs (a raised leg, a bump taken for a leg), leave the trunk standing on the others."""
    return tuple(e for e in ("front", "hind")
                 if all(k in limbs.legs and folded(limbs.legs[k], limbs.band) for k in (f"{e}_l", f"{e}_r")))


def own_radius(leg) -> float:
    """A leg's own radius (mesh units): the median radius of the fifth of its traced axis's
    rings nearest the tip (`Limb.axis_radius`)."""
    r = leg.axis_radius
    return float(np.median(r[:max(2, len(r) // 5)]))


def leg_root(leg):
    """(3,) where ``leg`` (a `Limb` with its traced axis, canonical) joins the trunk: the first
    ring of its axis wider than `ROOT_RADII` times the leg's own radius (the median over the
    fifth of its rings nearest the tip); None when the axis never widens so (traced short)."""
    if leg.axis is None or len(leg.axis) < 3:
        return None
    wide = np.flatnonzero(leg.axis_radius > ROOT_RADII * own_radius(leg))
    return None if len(wide) == 0 else np.array(leg.axis[wide[0]], dtype=np.float64)


def leg_roots(limbs: Limbs, to=None) -> dict:
    """`leg_root` of each of ``limbs``' traced legs (canonical (3,), or mapped by ``to``,
    a function (3,) → (3,)), by `LEG_JOINTS` key; {} unless the forelegs' roots lie ahead
    (+Z after ``to``) of the hind legs' by more than a leg's own radius (else a leg was
    found twice or the pairs swapped)."""
    found = {k: leg_root(lb) for k, lb in limbs.legs.items() if lb.axis is not None}
    found = {k: (p if to is None else to(p)) for k, p in found.items() if p is not None}
    ends = {e: [p[2] for k, p in found.items() if k.startswith(e)] for e in ("front", "hind")}
    own = max((own_radius(lb) for lb in limbs.legs.values() if lb.axis is not None), default=0.0)
    if not (ends["front"] and ends["hind"] and np.mean(ends["front"]) - np.mean(ends["hind"]) > own):
        return {}
    return found


def levelled(orientation: Orientation, pitch: float, mesh: Mesh) -> Orientation:
    """``orientation`` turned about its canonical +X by ``pitch`` (radians, the trunk's: + =
    front up), so a trunk of that pitch is level; the floor at ``mesh``'s lowest point
    there, the bounding box centred on z = 0, the midline kept at x = 0."""
    R = Rotation.from_rotvec([pitch, 0.0, 0.0]).as_matrix()  # + about the left axis lowers the front
    Rn = R @ orientation.R_canon_file
    V = mesh.welded().vertices @ Rn.T
    t = R @ orientation.t_canon_file
    t[1] = -float(V[:, 1].min())
    t[2] = -0.5 * float(V[:, 2].min() + V[:, 2].max())
    return dataclasses.replace(orientation, R_canon_file=Rn, t_canon_file=t, up=Rn[1].copy(), forward=Rn[2].copy())


def unposed_legs(skeleton: Skeleton, roots: dict, lengths: dict) -> dict:
    """Standing leg targets (canonical (3,) each, the levelled frame) for the legs in
    ``roots``: ``skeleton``'s rest leg hung from ``roots[key]`` (the leg root's target),
    scaled so its bones root → toe tip sum to ``lengths[key]`` (mesh units).

    ``skeleton`` is the rest skeleton (+Y up, +Z forward); keys are `LEG_JOINTS`' keys."""
    P = skeleton.world_positions()
    out = {}
    for key, root in roots.items():
        names = LEG_JOINTS[key]
        idx = [skeleton.index(n) for n in names]
        toe = skeleton.children(idx[-1])
        chain = idx + toe[:1]
        rest = float(np.linalg.norm(np.diff(P[chain], axis=0), axis=1).sum())
        k = lengths[key] / rest
        for n, j in zip(names, idx):
            out[n] = np.asarray(root, dtype=np.float64) + k * (P[j] - P[idx[0]])
    return out


def _standing_and_posed(fit: FitResult, orientation: Orientation, floor_y: float):
    """(standing, posed, yaw, root) for a shape ``fit`` made in a levelled frame: the
    skeleton standing on the floor of ``orientation`` (its root at height ``floor_y``
    there, heading ``yaw`` radians about +Y, at ``root`` (3,), canonical), and the same
    bones posed with the trunk where ``fit`` has it (file frame, both)."""

    canon = fit.skeleton_canonical
    r, pel = canon.index("root"), canon.index("pelvis")
    P_L = fit.skeleton.world_positions()
    offset = float(np.linalg.norm(canon.world_positions()[pel] - canon.world_positions()[r]))
    # The root on the floor, in front of the pelvis (as standing) at its bone's length from it.
    p = orientation.to_canonical(P_L[pel])
    dy = min(p[1] - floor_y, offset)
    root_c = np.array([p[0], floor_y, p[2] + np.sqrt(max(offset * offset - dy * dy, 0.0))])
    # Standing: the levelled fit's heading about the vertical, its root on that point.
    fwd = orientation.to_canonical(P_L[canon.index("withers")]) - p
    yaw = float(np.arctan2(fwd[0], fwd[2])) if np.hypot(fwd[0], fwd[2]) > 0 else float(fit.yaw)
    standing = place_skeleton(canon, _T_file_skel(orientation, yaw, root_c))
    S = standing.world_positions()
    posed = turn_subtree(standing, r, shortest_arc(S[pel] - S[r], P_L[pel] - S[r]))
    W_L, W = fit.skeleton.world_rotation_matrices(), posed.world_rotation_matrices()
    posed = turn_subtree(posed, pel, W_L[pel] @ W[pel].T)
    return standing, posed, yaw, root_c


def levelled_fit(mesh: Mesh, skeleton: Skeleton, estimate, kw: dict, *, limbs: Limbs, orientation: Orientation,
                 floor_y: float, matched: bool = True):
    """The shape fit made in the trunk's levelled frame (see the module docstring), or None
    when the trunk reads as level.

    Parameters
    ----------
    mesh : Mesh (file frame). skeleton : the rest Skeleton.
    limbs : `find_limbs` of the mesh in ``orientation``'s canonical frame, legs traced.
    orientation : the mesh's Orientation (+Y up).
    estimate : function (Orientation, given=None) → AutoTargets (the estimate in that frame).
    kw : keyword arguments of the shape fit (`fit_landmarks`); the root's height is freed.
    floor_y : float, the standing root's height in ``orientation``'s canonical frame.
    matched : bool, whether the levelled frame's estimate takes ``limbs`` as its limbs
        (matched where the animal stands; else it matches them in the levelled frame).

    Returns
    -------
    (FitResult, AutoTargets, Orientation of the levelled frame they are in) or None (also
    for ``matched=False`` when the trunk is level: that frame is the standing one). The
    FitResult's ``skeleton`` is posed with the trunk and ``standing`` stands on the
    floor; its ``orientation``, ``T_file_skel``, ``yaw`` and ``translation`` are the
    standing placement's (in ``orientation``).
    """

    tp = trunk_pitch(limbs)
    if tp.level and (not folded_pairs(limbs) or not matched):
        # (A level trunk's frame is the standing one: its limbs matched there are the matched fit's.)
        return None
    lev = levelled(orientation, tp.pitch, mesh)
    if matched:
        w = mesh.welded()
        R = lev.R_canon_file @ orientation.R_canon_file.T
        match_limbs_as(lev.to_canonical(w.vertices), w.faces, orientation.to_canonical(w.vertices), R,
                       lev.t_canon_file - R @ orientation.t_canon_file)
    else:
        forget_limbs(lev.to_canonical(mesh.welded().vertices), mesh.welded().faces)
    est = estimate(lev)
    targets = {n: lev.to_file(p) for n, p in est.targets.items() if skeleton.has(n)}
    weights = {n: est.weights[n] for n in targets}
    roots, lengths = {}, {}
    # The leg roots from the legs' own structure (their heights over this frame's floor
    # measure a standing leg, not a folded one), where the forelegs' lie ahead of the hind
    # legs' (else a leg was found twice or the pairs swapped: the estimate's roots stay).
    found = leg_roots(limbs, lambda p: lev.to_canonical(orientation.to_file(p)))
    for key, names in LEG_JOINTS.items():
        lb = limbs.legs.get(key)
        if lb is None or lb.axis is None or len(lb.axis) < 2 or names[0] not in targets:
            continue
        if key in found:
            targets[names[0]] = lev.to_file(found[key])
        roots[key] = lev.to_canonical(targets[names[0]])
        lengths[key] = project_onto(orientation.to_file(lb.axis), targets[names[0]])[0]
    targets.update({n: lev.to_file(p) for n, p in unposed_legs(skeleton, roots, lengths).items() if n in targets})
    kw = {**kw, "orientation": lev, "root_free": ("x", "y", "z", "yaw"), "root_fixed": {}}
    fit = fit_landmarks(skeleton, targets, weights, **kw)
    standing, posed, yaw, root_c = _standing_and_posed(fit, orientation, floor_y)
    out = dataclasses.replace(fit, skeleton=posed, standing=standing, orientation=orientation,
                              T_file_skel=_T_file_skel(orientation, yaw, root_c), yaw=yaw, translation=root_c)
    return out, est, lev
