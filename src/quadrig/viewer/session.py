"""`ViewerSession`: the state behind one viewer page, with no GUI code in it.

The session holds the mesh, the rest skeleton and the current control parameters,
and turns every user action into calls of the library (`apply_params`, the fitting,
skinning and animation stages). The browser layer (`quadrig.viewer.app`) only reads
arrays from it, so everything here is testable without viser or a browser.

Frames. The skeleton lives in quadrig's canonical frame (+Y up, +Z forward, floor
y = 0). ``T_mesh_skel`` maps it into the mesh file's own frame, where the mesh is
drawn and where positions are reported. Quaternions are (x, y, z, w) here; the
conversion to viser's (w, x, y, z) happens in `bone_poses_wxyz`, at the edge.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from ..anim.clip import Clip
from ..anim.frame import CanonicalFrame, clip_to_file
from ..anim.gait import generate_gait
from ..anim.path import parse_path
from ..anim.pose import poses_world
from ..fit.errors import JointErrors, joint_errors
from ..fit.landmarks import (SHAPE_PARAMS, FitResult, fit_landmarks, identity_orientation, landmarks_from_json,
                             place_skeleton)
from ..io.gltf import GlbBuilder
from ..io.gltf_anim import add_clips
from ..geometry import Mesh
from ..skeleton import (
    ANGLE_PARAMS, LENGTH_PARAMS, PARAM_NAMES, RATIO_PARAMS, SEMANTIC_JOINTS, ControlParams, Skeleton, apply_params, param_model,
)
from ..skeleton.params_io import params_document
from ..skin import BoneHeatSolver, SkinWeights, deform_lbs

__all__ = [
    "ViewerSession", "SliderSpec", "ErrorTable", "initial_placement", "Placement", "read_landmarks", "Playback",
]

#: Paper symbols shown beside the parameter names.
_SYMBOLS = {"pelvis_height": "h", "neck_bend": "θ", "ankle_angle": "φ", "scale": "s"}
#: The scale slider spans this factor either side of the starting scale; the
#: model's own bounds (1e-4 .. 1e4) are far too wide to drag through.
_SCALE_SPAN = 4.0
#: `fit_landmarks`' tolerance for the live landmark fit (`ViewerSession.fit_to_landmarks`).
LIVE_TOL = 1e-8


@dataclass(frozen=True)
class SliderSpec:
    """How one control parameter is shown as a slider.

    Attributes
    ----------
    name : str, the `ControlParams` field.
    label : str, the text beside the slider (paper symbol, name, unit).
    unit : str, "°" for angles, "×" for the scale, "u" (mesh units) for lengths, "ratio"
        for the dimensionless shares and factors (`RATIO_PARAMS`).
    lo, hi, step : float, range and step in display units (degrees for angles).
    value : float, the current value in display units.
    """

    name: str
    label: str
    unit: str
    lo: float
    hi: float
    step: float
    value: float


@dataclass(frozen=True)
class Placement:
    """Where the reference skeleton sits on a mesh.

    Attributes
    ----------
    params : ControlParams, the parameters (their ``scale`` sizes the skeleton).
    T_mesh_skel : (4, 4) float64, canonical skeleton frame → mesh file frame.
    orientation : `quadrig.fit.Orientation` between the file frame and the canonical
        one (what landmark fits start from); identity when None.
    """

    params: ControlParams
    T_mesh_skel: np.ndarray
    orientation: object = None

    @classmethod
    def from_fit(cls, fit: FitResult) -> "Placement":
        return cls(fit.params, fit.T_file_skel, fit.orientation)


@dataclass(frozen=True)
class Playback:
    """A baked animation clip, ready to stream frame by frame.

    Attributes
    ----------
    clip : Clip of the canonical skeleton (root motion in the canonical frame).
    fps : float, frames per second of the arrays below.
    wxyz : (T, J, 4) float32, world joint orientations, mesh frame, scalar FIRST (viser).
    positions : (T, J, 3) float32, world joint positions, mesh frame.
    """

    clip: Clip
    fps: float
    wxyz: np.ndarray
    positions: np.ndarray

    @property
    def num_frames(self) -> int:
        return int(self.wxyz.shape[0])

    def frame(self, t: float) -> int:
        """The frame index at time ``t`` seconds, looping over the clip."""
        return int(round(t * self.fps)) % self.num_frames


@dataclass(frozen=True)
class ErrorTable:
    """A Table-1-like comparison of the current skeleton with ground-truth landmarks.

    Attributes
    ----------
    errors : JointErrors over the landmark joints the skeleton has, mesh units.
    ideal, actual : dict name → (3,) float64, file frame.
    """

    errors: JointErrors
    ideal: dict
    actual: dict

    def markdown(self, digits: int = 4) -> str:
        """The table as Markdown: joint, ideal, actual, error; then Σe and E."""
        fmt = lambda v: "(" + ", ".join(f"{c:.{digits}f}" for c in v) + ")"  # noqa: E731
        rows = ["| joint | ideal | actual | error |", "|---|---|---|---|"]
        for n, e in zip(self.errors.names, self.errors.per_joint):
            rows.append(f"| {n} | {fmt(self.ideal[n])} | {fmt(self.actual[n])} | {e:.{digits}f} |")
        rows.append(f"| **Σe** | | | **{self.errors.total_sum:.{digits}f}** |")
        rows.append(f"| **E = √Σe²** | | | **{self.errors.total_rss:.{digits}f}** |")
        return "\n".join(rows)


def initial_placement(vertices: np.ndarray, rest: Skeleton) -> Placement:
    """Size and place the rest skeleton on a mesh by its bounding box alone.

    The skeleton's nose-to-tail length is matched to the mesh's extent along +Z and
    it stands on the mesh's lowest point, centred in x and z. This is only a usable
    start for the sliders; automatic fitting replaces it when it is available.

    Parameters
    ----------
    vertices : (V, 3) float64, mesh file frame, assumed +Y up and +Z forward.
    rest : Skeleton, the rest skeleton (canonical frame, metres).
    """
    V = np.asarray(vertices, dtype=np.float64)
    if V.ndim != 2 or V.shape[1] != 3 or len(V) == 0:
        raise ValueError(f"vertices: expected a non-empty (V, 3) array, got shape {V.shape}")
    lo, hi = V.min(axis=0), V.max(axis=0)
    P = rest.world_positions()
    skel_len = float(P[:, 2].max() - P[:, 2].min())
    mesh_len = float(hi[2] - lo[2])
    if not mesh_len > 0:
        raise ValueError("vertices: the mesh has no extent along z; cannot size the skeleton to it")
    scale = mesh_len / skel_len
    T = np.eye(4)
    mid_skel_z = 0.5 * (P[:, 2].max() + P[:, 2].min()) * scale
    T[:3, 3] = [0.5 * (lo[0] + hi[0]), lo[1], 0.5 * (lo[2] + hi[2]) - mid_skel_z]
    return Placement(param_model(rest).rest_params(scale), T)


def read_landmarks(data: bytes | str, label: str = "landmarks file") -> dict[str, np.ndarray]:
    """Parse the bytes of a landmarks file (``{"landmarks": {name: [x, y, z]}}``, file frame)."""
    try:
        doc = json.loads(data)
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise ValueError(f"{label}: not valid JSON ({e})") from None
    return landmarks_from_json(doc, label)


class ViewerSession:
    """Mesh, rest skeleton and control parameters of one viewer, and what they give.

    Parameters
    ----------
    mesh : `quadrig.io.mesh.Mesh`, file frame (``load_mesh``).
    rest : Skeleton, the rest skeleton (canonical frame).
    placement : Placement or None; None uses `initial_placement` (see `auto_fit`).
    """

    def __init__(self, mesh: Mesh, rest: Skeleton, placement: Placement | None = None):
        if not isinstance(mesh, Mesh):
            raise TypeError(f"mesh: expected a quadrig Mesh (load_mesh), got {type(mesh).__name__}")
        self.mesh = mesh
        self.vertices = np.asarray(mesh.vertices, dtype=np.float64)
        self.faces = np.asarray(mesh.faces, dtype=np.int64)
        self.rest = rest
        self.model = param_model(rest)
        # The drawn bones' (S,) parent and child joints (see `segments`): the parameters never
        # change the joints' parents, so this is worked out once, not for every pose shown.
        par = np.array(rest.parents)
        m = par >= 0
        m[m] = par[par[m]] >= 0
        self._segment_joints = (par[m], np.flatnonzero(m))
        self.weights: SkinWeights | None = None
        self._heat_solver: BoneHeatSolver | None = None  # the mesh-only setup, kept for every re-skin
        self.bind_skeleton: Skeleton | None = None
        self.playback: Playback | None = None
        self.place(placement or initial_placement(self.vertices, rest))

    # -- parameters -------------------------------------------------------------------------
    def place(self, placement: Placement, skeleton: Skeleton | None = None) -> None:
        """Start from ``placement``: it becomes what `reset` returns to.

        ``skeleton``, when given, is ``apply_params(rest, placement.params)`` made already
        (a fit's ``skeleton_canonical``, bit for bit the same: `apply_params` is pure), so
        it is not made again on every landmark drag update.
        """
        self.model.validate(placement.params)
        self.base = placement.params
        self.T_mesh_skel = np.array(placement.T_mesh_skel, dtype=np.float64)
        self.orientation = placement.orientation or identity_orientation()
        if skeleton is None:
            self.set_params(placement.params)
        else:
            self.skeleton, self.params = skeleton, placement.params

    def set_params(self, params: ControlParams) -> Skeleton:
        """Make ``params`` current (validated); returns the new skeleton, canonical frame."""
        self.skeleton = apply_params(self.rest, params)
        self.params = params
        return self.skeleton

    def set_param(self, name: str, value: float) -> Skeleton:
        """Change one parameter, in API units (radians for angles, mesh units for lengths).

        Changing ``scale`` rescales every length with it, so the skeleton keeps its
        proportions; the other parameters change alone.
        """
        if name not in PARAM_NAMES:
            raise ValueError(f"name: expected one of {list(PARAM_NAMES)}, got {name!r}")
        value = float(value)
        if name == "scale":
            if not value > 0:
                raise ValueError(f"scale: expected a positive number, got {value}")
            k = value / self.params.scale
            return self.set_params(self.params.replace(scale=value, **{n: getattr(self.params, n) * k for n in LENGTH_PARAMS}))
        return self.set_params(self.params.replace(**{name: value}))

    def reset(self) -> Skeleton:
        """Back to the starting (or last fitted) parameters."""
        return self.set_params(self.base)

    def slider(self, name: str) -> SliderSpec:
        """Slider range and value of parameter ``name`` at the current scale, display units."""
        if name not in PARAM_NAMES:
            raise ValueError(f"name: expected one of {list(PARAM_NAMES)}, got {name!r}")
        value = getattr(self.params, name)
        if name == "scale":
            lo_b, hi_b = self.model.bounds(1.0)["scale"]
            lo, hi = max(lo_b, self.base.scale / _SCALE_SPAN), min(hi_b, self.base.scale * _SCALE_SPAN)
            unit, conv = "×", 1.0
        else:
            lo, hi = self.model.bounds(self.params.scale)[name]
            unit, conv = (("°", 180.0 / math.pi) if name in ANGLE_PARAMS
                          else ("ratio", 1.0) if name in RATIO_PARAMS else ("u", 1.0))
        lo, hi, value = lo * conv, hi * conv, value * conv
        step = _nice_step((hi - lo) / 400.0)
        symbol = _SYMBOLS.get(name)
        label = (f"{symbol} " if symbol else "") + name.replace("_", " ") + f" [{unit}]"
        return SliderSpec(name, label, unit, lo, hi, step, min(max(value, lo), hi))

    @staticmethod
    def from_display(name: str, value: float) -> float:
        """A slider value in display units (degrees for angles) → API units (radians)."""
        return math.radians(value) if name in ANGLE_PARAMS else float(value)

    # -- fitting ----------------------------------------------------------------------------
    def auto_fit(self) -> FitResult:
        """Fit automatically from the mesh alone (`quadrig.fit.fit_auto`) and start from it."""
        from ..fit.auto import fit_auto

        fit = fit_auto(self.mesh, self.rest)
        self.place(Placement.from_fit(fit), fit.skeleton_canonical)
        return fit

    def landmark_targets(self) -> dict[str, np.ndarray]:
        """The current semantic joints, file frame: where landmark handles start."""
        P = self.joint_positions()
        return {n: P[self.skeleton.index(n)].copy() for n in SEMANTIC_JOINTS if self.skeleton.has(n)}

    def fit_to_landmarks(self, targets: dict) -> FitResult:
        """Fit to target joint positions (file frame, `quadrig.fit.fit_landmarks`), from the current state.
        The scale stays as it is (`SHAPE_PARAMS`): dragging a paw does not resize the ears.
        It runs on every drag event, so it stops at the looser relative cost decrease `LIVE_TOL`."""
        fit = fit_landmarks(self.rest, dict(targets), free=SHAPE_PARAMS, init=self.params,
                            orientation=self.orientation, tol=LIVE_TOL)
        self.place(Placement.from_fit(fit), fit.skeleton_canonical)
        return fit

    # -- geometry for display (mesh file frame) -----------------------------------------------
    def to_mesh_frame(self, points: np.ndarray) -> np.ndarray:
        """(..., 3) canonical-frame points → (..., 3) float64, mesh file frame."""
        T = self.T_mesh_skel
        return np.asarray(points, dtype=np.float64) @ T[:3, :3].T + T[:3, 3]

    def mirror_point(self, point) -> np.ndarray:
        """(3,) mesh-frame point → its mirror image across the skeleton's midline plane
        (canonical x = 0, the plane its left and right sides mirror in), mesh frame."""
        T = self.T_mesh_skel
        q = np.linalg.solve(T[:3, :3], np.asarray(point, dtype=np.float64) - T[:3, 3])
        return self.to_mesh_frame(q * [-1.0, 1.0, 1.0])

    def placed_skeleton(self, skeleton: Skeleton | None = None) -> Skeleton:
        """The current (or given canonical) skeleton placed in the mesh file frame."""
        return place_skeleton(skeleton or self.skeleton, self.T_mesh_skel)

    def joint_positions(self, skeleton: Skeleton | None = None) -> np.ndarray:
        """(J, 3) float64 world joint positions of the current (or given) skeleton, mesh frame."""
        return self.to_mesh_frame((skeleton or self.skeleton).world_positions())

    def segments(self, P: np.ndarray) -> np.ndarray:
        """(S, 2, 3) float32 parent → child segments of joint positions ``P`` (J, 3).

        Segments from a root joint are left out: quadrig's ``root`` is a placement joint
        on the floor, not a bone of the animal.
        """
        parent, child = self._segment_joints
        return np.stack([P[parent], P[child]], axis=1).astype(np.float32)

    def bone_segments(self, skeleton: Skeleton | None = None) -> np.ndarray:
        """(S, 2, 3) float32 parent → child segments (see `segments`), mesh frame, for drawing."""
        return self.segments(self.joint_positions(skeleton))

    def bone_poses_wxyz(self, skeleton: Skeleton | None = None) -> tuple[np.ndarray, np.ndarray]:
        """World joint orientations and positions in the mesh frame, for viser bones.

        Returns
        -------
        wxyz : (J, 4) float64, scalar FIRST (viser's order; converted from xyzw here).
        positions : (J, 3) float64, mesh frame.
        """
        sk = skeleton or self.skeleton
        return _wxyz(self.T_mesh_skel[:3, :3] @ sk.world_rotation_matrices()), self.joint_positions(sk)

    # -- skinning ---------------------------------------------------------------------------
    def compute_weights(self, progress=None) -> SkinWeights:
        """Bone-heat weights of the mesh for the current skeleton, which becomes the bind pose.

        Parameters
        ----------
        progress : callable(fraction, text) or None, told when each stage starts.
        """
        say = progress or (lambda f, t: None)
        bind = self.placed_skeleton()
        bones = bind.bone_segments()
        joint_index, heads, tails = bones.joint_index, bones.heads, bones.tails
        if self._heat_solver is None:
            say(0.05, "welding the mesh and building its Laplacian")
            self._heat_solver = BoneHeatSolver(self.vertices, self.faces)
        solver = self._heat_solver
        say(0.5, f"solving heat equilibrium for {len(joint_index)} bones")
        w = solver.solve(heads, tails).to_joints(joint_index, bind.num_joints)
        say(1.0, f"done: {w.num_vertices} vertices, {w.components} component(s)")
        self.weights, self.bind_skeleton, self.bind_params = w, bind, self.params
        return w

    def bind_poses_wxyz(self) -> tuple[np.ndarray, np.ndarray]:
        """Bind-pose (wxyz, positions) of every joint, mesh frame (needs `compute_weights`)."""
        self._need_weights()
        b = self.bind_skeleton
        return _wxyz(b.world_rotation_matrices()), b.world_positions()

    def weight_colors(self, joint: str) -> np.ndarray:
        """(V, 3) uint8 heat-map colours of ``joint``'s weights (dark blue 0 → yellow 1)."""
        self._need_weights()
        j = self.skeleton.index(joint)
        w = self.weights.dense()[:, j]
        return _heat(w)

    def skinned_vertices(self) -> np.ndarray:
        """(V, 3) float64 mesh vertices deformed (LBS) from the bind pose to the current skeleton."""
        self._need_weights()
        T = self.placed_skeleton().world_matrices()
        IB = np.linalg.inv(self.bind_skeleton.world_matrices())
        return deform_lbs(self.vertices, self.weights.dense(), T, IB)

    def _need_weights(self) -> None:
        if self.weights is None:
            raise ValueError("skin weights: none computed yet; press 'Compute weights' first")

    # -- animation --------------------------------------------------------------------------
    def make_clip(self, gait: str, speed_mps: float, path: str = "straight", duration: float = 2.0,
                  fps: float = 60.0, in_place: bool = False) -> Playback:
        """Generate a gait clip for the current skeleton (`quadrig.anim.gait.generate_gait`).

        Parameters
        ----------
        gait : a gait name or "auto". speed_mps : float, metres per second for the
            reference dog's size; scaled by ``scale`` into mesh units per second.
        path : the CLI spelling of a path ("straight", "circle:R", "waypoints:...").
        duration : seconds. fps : frames per second to bake and stream.
        in_place : a looping treadmill cycle (straight path only) instead of root motion.
        """
        s = self.params.scale
        res = generate_gait(self.skeleton, gait, speed=float(speed_mps) * s, duration=float(duration), fps=fps,
                            path=parse_path(path), units_per_metre=s, in_place=bool(in_place))
        clip = res.clip
        times = np.arange(int(round(clip.duration * fps)) + 1) / fps
        R, P = poses_world(self.skeleton, clip.sample(self.skeleton, times))
        R = np.einsum("ij,tkjl->tkil", self.T_mesh_skel[:3, :3], R)
        P = self.to_mesh_frame(P)
        wxyz = _wxyz(R.reshape(-1, 3, 3)).reshape(len(times), -1, 4)
        self.playback = Playback(clip, fps, wxyz.astype(np.float32), P.astype(np.float32))
        self._clip_state = (self.params, self.T_mesh_skel.copy())
        return self.playback

    def clip_is_current(self) -> bool:
        """Whether the clip was made for the current parameters and placement."""
        if self.playback is None:
            return False
        params, T = self._clip_state
        return params == self.params and np.array_equal(T, self.T_mesh_skel)

    def placed_clip(self) -> Clip:
        """The current clip with its root tracks moved into the mesh frame by ``T_mesh_skel``."""
        T = self.T_mesh_skel
        root = self.skeleton.names[0]  # a parent comes before its children, so joint 0 is a root
        return clip_to_file(self.playback.clip, CanonicalFrame(T[:3, :3], T[:3, 3]), root)

    # -- outputs ----------------------------------------------------------------------------
    def error_table(self, landmarks: dict) -> ErrorTable:
        """Per-joint errors of the current skeleton against ``landmarks`` (file frame)."""
        names = [n for n in landmarks if self.skeleton.has(n)]
        if not names:
            raise ValueError(f"landmarks: none of {sorted(landmarks)} is a joint of the skeleton")
        P = self.joint_positions()
        actual = {n: P[self.skeleton.index(n)] for n in names}
        ideal = {n: np.asarray(landmarks[n], dtype=np.float64) for n in names}
        return ErrorTable(joint_errors(actual, ideal), ideal, actual)

    def params_json(self) -> str:
        """The current parameters as a params file (``quadrig.load_params`` reads it back)."""
        return json.dumps(params_document(self.params), indent=2) + "\n"

    def skeleton_glb(self) -> bytes:
        """The current skeleton, placed in the mesh frame, as a GLB node hierarchy."""
        b = GlbBuilder()
        b.add_skeleton(self.placed_skeleton())
        return b.to_bytes()

    def rigged_glb(self) -> bytes:
        """The mesh skinned to the current skeleton, with the current clip, as GLB bytes.

        Weights are computed first when there are none. When the parameters changed
        since the weights were computed, the mesh is deformed (LBS) to the current
        skeleton, which becomes the exported bind pose. Without a clip, the default
        walk is generated, so the file is always animated.
        """
        if self.weights is None:
            self.compute_weights()
        if self.playback is None:
            self.make_clip("walk", 1.0)
        skel = self.placed_skeleton()
        mesh = self.mesh
        if self.params != self.bind_params:
            mesh = dataclasses.replace(mesh, vertices=self.skinned_vertices())
        b = GlbBuilder()
        nodes = b.add_skeleton(skel)
        b.add_skinned_mesh(mesh, self.weights, nodes, np.linalg.inv(skel.world_matrices()), name="mesh")
        add_clips(b, [self.placed_clip()], dict(zip(skel.names, nodes)))
        return b.to_bytes()


def _wxyz(R: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotation matrices → (N, 4) quaternions, scalar FIRST (viser's order)."""
    return Rotation.from_matrix(R).as_quat()[:, [3, 0, 1, 2]]


def _heat(w: np.ndarray) -> np.ndarray:
    """(V,) weights in [0, 1] → (V, 3) uint8 colours: dark blue, magenta, orange, yellow."""
    stops = np.array([[20, 20, 90], [150, 30, 140], [240, 110, 40], [255, 240, 60]], dtype=np.float64)
    x = np.clip(w, 0.0, 1.0) * (len(stops) - 1)
    i = np.minimum(x.astype(np.int64), len(stops) - 2)
    f = (x - i)[:, None]
    return (stops[i] * (1 - f) + stops[i + 1] * f).round().astype(np.uint8)


def _nice_step(raw: float) -> float:
    """The 1-2-5 step at or below ``raw`` (a slider step that reads well)."""
    if not raw > 0:
        return 1e-3
    e = math.floor(math.log10(raw))
    for m in (5.0, 2.0, 1.0):
        if m * 10.0**e <= raw:
            return m * 10.0**e
    return 10.0**e
