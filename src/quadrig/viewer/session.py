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

import json
import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from ..fit.errors import JointErrors, joint_errors
from ..io.gltf import GlbBuilder
from ..skeleton import ANGLE_PARAMS, LENGTH_PARAMS, PARAM_NAMES, ControlParams, Skeleton, apply_params, param_model
from ..skeleton.params_io import params_document

__all__ = ["ViewerSession", "SliderSpec", "ErrorTable", "initial_placement", "Placement", "read_landmarks"]

#: Paper symbols shown beside the parameter names.
_SYMBOLS = {"pelvis_height": "h", "neck_bend": "θ", "ankle_angle": "φ", "scale": "s"}
#: The scale slider spans this factor either side of the starting scale; the
#: model's own bounds (1e-4 .. 1e4) are far too wide to drag through.
_SCALE_SPAN = 4.0


@dataclass(frozen=True)
class SliderSpec:
    """How one control parameter is shown as a slider.

    Attributes
    ----------
    name : str, the `ControlParams` field.
    label : str, the text beside the slider (paper symbol, name, unit).
    unit : str, "°" for angles, "×" for the scale, "u" (mesh units) for lengths.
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
    """Where the reference skeleton starts on a mesh.

    Attributes
    ----------
    params : ControlParams, the starting parameters (their ``scale`` sizes the skeleton).
    T_mesh_skel : (4, 4) float64, canonical skeleton frame → mesh file frame.
    """

    params: ControlParams
    T_mesh_skel: np.ndarray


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
    """Parse a ground-truth landmarks file (``{"landmarks": {name: [x, y, z]}}``, file frame)."""
    try:
        doc = json.loads(data)
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise ValueError(f"{label}: not valid JSON ({e})") from None
    marks = doc.get("landmarks") if isinstance(doc, dict) else None
    if not isinstance(marks, dict) or not marks:
        raise ValueError(f'{label}: expected an object with a non-empty "landmarks" mapping of name → [x, y, z]')
    out = {}
    for name, p in marks.items():
        a = np.asarray(p, dtype=np.float64) if isinstance(p, list) else np.zeros(0)
        if a.shape != (3,) or not np.isfinite(a).all():
            raise ValueError(f"{label}: landmark {name!r} must be three finite numbers, got {p!r}")
        out[str(name)] = a
    return out


class ViewerSession:
    """Mesh, rest skeleton and control parameters of one viewer, and what they give.

    Parameters
    ----------
    vertices : (V, 3) float64, mesh file frame. faces : (F, 3) int64.
    rest : Skeleton, the rest skeleton (canonical frame).
    placement : Placement or None; None uses `initial_placement`.
    """

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, rest: Skeleton, placement: Placement | None = None):
        self.vertices = np.asarray(vertices, dtype=np.float64)
        self.faces = np.asarray(faces, dtype=np.int64)
        self.rest = rest
        self.model = param_model(rest)
        self.place(placement or initial_placement(self.vertices, rest))

    # -- parameters -------------------------------------------------------------------------
    def place(self, placement: Placement) -> None:
        """Start from ``placement``: it becomes what `reset` returns to."""
        self.model.validate(placement.params)
        self.base = placement.params
        self.T_mesh_skel = np.array(placement.T_mesh_skel, dtype=np.float64)
        self.set_params(placement.params)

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
            unit, conv = ("°", 180.0 / math.pi) if name in ANGLE_PARAMS else ("u", 1.0)
        lo, hi, value = lo * conv, hi * conv, value * conv
        step = _nice_step((hi - lo) / 400.0)
        symbol = _SYMBOLS.get(name)
        label = (f"{symbol} " if symbol else "") + name.replace("_", " ") + f" [{unit}]"
        return SliderSpec(name, label, unit, lo, hi, step, min(max(value, lo), hi))

    @staticmethod
    def from_display(name: str, value: float) -> float:
        """A slider value in display units (degrees for angles) → API units (radians)."""
        return math.radians(value) if name in ANGLE_PARAMS else float(value)

    # -- geometry for display (mesh file frame) -----------------------------------------------
    def to_mesh_frame(self, points: np.ndarray) -> np.ndarray:
        """(N, 3) canonical-frame points → (N, 3) mesh file frame."""
        T = self.T_mesh_skel
        return np.asarray(points, dtype=np.float64) @ T[:3, :3].T + T[:3, 3]

    def joint_positions(self, skeleton: Skeleton | None = None) -> np.ndarray:
        """(J, 3) float64 world joint positions of the current (or given) skeleton, mesh frame."""
        return self.to_mesh_frame((skeleton or self.skeleton).world_positions())

    def bone_segments(self, skeleton: Skeleton | None = None) -> np.ndarray:
        """(J - roots, 2, 3) float32 parent → child segments, mesh frame, for drawing."""
        sk = skeleton or self.skeleton
        P = self.joint_positions(sk)
        par = np.array(sk.parents)
        m = par >= 0
        return np.stack([P[par[m]], P[m]], axis=1).astype(np.float32)

    def bone_poses_wxyz(self, skeleton: Skeleton | None = None) -> tuple[np.ndarray, np.ndarray]:
        """World joint orientations and positions in the mesh frame, for viser bones.

        Returns
        -------
        wxyz : (J, 4) float64, scalar FIRST (viser's order; converted from xyzw here).
        positions : (J, 3) float64, mesh frame.
        """
        sk = skeleton or self.skeleton
        R = self.T_mesh_skel[:3, :3] @ sk.world_rotation_matrices()
        xyzw = Rotation.from_matrix(R).as_quat()
        return xyzw[:, [3, 0, 1, 2]], self.joint_positions(sk)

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
        sk = self.skeleton
        roots = [j for j, p in enumerate(sk.parents) if p < 0]
        t = np.array(sk.translations)
        q = np.array(sk.rotations)
        R = Rotation.from_matrix(self.T_mesh_skel[:3, :3])
        t[roots] = self.to_mesh_frame(t[roots])
        q[roots] = (R * Rotation.from_quat(q[roots])).as_quat()
        b = GlbBuilder()
        b.add_skeleton(sk.with_locals(translations=t, rotations=q))
        return b.to_bytes()


def _nice_step(raw: float) -> float:
    """The 1-2-5 step at or below ``raw`` (a slider step that reads well)."""
    if not raw > 0:
        return 1e-3
    e = math.floor(math.log10(raw))
    for m in (5.0, 2.0, 1.0):
        if m * 10.0**e <= raw:
            return m * 10.0**e
    return 10.0**e
