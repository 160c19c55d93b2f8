"""Refits that bring joints found outside the mesh back inside, centred in their limb.

A semantic joint that ends outside the mesh gets a new target inside, with a weight
that grows every round (`_inside_rounds`). The rules, in `fit_auto`'s order: the
middle of the chord from the joint through its limb's axis (leg column, head or tail
centreline, torso midline), with only the parameters local to that joint free and
then with all free; the centroid of the surface around the joint; the nearest point
of its limb's axis that is inside.

After the pose stage (`pose_to_mesh`), `inside_posed` moves the leg joints the posed
skeleton still leaves outside, by rotations only: a joint between two others swings
about the line through them, a paw turns about its ankle.
"""

from __future__ import annotations

import dataclasses
from typing import Callable, NamedTuple

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from ..geometry import Mesh
from ..skeleton import SEMANTIC_JOINTS, Skeleton, mirror_name
from .errors import joint_errors
from .estimate import HEAD_TURNED, AutoTargets, _at_height, _leg_column, _mid_depth, _side
from .landmarks import FitResult, fit_landmarks
from .orient import Orientation
from .bones import LEG_CHAINS, shortest_arc, turn_subtree

#: Refits that pull joints found outside the mesh back in: at most this many rounds
#: per rule, the new targets with this weight factor; the second rule targets the
#: centroid of the surface within this fraction of the body length.
_INSIDE_ROUNDS, _INSIDE_WEIGHT, _CENTRE_RADIUS = 5, 3.0, 0.06
#: Rounds in a row that bring no joint inside after which a local rule gives up (its
#: few parameters are at a bound or cannot reach the targets; the next rule frees all).
_LOCAL_STALL = 2
#: Points tested along each chord of the first rule.
_CHORD_SAMPLES = 21
#: Parameters that move a joint without moving the joints around it much (the paw
#: and the leg root stay when an ankle angle or a bone share changes): the first
#: inside rule frees only these. Spine joints have none (every parameter is free).
_FRONT_LOWER = ("front_ankle_angle", "metacarpus_ratio", "humerus_ratio")
_HIND_LOWER = ("ankle_angle", "metatarsus_ratio", "femur_ratio")
_TAIL = ("tail_length", "tail_curl", "tail_pitch")
_LOCAL = {
    "elbow": _FRONT_LOWER, "wrist": _FRONT_LOWER, "knee": _HIND_LOWER, "hock": _HIND_LOWER,
    "front_paw": _FRONT_LOWER + ("front_reach", "front_stance_width", "front_splay"),
    "hind_paw": _HIND_LOWER + ("hind_reach", "hind_stance_width", "hind_splay"),
    "shoulder": ("shoulder_drop", "shoulder_forward", "front_splay"),
    "hip": ("hip_drop", "hip_forward", "hind_splay"),
    "nose": ("head_length", "neck_bend", "neck_pitch"), "head": ("neck_length", "head_length", "neck_bend", "neck_pitch"),
    "tail_base": _TAIL + ("tail_drop", "tail_back"), "tail_2": _TAIL, "tail_tip": _TAIL,
}
#: Semantic joints on a centreline (see `_joint_line`), and which one.
_ON_CENTRELINE = {"nose": "head", "head": "head", "neck_base": "head", "tail_base": "tail", "tail_tip": "tail"}
#: The leg joints below the roots: the pose stage lays them along their limb.
_POSED = frozenset(n for chain in LEG_CHAINS.values() for n in chain[1:])
#: `inside_posed`: a joint swings at most this far (radians) from where the pose put it,
#: tried at this many angles each way.
_SWING, _SWING_STEPS = 0.5 * np.pi, 24
#: `inside_posed`'s refold tries the ankle at this many places round the circle where its bones meet.
_RING = 12


def _in_plane(name: str, p: np.ndarray) -> np.ndarray:
    """``p`` (canonical) for joint ``name``: moved onto the midline plane x = 0 for a
    midline joint (the spine, head and tail bend in that plane only), else as it is."""
    return p if _side(name)[1] else p * [0.0, 1.0, 1.0]


