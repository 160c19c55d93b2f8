"""Joint targets from the mesh alone (the estimate `fit_auto` then solves eq. 12 against).

Everything is in quadrig's canonical frame (+Y up, +Z forward, floor y = 0), reached
through `detect_orientation`.

1. **Legs, from the structure.** `find_limbs` finds the four legs (whatever the
   pose: a leg raised, folded under a lying body, stretched in a play bow) as the
   lowest branches of a curve skeleton of the mesh. A paw whose sole is on the floor
   moves to the middle of its floor contact. Only when a structural leg ends off the
   floor while the floor shows four paw-sized contacts (or a pair does not mirror)
   does the floor slab decide: split into front and hind at its largest gap and
   into left and right at the midline. From each paw a column of horizontal
   cross-sections is followed upwards (each centred on the previous one) until the
   slab meets the midline: that is the belly, the top of the free leg. The column's
   centres give the paw, wrist and elbow at fractions of the leg height, so the
   joints sit centred in the limb; the hock where the hind leg's back contour bends
   (the calcaneus), the knee just below the leg's top. The paw joint lies on the
   leg's axis just above the sole.
2. **Torso.** Over each leg pair the back's top and the belly bound the body; the
   pelvis is placed at a fraction of that depth, the tail base at a fraction of the
   back's height, the hips and shoulders at a fraction of the body length above the
   belly. The withers sits on the spine's chord from the pelvis to the neck base
   (`SPINE_JOINTS`).
3. **Head, neck and tail**, from geodesic distances on the surface graph. The nose
   is the most forward point above the front legs, the tail tip the rear vertex
   farthest from the torso and off the floor; rings of equal geodesic distance from
   each tip have centroids that trace the head–neck and tail centrelines. Head and
   neck base sit at arc lengths along it; the neck base also at its place on the
   chord from the pelvis to the head and over the front legs (the mean of the three,
   put back on the line). Any target that falls outside the mesh
   slides towards its limb's axis.

Where joints sit relative to these measures is an `AutoConstants` (see its docstring
and `calibrate.py`). Each stage has its module: `estimate_legs` (1), `estimate_torso`
(2), `estimate_neck` (3); this one holds the results, the constants and the order.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from ..geometry import Mesh
from .estimate_legs import _LEGS, _at_height, _leg_joints, _trace_legs
from .estimate_legs import _structure_paws  # noqa: F401  (tests reach the legs' stage through this module)
from .estimate_neck import _head_neck_joints, _head_tail_lines, _head_yaw, _on_line, _straightened, _tail_joints, _yawed
from .estimate_torso import _measure_body, _mid_depth, _on_spine, _torso_frame
from .orient import Orientation, surface_samples

__all__ = ["estimate_targets", "AutoTargets", "AutoConstants", "DEFAULT_CONSTANTS", "TORSO_JOINTS", "SPINE_JOINTS",
           "LEG_JOINTS"]

#: Heights (see `_torso_frame`): the pelvis's, withers' and neck base's a fraction of
#: the body depth between the belly (0) and the back (1); the tail base's a fraction
#: of the back's height above the floor (it sits in the rump, whatever the belly
#: does); the leg roots' (hip, shoulder) their height above the belly in body
#: lengths: a femur or humerus head sits just above the leg's top however deep the
#: body is. Forward offsets scale with the trunk rather than the whole body, whose
#: length a long neck, head or tail adds to.
TORSO_JOINTS = ("pelvis", "hip", "shoulder", "neck_base", "tail_base")
#: Joints placed on a spine chord (`_on_spine`): at a fraction of the chord along it
#: and a fraction of its length perpendicular to it (up, in the midline plane); the
#: withers on the chord from the pelvis to the neck base, the neck base on the chord
#: from the pelvis to the head. A rig's spine joints keep their proportions along it
#: whatever its artist's depth convention (withers 0.73-0.85 of the way on the twelve
#: rigs, where its depth over the front legs spreads over the trunk's whole length).
#: The neck base is the mean of that, its place along the head–neck line
#: (`AutoConstants.neck_arc`) and its place over the front legs (`AutoConstants.torso`),
#: put back on the line: three measures from different references, whose errors differ.
SPINE_JOINTS = ("withers", "neck_base")
#: Leg joints: (fraction of the leg root's height, forward offset from the leg
#: column's centre at that height, fraction of the body length). A standing hind leg's
#: knee sits at `AutoConstants.knee_top` of its leg's top instead, and the hock's
#: fraction applies only to a leg whose back contour shows no bend (`_rear_bend`).
LEG_JOINTS = ("knee", "hock", "elbow", "wrist")
#: `AutoConstants`' fields of (height, forward) pairs, with their joints; and its single numbers.
_PAIR_FIELDS = (("torso", TORSO_JOINTS), ("spine", SPINE_JOINTS), ("leg", LEG_JOINTS))
_NUMBER_FIELDS = ("head_arc", "neck_arc", "paw_lift", "knee_top")


@dataclass(frozen=True)
class AutoConstants:
    """Where `fit_auto` places joints relative to what it measures on the mesh.

    The defaults are the medians (rounded) of the same measures on the twelve artist
    rigs of ``../shared/models`` (Quaternius CC0, Fox): `measure_constants` measures
    them on one rig and `calibrate_constants` takes their medians, so
    `benchmarks/bench_fit.py` reports a leave-one-out figure too (calibrated on 11
    rigs, tested on the 12th). A constant fewer than `MIN_RIGS` rigs measure keeps
    its default: the wrist (only the Fox maps one) sits at the reference dog's own
    ratio, 0.2 of the shoulder's height (its knee 0.64, hock 0.26, elbow 0.64).

    Attributes
    ----------
    torso : dict name (`TORSO_JOINTS`) → (height, forward offset / trunk length); the
        height as `TORSO_JOINTS` says (a fraction of the body depth above the belly,
        of the back's height for the tail base, of the body length above the belly for
        the hip and shoulder).
    spine : dict name (`SPINE_JOINTS`) → (fraction of its chord along it, fraction of
        the chord's length above it), see `_on_spine`; the withers' chord runs from the
        pelvis to the neck base, the neck base's from the pelvis to the head.
    leg : dict name (`LEG_JOINTS`) → (fraction of the leg root's height, forward offset
        from the leg column / body length); the hock's height used only for a straight
        leg (its bend gives the hock), the knee's for a folded one (see ``knee_top``).
    head_arc : float, the head joint's arc length behind the nose along the head–neck
        centreline, fraction of the body length.
    neck_arc : float, the neck base's place on that centreline between the head joint
        (0) and the point nearest the body's mid-depth above the front legs (1).
    paw_lift : float, height of the paw joints above the floor, fraction of the mesh
        height (inside the paw rather than on its sole).
    knee_top : float, a standing hind leg's knee height, fraction of the leg's top (the
        belly over it): the stifle sits just below the flank's fold.
    """

    torso: dict = dataclasses.field(default_factory=lambda: {
        "pelvis": (0.56, 0.146), "hip": (0.073, 0.099),
        "shoulder": (0.069, 0.0), "neck_base": (0.63, 0.139), "tail_base": (0.91, 0.013)})
    spine: dict = dataclasses.field(default_factory=lambda: {"withers": (0.76, -0.13), "neck_base": (0.75, -0.14)})
    leg: dict = dataclasses.field(default_factory=lambda: {
        "knee": (0.73, 0.107), "hock": (0.43, -0.027), "elbow": (0.53, 0.018), "wrist": (0.2, 0.0)})
    head_arc: float = 0.21
    neck_arc: float = 0.6
    paw_lift: float = 0.024
    knee_top: float = 0.92

    def __post_init__(self):
        for field, names in _PAIR_FIELDS:
            d = getattr(self, field)
            if not isinstance(d, dict) or set(d) != set(names):
                raise ValueError(f"{field}: expected a dict with keys {list(names)}, got {d!r:.120}")
            for k, v in d.items():
                try:
                    ok = len(v) == 2 and all(np.isfinite(float(x)) for x in v)
                except (TypeError, ValueError):
                    ok = False
                if not ok:
                    raise ValueError(f"{field}[{k!r}]: expected two finite numbers, got {v!r}")
        for field in _NUMBER_FIELDS:
            v = getattr(self, field)
            if not (isinstance(v, (int, float)) and np.isfinite(v)):
                raise ValueError(f"{field}: expected a finite number, got {v!r}")


DEFAULT_CONSTANTS = AutoConstants()
_WEIGHTS = {
    "pelvis": 1.0, "withers": 0.5, "head": 1.0, "neck_base": 0.5, "nose": 0.5,
    "tail_base": 0.5, "tail_2": 0.3, "tail_tip": 0.3,
    "shoulder": 1.0, "elbow": 0.5, "wrist": 0.5, "front_paw": 1.0,
    "hip": 1.0, "knee": 0.5, "hock": 0.5, "hind_paw": 1.0,
}


#: Joints of the head that a head turned aside has straightened into the midline plane.
HEAD_TURNED = ("nose", "head")


@dataclass(frozen=True)
class AutoTargets:
    """Targets estimated from the mesh, in the canonical frame (+Y up, +Z forward, floor 0).

    Attributes
    ----------
    targets : dict semantic name → (3,) float64, mesh units.
    weights : dict semantic name → float.
    leg_tops : dict leg ("front_l", …) → float, belly height above each paw.
    body_length : float, extent along the forward axis (mesh units).
    height : float, extent along the up axis.
    head_line, tail_line : (K, 3) float64 centrelines from the nose / tail tip inwards.
    samples : (n, 3) float64 surface samples, canonical frame.
    body : dict of the torso measurements: "belly_hind", "back_hind", "z_hind",
        "belly_front", "back_front", "z_front" (canonical heights and z, mesh units).
    leg_columns : dict leg ("front_l", …) → (K, 5) float64 rows (height, x, z, radius,
        rear z) of the leg's traced cross-sections, from the paw up to the belly; rear z
        is a section's hindmost point (the leg's back contour).
    head_pivot : (3,) float64, head_yaw : float radians. A head turned aside (its
        snout straightened into the midline plane falls outside the mesh) has its
        "nose" and "head" targets (`HEAD_TURNED`) straightened: they are where the turned
        head's are after turning them by ``-head_yaw`` about the vertical axis through
        ``head_pivot`` (the head–neck line's point at the neck base). ``head_yaw`` is
        0.0 for a head not turned aside; (None, 0.0) when not estimated.
    """

    targets: dict
    weights: dict
    leg_tops: dict
    body_length: float
    height: float
    head_line: np.ndarray
    tail_line: np.ndarray
    body: dict
    samples: np.ndarray
    leg_columns: dict
    head_pivot: np.ndarray | None = None
    head_yaw: float = 0.0


#: Leg joints below the root, which sit in their leg's column of cross-sections.
_FRONT_LEG, _HIND_LEG = ("elbow", "wrist", "front_paw"), ("knee", "hock", "hind_paw")


def _side(name: str) -> tuple[str, str]:
    """(base name, side ``"l"``/``"r"``, or ``""`` for a midline joint) of a joint name."""
    return (name[:-2], name[-1]) if name.endswith(("_l", "_r")) else (name, "")


def _leg_column(est: "AutoTargets", base: str, side: str):
    """The leg column (rows of height, x, z, radius; canonical) that leg joint ``base``
    on ``side`` sits in, or None for a joint that is not below a leg root."""
    if base in _FRONT_LEG:
        return est.leg_columns[f"front_{side}"]
    if base in _HIND_LEG:
        return est.leg_columns[f"hind_{side}"]
    return None


def _pull_inside(mesh: Mesh, orientation: Orientation, targets: dict, anchors: dict) -> None:
    """Move each target that lies outside the mesh towards its anchor until it is inside (in place)."""
    names = list(targets)
    P = np.array([targets[n] for n in names])
    inside = mesh.contains(orientation.to_file(P))
    if inside.all():
        return
    fr = np.linspace(0.1, 1.0, 10)
    bad = [n for n, ok in zip(names, inside) if not ok]
    path = np.concatenate([targets[n] + fr[:, None] * (anchors[n] - targets[n]) for n in bad])
    ok = mesh.contains(orientation.to_file(path)).reshape(len(bad), len(fr))
    for k, n in enumerate(bad):
        hit = np.flatnonzero(ok[k])
        if len(hit):  # a little past the surface, so the joint is not on the skin
            f = min(1.0, fr[hit[0]] + 0.1)
            targets[n] = targets[n] + f * (anchors[n] - targets[n])


# -- estimation -------------------------------------------------------------------------
def estimate_targets(mesh: Mesh, orientation: Orientation, samples: int = 8000,
                     constants=DEFAULT_CONSTANTS, given: dict | None = None) -> AutoTargets:
    """Estimate semantic joint targets from the geometry (see the module docstring).

    Parameters
    ----------
    mesh : Mesh, file frame. orientation : Orientation of that mesh.
    samples : int, surface samples used for slicing.
    constants : AutoConstants, where joints sit relative to the measured geometry; or a
        function of the measures (an AutoTargets without targets) that returns them.
    given : optional dict semantic name → (3,) known position (canonical frame, mesh
        units; landmarks): the estimate takes them for those joints, and the joints
        placed relative to them follow (the withers on the spine from the pelvis to the
        neck base, the neck base along the head–neck line from the head, a leg's joints
        at fractions of its given root's height and moved sideways with its given paw).

    Returns
    -------
    AutoTargets in the canonical frame.

    Raises
    ------
    ValueError for a mesh flat along an axis (no paws on the floor is not an error:
    the paws then come from the structure, see `_structure_paws`).
    """
    w = mesh.welded()
    V = orientation.to_canonical(w.vertices)
    F = w.faces
    S, fi, bary = surface_samples(V, F, samples, with_faces=True)
    H = float(S[:, 1].max())
    L = float(np.ptp(S[:, 2]))
    W = float(np.ptp(S[:, 0]))
    label = f"mesh {mesh.path or '(arrays)'!r}"
    if not (H > 0 and L > 0 and W > 0):
        raise ValueError(f"{label}: flat along an axis (extents {W:g}, {H:g}, {L:g}); expected a 3D body")

    # 1. Legs, from the mesh's structure (`find_limbs`), whatever their pose.
    legs = _trace_legs(V, F, S, W, L, H)
    # 2. Torso: the trunk over each leg pair, joints at `constants.torso` fractions of it.
    body = _measure_body(S, legs, L, W, H)
    z_h, z_f = body["z_hind"], body["z_front"]
    # 3. Head, neck and tail: geodesic centrelines (their joints placed below).
    head_line, tail_line, nose_v, tail_v = _head_tail_lines(V, F, S, fi, bary, legs, body, L, H)
    tops = {k: v[2] for k, v in legs.items()}
    columns = {k: v[1] for k, v in legs.items()}
    if callable(constants):  # constants that depend on the measures (no targets yet)
        constants = constants(AutoTargets({}, {}, tops, L, H, head_line, tail_line, body, S, columns))
    if not isinstance(constants, AutoConstants):
        raise TypeError(f"constants: expected AutoConstants (or a function giving them), got {type(constants).__name__}")
    t = {}

    def torso(name):
        base, unit, z, trunk = _torso_frame(body, name, L)
        fy, fz = constants.torso[name]
        return base + fy * unit, z + fz * trunk

    given = {n: np.asarray(p, dtype=np.float64) for n, p in (given or {}).items()}
    for name in ("pelvis", "neck_base", "tail_base"):
        y, z = torso(name)
        t[name] = given.get(name, np.array([0.0, y, z]))
    for part, front, left in _LEGS:
        s = "l" if left else "r"
        names = ("shoulder", "elbow", "wrist", "front_paw") if front else ("hip", "knee", "hock", "hind_paw")
        root = f"{names[0]}_{s}"  # a given leg root: the joints below sit at fractions of its height
        joints = _leg_joints(legs[f"{part}_{s}"], names, tuple(given[root][1:]) if root in given else torso(names[0]),
                             constants.leg, constants.paw_lift, constants.knee_top, L, H)
        paw = f"{names[3]}_{s}"
        if paw in given:
            # A given paw says where its rig puts the leg's axis across the body: the joints
            # above it keep the leg's shape, moved sideways with it.
            dx = float(given[paw][0] - joints[names[3]][0])
            joints = {n: p + [dx, 0.0, 0.0] for n, p in joints.items()}
        t.update({f"{n}_{s}": p for n, p in joints.items()})

    # 3. Head, neck and tail joints along the centrelines.
    nb_torso = t["neck_base"].copy()
    # The shape holds the head in the midline plane: a head turned aside is straightened
    # about the neck base (arc lengths kept) for its targets, and the pose stage turns it back.
    pivot, yaw = _head_yaw(head_line, nb_torso)
    straight = _straightened(head_line, pivot, yaw)
    if len(straight) < 2 or mesh.contains(orientation.to_file(straight[1:2]))[0]:
        # The mesh holds the head where the straightened one is: not turned aside.
        yaw, straight = 0.0, head_line
    t.update({n: p for n, p in _head_neck_joints(straight, V[nose_v], t["neck_base"], body, constants.head_arc,
                                                 constants.neck_arc, L, given.get("head")).items()
              if n not in given})
    t.update({n: given[n] for n in ("nose", "head") if n in given})
    if "neck_base" not in given:
        nb_chord = _on_spine(t["pelvis"], t["head"], *constants.spine["neck_base"])
        t["neck_base"] = _on_line(straight, (t["neck_base"] + nb_chord + nb_torso) / 3)
    # The scapulae's top is above the shoulder joints and not far from them along the
    # body, whatever the spine does (a play bow, legs matched the wrong way).
    sh = 0.5 * (t["shoulder_l"] + t["shoulder_r"])
    w = _on_spine(t["pelvis"], t["neck_base"], *constants.spine["withers"])
    t["withers"] = np.array([0.0, max(w[1], sh[1]), float(np.clip(w[2], sh[2] - 0.15 * L, sh[2] + 0.15 * L))])
    t.update({n: p for n, p in given.items() if n in t})
    t.update(_tail_joints(tail_line, V[tail_v], t["tail_base"]))
    # The skeleton's head and tail bend only in the midline plane: targets off it (a
    # tail tip found on a haunch, a snout turned aside) would shift the whole fit.
    # The straightened head's targets are kept inside the mesh where the head is.
    turned = [n for n in HEAD_TURNED if n in t and n not in given]
    t.update({n: _yawed(t[n], pivot, yaw) for n in turned})
    for n in ("nose", "tail_2", "tail_tip"):
        if n in t and n not in turned:
            t[n] = t[n] * [0.0, 1.0, 1.0]

    # Every target inside the mesh: one that is not slides towards an anchor that is
    # (its leg column's centre at the same height, or the torso's midline).
    anchors = {}
    for part, front, left in _LEGS:
        sfx = "l" if left else "r"
        rows = legs[f"{part}_{sfx}"][1]
        for n in (_FRONT_LEG if front else _HIND_LEG):
            xz = _at_height(rows, t[f"{n}_{sfx}"][1])
            anchors[f"{n}_{sfx}"] = np.array([xz[0], t[f"{n}_{sfx}"][1], xz[1]])
    mid_y = _mid_depth(body)
    for n, q in t.items():
        anchors.setdefault(n, np.array([0.0, mid_y, float(np.clip(q[2], min(z_h, z_f), max(z_h, z_f)))]))
    _pull_inside(mesh, orientation, t, anchors)
    t.update({n: _yawed(t[n], pivot, -yaw) * [0.0, 1.0, 1.0] for n in turned})

    weights = {}
    for n in t:
        weights[n] = _WEIGHTS[_side(n)[0]]
    return AutoTargets(t, weights, tops, L, H, head_line, tail_line, body, S, columns, pivot, yaw)
