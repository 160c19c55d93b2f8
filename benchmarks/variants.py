"""Test data with ground truth: the rigged models of ../shared/models posed, bushy-tailed, turned and rescaled.

Run: ``.venv/bin/python benchmarks/variants.py OUT_DIR [--render] [--models NAME ...]``
writes every variant as ``OUT_DIR/<model>.<variant>.obj`` with ``<model>.<variant>.truth.json``
beside it, and with ``--render`` a PNG of three views per variant (the posed artist
skeleton drawn in). Tests import it (``sys.path`` += benchmarks/) and use the arrays.

How the variants are made, each in the model's file frame (the frame of
`quadrig.io.mesh.load_mesh`, +Y up and +Z forward for every rigged model here, but
read from the landmarks, never assumed):

- **Poses** (`POSES`): the artist's own skeleton (``read_rig``: bind transforms and
  skin weights) is posed by rotations about its joints' bind positions and the
  mesh follows by linear blend skinning, so the semantic joints' posed positions
  (mapped through ``*.landmarks.json``) are the ground truth. Rotations are given per
  semantic joint about the animal's lateral, up or forward axis. Quaternius rigs hang
  their feet off IK targets or off the root: a deforming joint outside the body's
  hierarchy is attached to the nearest joint inside it, so the feet follow the legs.
  The posed body is then set at rest (`rest_rotation`): an animal at rest has its centre
  of mass over its floor contacts, so a pose whose centre overhangs them (a sitting
  sheep on its hind paws alone, a lying fox on its tail tip) is tipped about the contacts'
  end it overhangs and rolled over its side-view hull until it rests, truth and joints
  with it; then put back on its floor (lowest vertex at the bind pose's floor).
- **Bushy tails** (`bushy_tail`): every vertex is pushed away from the tail bone
  chain by ``1 + gain · w`` with w its skin weight on the tail joints, after the tail
  is posed horizontal or raised.
- **Extra poses** (`EXTRA_POSES`, `extra_variants`): other angles, the other side, a
  hind leg raised and combined poses, and a mid-stride rescaled by 0.01 and 100, so the
  fit is also judged on poses it was not built on.
- **Trunk poses** (`TRUNK_POSES`): another sitting (hind legs folded less, head turned),
  for the trunk's stage.
- **Turns** (`ROTATIONS_24`): the 24 proper axis-aligned rotations, applied to the
  vertices, the truth and the up/forward axes; **rescaled** copies (`rescaled`).

Models: Quaternius (CC0), Fox (mesh CC0, rig CC BY 4.0 PixelMannen/tomkranis/Khronos);
see each folder's SOURCE.txt.
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from scipy.spatial import ConvexHull
from scipy.spatial.transform import Rotation

from quadrig.io.gltf_read import read_rig
from quadrig.io.mesh import load_mesh

MODELS = Path(__file__).resolve().parents[2] / "shared" / "models"

#: Joint groups of one leg, from the limb root down (names as in ``SEMANTIC_JOINTS``).
LEGS = {side + "_" + end: [f"{j}_{side}" for j in joints]
        for side in ("l", "r")
        for end, joints in (("front", ("shoulder", "elbow", "wrist", "front_paw")),
                            ("hind", ("hip", "knee", "hock", "hind_paw")))}


def _axis_name(v) -> str:
    i = int(np.argmax(np.abs(v)))
    return ("+" if v[i] > 0 else "-") + "xyz"[i]


#: The 24 proper rotations that map axes onto axes, (24, 3, 3) float64; the identity first.
ROTATIONS_24 = np.array(sorted(
    (np.array(p, dtype=np.float64) for p in
     (np.diag(s)[list(perm)] for perm in itertools.permutations(range(3))
      for s in itertools.product((1.0, -1.0), repeat=3))
     if np.isclose(np.linalg.det(p), 1.0)),
    key=lambda R: -float(np.trace(R))))


@dataclass(frozen=True)
class Variant:
    """One test mesh with its ground truth, in its own file frame.

    Attributes
    ----------
    name : str, ``<model>.<variant>`` (file-name safe).
    vertices : (V, 3) float64, mesh units. faces : (F, 3) int64.
    truth : dict semantic joint name → (3,) float64 position (the artist rig's joints).
    up, forward : (3,) float64 unit axes of the animal in this frame.
    joints : (J, 3) float64, every artist joint (posed); parents : (J,) int64, -1 for a root.
    """

    name: str
    vertices: np.ndarray
    faces: np.ndarray
    truth: dict
    up: np.ndarray
    forward: np.ndarray
    joints: np.ndarray
    parents: np.ndarray

    def to_json(self) -> dict:
        return {"variant": self.name,
                "frame": "this file's own frame (as loaded by quadrig.io.mesh.load_mesh)",
                "up": _axis_name(self.up), "forward": _axis_name(self.forward),
                "landmarks": {n: [float(c) for c in p] for n, p in self.truth.items()}}


@dataclass(frozen=True)
class Rig:
    """A rigged model ready to pose: bind pose, weights, body hierarchy and semantic joints (file frame)."""

    model: str
    vertices: np.ndarray
    faces: np.ndarray
    bind: np.ndarray  # (J, 3) bind positions
    parents: np.ndarray  # (J,) effective parents (detached feet attached), -1 for roots
    weights: np.ndarray  # (V, J) dense skin weights
    semantic: dict  # semantic name → rig joint index
    up: np.ndarray
    forward: np.ndarray
    left: np.ndarray

    def descendants(self, j: int) -> np.ndarray:
        """(J,) bool: j and every joint below it."""
        out = np.zeros(len(self.parents), dtype=bool)
        out[j] = True
        changed = True
        while changed:
            nxt = out | np.isin(self.parents, np.flatnonzero(out))
            changed = bool((nxt != out).any())
            out = nxt
        return out


def rigged_models(models_dir: Path = MODELS) -> list[Path]:
    """The GLB files of ``models_dir`` with a ``*.landmarks.json`` beside them, sorted."""
    return sorted(p.with_name(p.name.replace(".landmarks.json", ".glb")) for p in models_dir.glob("*/*.landmarks.json"))


def _ancestors(parents, j):
    out = []
    while j >= 0:
        out.append(j)
        j = parents[j]
    return out


def load_rig(path) -> Rig:
    """Read a rigged GLB and its landmarks file into a `Rig`."""
    path = Path(path)
    mesh = load_mesh(path)
    rig = read_rig(path, mesh, clips=False)
    doc = json.loads(path.with_name(path.stem + ".landmarks.json").read_text())
    index = {n: k for k, n in enumerate(rig.names)}
    semantic = {s: index[a] for s, a in doc["artist_joints"].items() if a in index}
    P = rig.bind_positions()
    parents = rig.parents.copy()
    # The body: the subtree of the lowest common ancestor of the pelvis and the neck base.
    a = set(_ancestors(parents, semantic["pelvis"]))
    top = next(j for j in _ancestors(parents, semantic["neck_base"]) if j in a)
    W = np.zeros((len(mesh.vertices), rig.num_joints))
    np.add.at(W, (np.arange(len(W))[:, None], rig.weights.indices), rig.weights.weights)  # repeated indices add
    deforming = W.sum(axis=0) > 0

    def in_body(j):
        return top in _ancestors(parents, j)

    L = doc["landmarks"]
    left = _snap(np.mean([np.subtract(L[f"{j}_l"], L[f"{j}_r"]) for j in ("shoulder", "hip") if f"{j}_l" in L],
                         axis=0))
    paws = [L[n] for n in ("front_paw_l", "front_paw_r", "hind_paw_l", "hind_paw_r", "wrist_l", "hock_l") if n in L]
    up = _snap(np.subtract(L["pelvis"], np.mean(paws, axis=0)))
    forward = _snap(np.subtract(L["neck_base"], L["pelvis"]))
    side = np.sign(np.round((P - P[semantic["pelvis"]]) @ left, 6))

    def leg_joints():
        out = np.zeros(rig.num_joints, dtype=bool)
        for n in ("shoulder_l", "shoulder_r", "hip_l", "hip_r"):
            out |= [semantic[n] in _ancestors(parents, i) for i in range(rig.num_joints)]
        return out

    above = set(_ancestors(parents, top))
    for j in range(rig.num_joints):
        if deforming[j] and not in_body(j) and j not in above:
            # A foot hung off an IK target or the root: attach its detached subtree's top to
            # the nearest leg joint on its side, so it follows that leg.
            k = j
            while parents[k] >= 0 and parents[k] not in above:
                k = parents[k]
            cand = np.flatnonzero(leg_joints() & (side == side[k]))
            if len(cand) == 0:
                cand = np.flatnonzero([in_body(i) for i in range(rig.num_joints)])
            parents[k] = int(cand[np.argmin(np.linalg.norm(P[cand] - P[k], axis=1))])
    return Rig(path.parent.name, mesh.vertices.copy(), mesh.faces.copy(), P, parents, W, semantic, up, forward, left)


def _snap(v) -> np.ndarray:
    """The signed file axis nearest to v."""
    out = np.zeros(3)
    i = int(np.argmax(np.abs(v)))
    out[i] = np.sign(v[i])
    return out


# -- posing ----------------------------------------------------------------------------
#: Pose name → {semantic joint or "body@<joint>": [(axis, degrees), ...]}. Axes are the
#: animal's: "lat" (+ swings a hanging limb backward and lowers a head), "up" (+ turns the
#: head to the animal's left), "fwd" (roll). "body@hip" rotates the whole body about the
#: hips' midpoint; joints then rotate relative to it. An angle "sit" is the body pitch
#: that plants the forelegs level with the rest of the body (found by bisection within
#: the pose's "plant" range, degrees), "-sit"/"0.5sit" its multiples, "level-sit" lays
#: the tail straight back. The feet a pose does not move stay planted on the floor.
POSES = {
    "standing": {},
    # A trot's diagonal swing: left fore and right hind lifted, the other pair planted.
    "mid_stride": {"shoulder_l": [("lat", -25)], "elbow_l": [("lat", 40)],
                   "hip_r": [("lat", 22)], "knee_r": [("lat", 30)]},
    "leg_raised": {"shoulder_l": [("lat", -40)], "elbow_l": [("lat", 100)]},
    "head_lowered": {"neck_base": [("lat", 55)]},
    "head_turned": {"neck_base": [("up", 50)]},
    "sitting": {"plant": (-85.0, -5.0, "trunk"),
                "body@hip": [("lat", "sit")], "shoulder_l": [("lat", "-sit")], "shoulder_r": [("lat", "-sit")],
                "neck_base": [("lat", "0.5sit")], "tail_base": [("lat", "level-sit")],
                "hip_l": [("lat", -45)], "hip_r": [("lat", -45)], "knee_l": [("lat", 95)], "knee_r": [("lat", 95)],
                "hock_l": [("lat", -50)], "hock_r": [("lat", -50)]},
    "lying": {"shoulder_l": [("lat", 35)], "shoulder_r": [("lat", 35)], "elbow_l": [("lat", -115)],
              "elbow_r": [("lat", -115)], "hip_l": [("lat", -60)], "hip_r": [("lat", -60)],
              "knee_l": [("lat", 120)], "knee_r": [("lat", 120)], "hock_l": [("lat", -60)],
              "hock_r": [("lat", -60)]},
    "play_bow": {"plant": (3.0, 60.0, "hind"),
                 "body@hip": [("lat", "sit")], "hip_l": [("lat", "-sit")], "hip_r": [("lat", "-sit")],
                 "shoulder_l": [("lat", -35)], "shoulder_r": [("lat", -35)], "elbow_l": [("lat", -60)],
                 "elbow_r": [("lat", -60)], "neck_base": [("lat", -30)]},
}


#: Poses beyond the shared set, for what the fit was not built on: other angles, the other
#: side, a hind leg raised, combinations. Same notation as `POSES`.
EXTRA_POSES = {
    # The other diagonal of a trot, reaching further, with the head up.
    "stride_other_head_up": {"shoulder_r": [("lat", -18)], "elbow_r": [("lat", 55)], "hip_l": [("lat", 28)],
                             "knee_l": [("lat", 20)], "neck_base": [("lat", -20)]},
    # A hind leg drawn up and forward (scratching), the others planted.
    "hind_leg_raised": {"hip_r": [("lat", -35)], "knee_r": [("lat", 70)], "hock_r": [("lat", -45)]},
    # The head turned to the right and lowered together.
    "head_turned_lowered": {"neck_base": [("up", -35), ("lat", 30)]},
    # A raised foreleg with the head turned towards it.
    "leg_raised_head_turned": {"shoulder_r": [("lat", -30)], "elbow_r": [("lat", 80)], "neck_base": [("up", -30)]},
}


#: Trunk poses beyond the shared set (`benchmarks/bench_trunk.py`, bench_fit section 8): a
#: sitting with the hind legs folded less (so another sit angle) and the head turned.
TRUNK_POSES = {
    "sitting_other": {"plant": (-85.0, -5.0, "trunk"),
                      "body@hip": [("lat", "sit")], "shoulder_l": [("lat", "-sit")], "shoulder_r": [("lat", "-sit")],
                      "neck_base": [("lat", "0.3sit"), ("up", 25)], "tail_base": [("lat", "level-sit")],
                      "hip_l": [("lat", -25)], "hip_r": [("lat", -25)], "knee_l": [("lat", 70)],
                      "knee_r": [("lat", 70)], "hock_l": [("lat", -40)], "hock_r": [("lat", -40)]},
}


def _leg_chain(rig: Rig, root: str, end: str) -> list:
    """Rig joints from a leg's root joint down to its lowest mapped one (effective hierarchy)."""
    names = LEGS[end]
    mapped = [rig.semantic[n] for n in names if n in rig.semantic]
    j = mapped[-1]
    chain = _ancestors(rig.parents, j)
    r = rig.semantic[root]
    return chain[: chain.index(r) + 1][::-1] if r in chain else [r]


def _joint_for(rig: Rig, name: str):
    """The rig joint that plays semantic joint ``name``; an unmapped elbow/knee/wrist/hock is
    taken from the leg's chain at the same depth (farm rigs map only shoulder/hip and paw)."""
    if name in rig.semantic:
        return rig.semantic[name]
    for end, names in LEGS.items():
        if name in names and names[0] in rig.semantic:
            chain = _leg_chain(rig, names[0], end)
            k = names.index(name)
            return chain[k] if k < len(chain) - 1 else None
    return None


def _limb_vertices(rig: Rig, roots) -> np.ndarray:
    """(V,) bool: vertices weighted mostly (> ½) to the limbs below the semantic joints ``roots``."""
    legs = np.zeros(len(rig.parents), dtype=bool)
    for n in roots:
        legs |= rig.descendants(rig.semantic[n])
    return rig.weights[:, legs].sum(axis=1) > 0.5


def _planted_angle(rig: Rig, pose: dict) -> float:
    """The body pitch (degrees, within ``pose["plant"]``'s range) at which the forelegs' lowest
    point is level with that of the other part it names: "trunk" (no leg: a sitting rump)
    or "hind" (the hind legs); bisection, or the range's nearer end if none."""
    lo, hi, other = pose["plant"]
    front = _limb_vertices(rig, ("shoulder_l", "shoulder_r"))
    hind = _limb_vertices(rig, ("hip_l", "hip_r"))
    rest = hind if other == "hind" else ~(front | hind)

    def gap(a):
        V, _ = pose_rig(rig, pose, a)
        h = V @ rig.up
        return float(h[front].min() - h[rest].min())

    g_lo, g_hi = gap(lo), gap(hi)
    if np.sign(g_lo) == np.sign(g_hi):
        return lo if abs(g_lo) < abs(g_hi) else hi
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        g = gap(mid)
        if np.sign(g) == np.sign(g_lo):
            lo, g_lo = mid, g
        else:
            hi = mid
    return 0.5 * (lo + hi)


def pose_rig(rig: Rig, pose: dict, sit: float | None = None):
    """Pose ``rig`` by ``pose`` (a `POSES` value), the body pitched by ``sit`` degrees (default:
    planted, `_planted_angle`); returns (vertices, joint positions), file frame, on the floor."""
    if sit is None and "plant" in pose:
        sit = _planted_angle(rig, pose)
    axes = {"lat": rig.left, "up": rig.up, "fwd": rig.forward}
    J = len(rig.parents)
    A = np.broadcast_to(np.eye(4), (J, 4, 4)).copy()
    root_T = np.eye(4)

    def angle(a):
        if a == "level-sit":  # the tail laid straight back, whatever the body's pitch
            return -tail_elevation(rig) - sit
        if isinstance(a, str):
            return {"sit": 1.0, "-sit": -1.0, "0.5sit": 0.5, "0.3sit": 0.3}[a] * sit
        return float(a)

    def about(p, rots):
        R = np.eye(3)
        for ax, deg in rots:
            R = Rotation.from_rotvec(np.radians(angle(deg)) * axes[ax]).as_matrix() @ R
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = p - R @ p
        return T

    for name, rots in pose.items():
        if name == "plant":
            continue
        if name.startswith("body@"):
            hip = np.mean([rig.bind[rig.semantic[n]] for n in ("hip_l", "hip_r")], axis=0)
            root_T = about(hip, rots)
            continue
        j = _joint_for(rig, name)
        if j is not None:
            A[j] = about(rig.bind[j], rots)
    # Skinning matrices in hierarchy order: M_j = M_parent @ A_j (rotations about bind positions).
    M = np.empty((J, 4, 4))
    done = np.zeros(J, dtype=bool)
    while not done.all():
        for j in np.flatnonzero(~done):
            p = rig.parents[j]
            if p < 0:
                M[j], done[j] = root_T @ A[j], True
            elif done[p]:
                M[j], done[j] = M[p] @ A[j], True
    S = (rig.weights @ M[:, :3, :].reshape(J, 12)).reshape(-1, 3, 4)
    V = np.einsum("vij,vj->vi", S[:, :, :3], rig.vertices) + S[:, :, 3]
    P = np.einsum("jik,jk->ji", M[:, :3, :3], rig.bind) + M[:, :3, 3]
    drop = float((V @ rig.up).min() - (rig.vertices @ rig.up).min())
    return V - drop * rig.up, P - drop * rig.up


#: Vertices this close to the floor (of the height) touch it, as orient's `SLAB` (the
#: contact slab `align.support_margin` reads): a posed body whose centre of mass is over
#: their hull already rests and is left as it is.
CONTACT_SLAB = 0.04


def surface_centroid(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """(3,) area-weighted centroid of the triangles (the centre of mass of a uniform skin):
    defined for open and multi-part meshes too (four rigs here are not closed), and the
    centre `align.support_margin` judges a floor by."""
    T = V[F]
    a = 0.5 * np.linalg.norm(np.cross(T[:, 1] - T[:, 0], T[:, 2] - T[:, 0]), axis=1)
    return (a[:, None] * T.mean(axis=1)).sum(axis=0) / max(float(a.sum()), 1e-300)


def _overhang(V: np.ndarray, c: np.ndarray, up: np.ndarray, forward: np.ndarray) -> int:
    """How the body of vertices ``V`` (N, 3) with centre of mass ``c`` (3,) stands on the
    floor below unit ``up``: 0 when it rests (``c`` strictly between the foremost and
    hindmost of its floor contacts, the vertices within `CONTACT_SLAB` of the height,
    along ``forward``), +1 when ``c`` overhangs them ahead, −1 behind."""
    h = V @ up
    s = V[h < float(h.min()) + CONTACT_SLAB * float(np.ptp(h))] @ forward
    f = float(c @ forward)
    return 1 if f >= s.max() else -1 if f <= s.min() else 0


def rest_rotation(V: np.ndarray, F: np.ndarray, up: np.ndarray, forward: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The pitch at which mesh (``V`` (N, 3), ``F``) let go on the floor below unit ``up``
    comes to rest: (R (3, 3), t (3,)), x ↦ R @ x + t; ``forward`` (3,) ⟂ ``up``.

    Seen from the side, a rigid body at rest lies on an edge of its outline's convex hull
    with its centre of mass (`surface_centroid`) over the contacts there (`_overhang`).
    The body as posed is kept (R = I, t = 0) when it rests so; otherwise it tips about its
    contacts' end that the centre overhangs and rolls over its hull the way it falls,
    through the hull's edges in turn, until it rests on one; the lowest point is put back
    at the floor's height. Only the pitch, about the lateral axis: the poses are near
    mirror-symmetric, and a real animal on three legs shifts its weight over them rather
    than topples (rolled rigidly over its raised foreleg, the llama lies on its face)."""
    up = np.asarray(up, dtype=np.float64) / np.linalg.norm(up)
    forward = np.asarray(forward, dtype=np.float64) / np.linalg.norm(forward)
    c = surface_centroid(V, F)
    fall = _overhang(V, c, up, forward)
    if fall == 0:
        return np.eye(3), np.zeros(3)
    lateral = np.cross(up, forward)
    side = ConvexHull(np.column_stack([V @ forward, V @ up]))
    # Pitching nose up by a turns the side view counter-clockwise by a; an edge whose outward
    # normal is (nf, nu) lies on the floor (normal (0, −1)) at a = atan2(−nf, −nu). Falling
    # forward pitches the nose down (a < 0), through the edges in order.
    pitches = sorted({float(np.arctan2(-nf, -nu)) for nf, nu in side.equations[:, :2]})
    for a in (sorted(p for p in pitches if p < 0)[::-1] if fall > 0 else [p for p in pitches if p > 0]):
        R = Rotation.from_rotvec(-a * lateral).as_matrix()  # +a about −lateral raises the nose
        W = V @ R.T
        if _overhang(W, R @ c, up, forward) == 0:
            return R, (float((V @ up).min()) - float((W @ up).min())) * up
    raise ValueError("rest_rotation: rolled over the whole side view without coming to rest (a flat mesh?)")


def _variant(rig: Rig, label: str, V, P) -> Variant:
    """The posed mesh ``V`` and joints ``P`` set at rest on the floor (`rest_rotation`), as a `Variant`."""
    R, t = rest_rotation(V, rig.faces, rig.up, rig.forward)
    V, P = V @ R.T + t, P @ R.T + t
    truth = {n: P[j].copy() for n, j in rig.semantic.items()}
    return Variant(f"{rig.model}.{label}", V, rig.faces, truth, rig.up, rig.forward, P, rig.parents)


def posed(rig: Rig, poses=None) -> list:
    """A `Variant` per pose name in ``poses`` (default: all of `POSES`); names come from
    `POSES`, `EXTRA_POSES` or `TRUNK_POSES`."""
    table = {**POSES, **EXTRA_POSES, **TRUNK_POSES}
    return [_variant(rig, name, *pose_rig(rig, table[name])) for name in (poses or POSES)]


def extra_variants(rig: Rig) -> list:
    """The `EXTRA_POSES` of ``rig``, and its mid-stride rescaled by 0.01 and by 100 (units
    that the fit must not care about)."""
    out = posed(rig, list(EXTRA_POSES))
    stride = posed(rig, ["mid_stride"])[0]
    return out + [rescaled(stride, 0.01), rescaled(stride, 100.0)]


def tail_joints(rig: Rig) -> np.ndarray | None:
    """(J,) bool, the tail's joints (tail_base and below), or None when the rig maps no tail."""
    return rig.descendants(rig.semantic["tail_base"]) if "tail_base" in rig.semantic else None


def tail_elevation(rig: Rig) -> float:
    """Degrees the bind-pose tail (base to its farthest joint) rises above straight back (0 without a tail)."""
    tail = tail_joints(rig)
    if tail is None:
        return 0.0
    base = rig.semantic["tail_base"]
    idx = np.flatnonzero(tail)
    d = rig.bind[idx[np.argmax(np.linalg.norm(rig.bind[idx] - rig.bind[base], axis=1))]] - rig.bind[base]
    # A rotation by +a about the lateral axis raises a backward-pointing vector by a.
    return float(np.degrees(np.arctan2(d @ rig.up, -(d @ rig.forward))))


def bushy_tail(rig: Rig, raised: bool, thickness: float = 0.25) -> Variant | None:
    """The tail posed straight back (or raised 45° above that) and thickened: each vertex
    moves away from the nearest point of the tail's bone chain by ``1 + gain · w`` (w its
    tail weight), the gain making the fully tail-weighted vertices' largest distance
    ``thickness`` × the pelvis' height above the floor (a fox's brush is about 0.2).
    None for a rig without a mapped tail."""
    tail = tail_joints(rig)
    if tail is None:
        return None
    base = rig.semantic["tail_base"]
    idx = np.flatnonzero(tail)
    V, P = pose_rig(rig, {"tail_base": [("lat", (45.0 if raised else 0.0) - tail_elevation(rig))]})
    w = rig.weights[:, tail].sum(axis=1)
    chain = P[idx]
    # The nearest point on the polyline of tail joints (each joint to its parent within the tail).
    heads = np.array([P[rig.parents[j]] for j in idx if j != base and rig.parents[j] in set(idx)])
    tails = np.array([P[j] for j in idx if j != base and rig.parents[j] in set(idx)])
    if len(heads) == 0:
        heads, tails = chain[:1], chain[:1] + 1e-9
    ab = tails - heads
    t = np.clip(np.einsum("vsk,sk->vs", V[:, None] - heads[None], ab) / np.maximum((ab * ab).sum(1), 1e-300), 0, 1)
    near = heads[None] + t[..., None] * ab[None]
    k = np.argmin(np.linalg.norm(V[:, None] - near, axis=2), axis=1)
    c = near[np.arange(len(V)), k]
    r = np.linalg.norm(V - c, axis=1)
    floor = float((rig.vertices @ rig.up).min())
    want = thickness * float(rig.bind[rig.semantic["pelvis"]] @ rig.up - floor)
    full = w > 0.9
    gain = max(want / max(float(r[full].max()) if full.any() else float(r[w > 0].max()), 1e-300) - 1.0, 0.5)
    Vb = c + (V - c) * (1.0 + gain * w)[:, None]
    drop = float((Vb @ rig.up).min() - (rig.vertices @ rig.up).min())
    return _variant(rig, "bushy_tail_" + ("raised" if raised else "horizontal"), Vb - drop * rig.up, P - drop * rig.up)


def turned(v: Variant, R: np.ndarray, label: str | None = None) -> Variant:
    """``v`` rotated by R (3, 3) about the origin, with its truth and axes."""
    R = np.asarray(R, dtype=np.float64)
    k = int(np.argmin([np.abs(R - Q).sum() for Q in ROTATIONS_24]))
    return replace(v, name=f"{v.name}.{label or f'rot{k:02d}'}", vertices=v.vertices @ R.T,
                   truth={n: R @ p for n, p in v.truth.items()}, up=R @ v.up, forward=R @ v.forward,
                   joints=v.joints @ R.T)


def rescaled(v: Variant, s: float) -> Variant:
    """``v`` scaled by s about the origin."""
    return replace(v, name=f"{v.name}.x{s:g}", vertices=v.vertices * s, truth={n: p * s for n, p in v.truth.items()},
                   joints=v.joints * s)


def all_variants(models_dir: Path = MODELS, models=None) -> list:
    """Every pose and bushy-tail variant of every rigged model (untransformed)."""
    out = []
    for path in rigged_models(models_dir):
        if models and path.parent.name not in models:
            continue
        rig = load_rig(path)
        out += posed(rig)
        out += [b for b in (bushy_tail(rig, False), bushy_tail(rig, True)) if b is not None]
    return out


def write_variant(v: Variant, out_dir: Path) -> Path:
    """Write ``<name>.obj`` and ``<name>.truth.json`` into ``out_dir``; returns the OBJ path."""
    out_dir.mkdir(parents=True, exist_ok=True)
    obj = out_dir / f"{v.name}.obj"
    lines = [f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in v.vertices]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in v.faces]
    obj.write_text("\n".join(lines) + "\n")
    (out_dir / f"{v.name}.truth.json").write_text(json.dumps(v.to_json(), indent=1) + "\n")
    return obj


def render(v: Variant, path: Path) -> None:
    """Three orthographic views of the variant with its posed artist skeleton (Pillow)."""
    from types import SimpleNamespace

    from quadrig.fit.orient import Orientation
    from quadrig.fit.report import render_views
    from quadrig.geometry import mesh_from_arrays

    left = np.cross(v.up, v.forward)
    R = np.stack([left, v.up, v.forward])
    o = Orientation(v.up, v.forward, R, np.zeros(3), 0.0, ())
    skel = SimpleNamespace(world_positions=lambda: v.joints, parents=np.where(v.parents >= 0, v.parents, -1))
    # render_views skips bones from the root; give every root a root parent of its own.
    render_views(mesh_from_arrays(v.vertices, v.faces), SimpleNamespace(orientation=o, skeleton=skel),
                 targets=v.truth).save(path)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("--render", action="store_true")
    ap.add_argument("--models", nargs="*")
    ap.add_argument("--turns", action="store_true", help="also write the 24 turns of each variant")
    ap.add_argument("--extra", action="store_true", help="also write the extra poses and rescaled copies")
    a = ap.parse_args(argv)
    n = 0
    found = all_variants(MODELS, a.models)
    if a.extra:
        found += [w for path in rigged_models(MODELS) if not a.models or path.parent.name in a.models
                  for w in extra_variants(load_rig(path))]
    for v in found:
        for w in ([turned(v, R) for R in ROTATIONS_24] if a.turns else [v]):
            write_variant(w, a.out)
            n += 1
        if a.render:
            render(v, a.out / f"{v.name}.png")
    print(f"{n} variants written to {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