def _joint_line(est: AutoTargets, base: str) -> np.ndarray | None:
    """The centreline (K, 3) that joint ``base`` (unsided name) sits on: the head–neck
    line for the nose, head and neck base, the tail line for the tail base and tip;
    None for the other joints."""
    part = _ON_CENTRELINE.get(base)
    return None if part is None else est.head_line if part == "head" else est.tail_line


def _limb_axis_point(est: AutoTargets, name: str, p: np.ndarray) -> tuple[np.ndarray, bool]:
    """A point on the axis of the limb that joint ``name`` belongs to, near ``p`` (canonical).

    Leg joints: the leg column's centre at p's height. Head, neck and tail joints: the
    nearest point of their centreline. Leg roots and the torso: the midline (x = 0)
    at p's height and z. The flag says whether the axis runs through the limb's
    middle (a chord through it is centred there) or is the torso's midline.
    """
    base, side = _side(name)
    rows = _leg_column(est, base, side)
    if rows is not None:
        xz = _at_height(rows, p[1])
        return np.array([xz[0], p[1], xz[1]]), True
    line = _joint_line(est, base)
    if line is not None and len(line):
        return line[int(np.argmin(np.linalg.norm(line - p, axis=1)))], True
    return np.array([0.0, p[1], p[2]]), False


def _nearest_axis_inside(mesh: Mesh, orientation: Orientation, est: AutoTargets, joints: dict) -> dict:
    """For each joint (name → canonical p), the nearest point of its limb's axis that is inside.

    The axis: the leg column's centres (leg joints), the head–neck or tail centreline
    (on the midline), or for the spine the midline points at the torso's mid-depth.
    Used when a chord through p never enters the mesh (a nose fitted above a lowered
    head). Joints whose axis has no point inside are left out.
    """
    names, cands = list(joints), []
    b = est.body
    mid_y = _mid_depth(b)
    spine = np.column_stack([np.zeros(9), np.full(9, mid_y), np.linspace(b["z_hind"], b["z_front"], 9)])
    for n in names:
        base, side = _side(n)
        rows = _leg_column(est, base, side)
        line = _joint_line(est, base)
        if rows is not None:
            c = rows[:, [1, 0, 2]]
        elif line is not None:
            c = line * [0.0, 1.0, 1.0]
        else:
            c = spine
        cands.append(c if len(c) else spine)
    if not names:
        return {}
    ok = mesh.contains(orientation.to_file(np.concatenate(cands)))
    out, k = {}, 0
    for n, c in zip(names, cands):
        inside = c[ok[k:k + len(c)]]
        k += len(c)
        if len(inside):
            out[n] = inside[int(np.argmin(np.linalg.norm(inside - joints[n], axis=1)))]
    return out


def _centred_inside(mesh: Mesh, orientation: Orientation, est: AutoTargets, joints: dict) -> dict:
    """Targets for joints found outside the mesh, ``joints`` name → canonical position p.

    For each: the middle of the first inside stretch of the line from p through its
    limb's axis and as far again beyond (a chord across the limb, so the point is
    centred in it); for the torso, of the line from p to the midline (halfway
    between skin and midline). Joints whose line never enters the mesh are left out.
    One containment query for all of them (the winding number costs points × faces).
    """
    names, lines = list(joints), []
    f = np.linspace(0.0, 1.0, _CHORD_SAMPLES)
    for n in names:
        axis, through = _limb_axis_point(est, n, joints[n])
        # A midline joint's chord runs in the midline plane, where its target must lie.
        p, axis = _in_plane(n, joints[n]), _in_plane(n, axis)
        lines.append(p + (2.0 if through else 1.0) * f[:, None] * (axis - p))
    if not names:
        return {}
    ok = mesh.contains(orientation.to_file(np.concatenate(lines))).reshape(len(names), -1)
    out = {}
    for n, line, row in zip(names, lines, ok):
        hit = np.flatnonzero(row)
        if len(hit):
            k0 = k1 = hit[0]
            while k1 + 1 < len(row) and row[k1 + 1]:
                k1 += 1
            out[n] = line[(k0 + k1) // 2]
    return out


def _local_refit(kw: dict, fit: FitResult, joints) -> dict:
    """Solver options that move only the parameters local to ``joints`` (see `_LOCAL`).

    The placement stays where ``fit`` put it and only the union of the joints' local
    parameters is free, so pulling a wrist or a tail tip back inside does not shift
    the rest of the skeleton. A joint without a local set (the spine) frees them all.
    """
    free = set()
    for n in joints:
        local = _LOCAL.get(_side(n)[0])
        if local is None:
            return kw
        free.update(local)
    tr = fit.translation
    return dict(kw, free=tuple(sorted(free)), root_free=(),
                root_fixed={"x": float(tr[0]), "y": float(tr[1]), "z": float(tr[2]), "yaw": float(fit.yaw)})


class _Stage(NamedTuple):
    """What every inside round needs: the solve it redoes and how it tests the result."""

    skeleton: Skeleton
    outside: Callable  # FitResult -> [names of the semantic joints outside the mesh]
    targets: dict  # the estimate's targets and the landmarks, file frame
    marks: dict  # landmark name -> its weight
    orient: Orientation
    kw: dict  # the fit_landmarks options
    solved: dict  # refits already solved: `_refit`'s key -> FitResult


def _refit(stage: _Stage, targets: dict, weights: dict, init, kw: dict) -> FitResult:
    """`fit_landmarks` of ``targets`` / ``weights`` from ``init`` with options ``kw``, solved
    once per stage: two rules can propose the same targets and weights from the same
    fit (a local rule whose joints have no local parameters frees them all), and the
    solve is a pure function of them."""
    key = (tuple((n, np.asarray(targets[n], dtype=np.float64).tobytes(), weights.get(n)) for n in targets), np.array(init.to_vector()).tobytes(),
           kw.get("free"), kw.get("root_free"), tuple(sorted(kw.get("root_fixed", {}).items())))
    fit = stage.solved.get(key)
    if fit is None:
        # A refit stays in the basin the shape fit's restarts chose (no restarts of its own).
        fit = stage.solved[key] = fit_landmarks(stage.skeleton, targets, weights, init=init, restarts=False, **kw)
    return fit


class _State(NamedTuple):
    """A fit, the joints it leaves outside and the targets and weights it was solved for."""

    fit: FitResult
    out: list
    targets: dict
    weights: dict


def _inside_rounds(stage: _Stage, start: _State, propose, mirror: bool, local: bool) -> _State:
    """Refit from ``start`` so that fewer joints end outside the mesh; returns the best state.

    Each round gives every joint still outside the target ``propose({name: p})[name]``
    (p its canonical position; a missing name leaves it) and multiplies its weight by
    `_INSIDE_WEIGHT`; with ``mirror`` its mirror joint gets the mirrored target, so the
    fit stays symmetric. A landmark keeps its weight's ratio to the heaviest inside
    target, so the user's joints stay where they were put. With ``local`` only the
    parameters local to the joints whose targets moved move (`_local_refit`), and the
    rounds stop after `_LOCAL_STALL` in a row that bring no joint inside. Targets and
    weights accumulate over at most `_INSIDE_ROUNDS` rounds (a target proposed again
    gets a heavier weight); the state with the fewest joints outside wins (ties: the
    earlier).
    """
    best = state = start
    stalled = 0  # rounds in a row that brought no joint inside
    for _ in range(_INSIDE_ROUNDS):
        if not state.out:
            break
        P = stage.orient.to_canonical(np.array([state.fit.skeleton.position(n) for n in state.out]))
        proposed = propose(dict(zip(state.out, P)))
        if not proposed:
            break
        t2, w2 = dict(state.targets), dict(state.weights)
        grown = set()  # each weight grows once a round, a mirrored pair's too
        for n, q in proposed.items():
            pairs = [(n, q)]
            if mirror and _side(n)[1]:
                pairs.append((mirror_name(n), q * [-1.0, 1.0, 1.0]))
            for m, qm in pairs:
                if stage.skeleton.has(m) and m not in stage.marks:  # a landmark is never moved
                    t2[m] = stage.orient.to_file(qm)
                    if m not in grown:
                        w2[m] = max(w2.get(m, 0.0), 1.0) * _INSIDE_WEIGHT
                        grown.add(m)
        moved = [n for n in t2 if n not in stage.targets or not np.array_equal(t2[n], stage.targets[n])]
        kw = _local_refit(stage.kw, state.fit, moved) if local else stage.kw
        fit = _refit(stage, t2, w2, state.fit.params, kw)
        before = len(state.out)
        state = _State(fit, stage.outside(fit), t2, w2)
        if len(state.out) < len(best.out):
            best = state
        stalled = stalled + 1 if len(state.out) >= before else 0
        if local and stalled >= _LOCAL_STALL:
            break  # heavier weights on the local parameters bring no joint in
    return best


def inside_refit(mesh: Mesh, skeleton: Skeleton, fit: FitResult, targets: dict, weights: dict, est: AutoTargets,
                 orient: Orientation, kw: dict, keep=()) -> FitResult:
    """``fit`` refitted so that fewer semantic joints end outside ``mesh``.

    Parameters
    ----------
    mesh : Mesh in the file frame; skeleton : the rest Skeleton that ``fit`` was solved for.
    fit : FitResult of `fit_landmarks` against ``targets`` / ``weights`` (file frame, mesh units).
    est : AutoTargets (canonical frame) that the targets came from; orient : its Orientation.
    kw : the `fit_landmarks` options of that solve.
    keep : names of joints left where they are, inside or not (the user's landmarks).

    Four rules in turn (`_inside_rounds` each), from the best fit so far: the chord
    middle with the local parameters free and mirrored, the chord middle with all
    free, the surface centroid, the nearest inside point of the limb's axis. A rule's
    fit is kept when it leaves fewer joints outside (ties: the earlier). The last two
    move only joints the pose stage does not (`_POSED`): a leg joint that the chords
    cannot bring inside belongs to a leg the shape fit cannot hold (raised, folded,
    stretched), which `pose_to_mesh` lays along its limb and `inside_posed` checks.
    """
    # A head turned aside is outside the mesh until the pose stage turns it: its
    # straightened targets stay (`AutoTargets.head_yaw`).
    keep = tuple(keep) + (HEAD_TURNED if est.head_yaw else ())
    names = [n for n in SEMANTIC_JOINTS if skeleton.has(n) and n not in keep]

    def outside(f):
        P = np.array([f.skeleton.position(n) for n in names])
        return [n for n, ok in zip(names, mesh.contains(P)) if not ok]

    tree = cKDTree(est.samples)

    def centroid(joints):
        # The centroid of the surface around each joint, when it is inside.
        q = {}
        for n, p in joints.items():
            near = tree.query_ball_point(p, _CENTRE_RADIUS * est.body_length)
            if len(near) >= 8:
                q[n] = _in_plane(n, est.samples[near].mean(axis=0))
        ok = mesh.contains(orient.to_file(np.array(list(q.values())))) if q else []
        return {n: v for (n, v), inside in zip(q.items(), ok) if inside}

    def centred(joints):
        return _centred_inside(mesh, orient, est, joints)

    def on_axis(joints):
        return _nearest_axis_inside(mesh, orient, est, joints)

    def unposed(propose):
        return lambda joints: propose({n: p for n, p in joints.items() if n not in _POSED})

    rules = ((centred, True, True), (centred, True, False), (unposed(centroid), False, False),
             (unposed(on_axis), True, False))
    stage = _Stage(skeleton, outside, targets, {n: weights[n] for n in keep}, orient, kw, {})
    best = _State(fit, outside(fit), targets, weights)
    carry = False
    while best.out:
        start = best
        for propose, mirror, local in rules:
            if not best.out:
                break
            # The first pass runs each rule from the best fit with the estimate's targets;
            # a later one from the best state with its targets, so that a joint an earlier
            # rule brought inside keeps its inside target.
            state = _inside_rounds(stage, best if carry else best._replace(targets=targets, weights=weights),
                                   propose, mirror, local)
            if len(state.out) < len(best.out):
                best = state
        if len(best.out) >= len(start.out):
            break
        carry = True
    return best.fit


def _swing_angles() -> np.ndarray:
    """The angles a joint is tried at (`_SWING`, `_SWING_STEPS`), 0 first, then nearest first."""
    a = np.linspace(_SWING / _SWING_STEPS, _SWING, _SWING_STEPS)
    return np.concatenate([[0.0], np.ravel(np.column_stack([a, -a]))])


def _swings(P: np.ndarray, k: int) -> Rotation:
    """Rotations about the line from P[k − 1] to P[k + 1] (leg chain P (4, 3), root first)
    that move joint k and keep its bones' lengths and every other joint; nearest first."""
    axis = P[k + 1] - P[k - 1]
    return Rotation.from_rotvec(np.outer(_swing_angles()[1:], axis / np.linalg.norm(axis)))


def _turns(P: np.ndarray, k: int) -> Rotation:
    """Rotations about joint P[k − 1] that turn its bone to joint k (the paw: k = 3 of the
    leg chain P (4, 3)) about two axes normal to the bone and both; nearest first."""
    b = P[k] - P[k - 1]
    b = b / np.linalg.norm(b)
    e1 = np.cross(b, [1.0, 0.0, 0.0] if abs(b[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(b, e1)
    g1, g2 = np.meshgrid(_swing_angles(), _swing_angles(), indexing="ij")
    order = np.argsort(np.hypot(g1, g2).ravel(), kind="stable")[1:]
    return Rotation.from_rotvec(g1.ravel()[order, None] * e1 + g2.ravel()[order, None] * e2)


def _pick(ok: np.ndarray, depth: np.ndarray) -> int | None:
    """The first (nearest) candidate that ``ok`` (M,) allows whose ``depth`` (M,) is at
    least half the deepest allowed one's; None when none is allowed."""
    if not ok.any():
        return None
    d = np.where(ok, depth, -np.inf)
    return int(np.flatnonzero(ok & (d >= 0.5 * d.max()))[0])


def _place_chain(sk: Skeleton, idx: list, Q: np.ndarray) -> Skeleton:
    """``sk`` with the chain joints idx moved to Q (len(idx), 3), each at its bone's length
    from the one before, by local rotations: each bone turns onto its new direction, and
    the last joint's subtree turns back to its world orientation (what hangs below stays)."""
    W_last = sk.world_rotation_matrices()[idx[-1]]
    for k in range(len(idx) - 1):
        P = sk.world_positions()
        sk = turn_subtree(sk, idx[k], shortest_arc(P[idx[k + 1]] - P[idx[k]], Q[k + 1] - Q[k]))
    return turn_subtree(sk, idx[-1], W_last @ sk.world_rotation_matrices()[idx[-1]].T)


def _refolds(P: np.ndarray, contains=None):
    """Places (E, W), each (M, 3), for the upper joint and the ankle of the leg chain P
    (4, 3) that keep the root, the paw and every bone's length: the upper joint turned
    about the root (`_turns`), the ankle at `_RING` places on the circle where its two
    bones meet, its own place's side first; ordered by how far both joints move, nearest
    first. Places the bones cannot join are left out, and with ``contains`` ((N, 3) → (N,)
    bool) those where either joint is outside (an upper joint outside is not ringed)."""
    E = P[0] + _turns(P, 1).apply(P[1] - P[0])
    if contains is not None:
        E = E[contains(E)]
    l2, l3 = np.linalg.norm(P[2] - P[1]), np.linalg.norm(P[3] - P[2])
    u = P[3] - E
    d = np.linalg.norm(u, axis=1)
    ok = (d < l2 + l3) & (d > abs(l2 - l3)) & (d > 0)
    E, u, d = E[ok], u[ok] / d[ok, None], d[ok, None]
    a = (d * d + l2 * l2 - l3 * l3) / (2.0 * d)  # the circle of ankles: centre E + a·u, radius r
    r = np.sqrt(np.maximum(l2 * l2 - a * a, 0.0))
    c = E + a * u
    v = P[2] - c
    v = v - (v * u).sum(axis=1, keepdims=True) * u  # towards the ankle's own place, in the circle's plane
    n = np.linalg.norm(v, axis=1, keepdims=True)
    keep = n[:, 0] > 0
    E, u, r, c, e1 = E[keep], u[keep], r[keep], c[keep], v[keep] / n[keep]
    e2 = np.cross(u, e1)
    t = np.arange(_RING) * (2.0 * np.pi / _RING)
    W = c[:, None] + r[:, :, None] * (np.cos(t)[:, None] * e1[:, None] + np.sin(t)[:, None] * e2[:, None])
    E, W = np.repeat(E, _RING, axis=0), W.reshape(-1, 3)
    if contains is not None:
        ins = contains(W)
        E, W = E[ins], W[ins]
    order = np.argsort(np.linalg.norm(E - P[1], axis=1) + np.linalg.norm(W - P[2], axis=1), kind="stable")
    return E[order], W[order]


def inside_posed(mesh: Mesh, fit: FitResult, est: AutoTargets, orient: Orientation, keep=()) -> FitResult:
    """``fit`` (posed by `pose_to_mesh`) with the leg joints below the roots that lie outside
    ``mesh`` moved inside by rotations, so every bone keeps its length.

    Parameters
    ----------
    mesh : Mesh, file frame. fit : FitResult, its ``skeleton`` posed (file frame).
    est : AutoTargets (canonical frame): its surface samples measure depth.
    orient : Orientation of ``est``. keep : joint names not to move (the user's landmarks).

    Each leg chain, from the root down: a joint outside between two others swings about
    the line through them (`_swings`), a paw turns about its ankle (`_turns`); it takes
    the place nearest its own that lies inside and at least half as deep in the mesh as
    the deepest place tried (`_pick`). Where no swing brings a joint in, the upper joint
    and the ankle refold together between the root and the paw (`_refolds`), both
    inside. A joint with no place inside stays. (Turning a joint with what hangs below
    it brought more in, but moved the paws off the floor.) Returns ``fit`` itself when
    no joint moves, else with ``skeleton`` and ``errors`` (against ``fit.targets``) anew.
    """
    sk = fit.skeleton
    keep = set(keep)
    chains = [c for c in LEG_CHAINS.values() if all(sk.has(n) for n in c) and not keep & set(c)]
    if not chains:
        return fit
    out = dict(zip([n for c in chains for n in c[1:]], ~mesh.contains(np.array(
        [sk.position(n) for c in chains for n in c[1:]]))))
    if not any(out.values()):
        return fit
    surface = cKDTree(orient.to_file(est.samples))
    moved = False
    for chain in chains:
        idx = [sk.index(n) for n in chain]
        # Moving one joint leaves the others where they are, so only those outside move.
        for k in (k for k in range(1, len(chain)) if out[chain[k]]):
            P = sk.world_positions()[idx]
            if mesh.contains(P[k:k + 1])[0]:
                continue  # a refold of the joint above brought it in
            last = k + 1 == len(chain)
            R = _turns(P, k) if last else _swings(P, k)
            cand = P[k - 1] + R.apply(P[k] - P[k - 1])
            j = _pick(mesh.contains(cand), surface.query(cand)[0])
            if j is not None:
                Q = P.copy()
                Q[k] = cand[j]
                sk = turn_subtree(sk, idx[k - 1], R[j].as_matrix()) if last else _place_chain(sk, idx[k - 1:k + 2], Q[k - 1:k + 2])
                moved = True
            elif not last:
                # No swing brings it in: both middle joints refold between the root and the paw.
                E, A = _refolds(P, mesh.contains)
                # Both joints move: each must lie at least half as deep as the deepest tried.
                j = _pick(np.ones(len(E), dtype=bool), np.minimum(surface.query(E)[0], surface.query(A)[0])) \
                    if len(E) else None
                if j is not None:
                    sk = _place_chain(sk, idx, np.array([P[0], E[j], A[j], P[3]]))
                    moved = True
    if not moved:
        return fit
    P = sk.world_positions()
    errs = joint_errors({n: P[sk.index(n)] for n in fit.targets}, fit.targets)
    return dataclasses.replace(fit, skeleton=sk, errors=errs, total_sum=errs.total_sum, total_rss=errs.total_rss)
