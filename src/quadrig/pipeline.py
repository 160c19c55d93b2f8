"""The whole pipeline on one mesh: load → orient → fit → skin → animate → export.

`process_mesh` is what ``quadrig demo`` runs on the bundled husky and what each task of
``quadrig batch`` runs on a cluster. Every stage is a library call; this module only
strings them together and names the outputs:

- ``<name>.params.json``: the fitted control parameters;
- ``<name>.skeleton.glb``: the fitted skeleton alone, as a glTF node hierarchy;
- ``<name>.rigged.glb``: mesh, skin and skeleton;
- ``<name>.animated.glb``: the same with one glTF animation per gait;
- ``<name>.<gait>.bvh``: the first gait as BVH;
- ``<name>.fit.txt`` and ``<name>.fit.png``: the fit's table and three orthographic views.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .skeleton import ControlParams, Skeleton, apply_params, reference_skeleton
from .skin import BoneHeatSolver, SkinWeights

__all__ = ["ClipSummary", "PlacedParams", "RigResult", "animate_glb", "check_landmarks", "check_mesh_size", "place_params",
           "process_mesh", "rig_mesh", "DEFAULT_GAITS"]

DEFAULT_GAITS = ("walk", "trot", "gallop")
# A Froude number in the middle of each gait's natural range (Alexander & Jayes 1983's
# dynamic similarity; the ranges are the gait specs' own).
_FROUDE = {"walk": 0.15, "amble": 0.45, "trot": 0.8, "pace": 0.8, "canter": 1.5,
           "transverse_gallop": 3.0, "rotary_gallop": 3.5, "bound": 2.5, "pronk": 0.9}


@dataclass(frozen=True)
class RigResult:
    """What `rig_mesh` made.

    Attributes
    ----------
    skeleton : Skeleton in the file frame (bind pose), the joints written to the GLB.
    weights : SkinWeights indexed by the skeleton's joints.
    mode : str, "auto", "landmarks", "params" or "keep-skeleton".
    fit : FitResult of the automatic or landmark fit (None for "params" and "keep-skeleton").
    params : ControlParams of our skeleton (None for "keep-skeleton").
    fit_seconds, weight_seconds : float, wall times of the two stages.
    standing : Skeleton or None, the same bones standing when the fit posed ``skeleton``
        to the mesh (`FitResult.standing`): what the gaits animate.
    """

    skeleton: Skeleton
    weights: SkinWeights
    mode: str
    fit_seconds: float = field(compare=False)
    weight_seconds: float = field(compare=False)
    fit: object = None
    params: ControlParams | None = None
    standing: Skeleton | None = None


def check_mesh_size(mesh, label: str = "mesh") -> float:
    """The mesh's size (largest bounding-box side, mesh units), if the skeleton can be fitted to it.

    Raises ValueError when the mesh is a point or would need a skeleton scale outside
    the range the control parameters allow (`quadrig.skeleton.param_bounds`): a fit
    there would be clamped to the range and silently wrong.
    """
    from .skeleton import param_model

    V = np.asarray(mesh.vertices, dtype=np.float64)
    where = f"{label} {str(mesh.path)!r}" if getattr(mesh, "path", None) else label
    if V.size == 0 or not np.isfinite(V).all():
        raise ValueError(f"{where}: expected finite vertex positions")
    size = float(np.ptp(V, axis=0).max())
    rest = reference_skeleton()
    ref = float(np.ptp(rest.world_positions(), axis=0).max())
    lo, hi = param_model(rest).bounds(1.0)["scale"]
    if not size > 0:
        raise ValueError(f"{where}: all vertices are at one point; nothing to fit")
    if not lo <= size / ref <= hi:
        raise ValueError(f"{where}: {size:.3g} units across, which needs a skeleton scale of {size / ref:.3g}, "
                         f"outside the supported [{lo:g}, {hi:g}]; rescale the mesh")
    return size


def check_landmarks(marks: dict, mesh, label: str = "landmarks", alone: bool = True) -> None:
    """Refuse landmarks that cannot place the skeleton on ``mesh`` (ValueError naming them).

    Each must lie within ten mesh sizes of the mesh's bounding box and no two at one
    point. ``alone``: they are all the fit has (no estimate from the mesh), so at
    least three are needed to fix the size and the heading.
    """
    names = list(marks)
    P = np.array([np.asarray(marks[n], dtype=np.float64) for n in names]).reshape(-1, 3)
    if alone and len(names) < 3:
        raise ValueError(f"{label}: {len(names)} landmark(s) ({', '.join(map(repr, names))}); at least 3 at "
                         "distinct points are needed to fix the skeleton's size and heading")
    size = check_mesh_size(mesh)
    lo, hi = np.min(mesh.vertices, axis=0), np.max(mesh.vertices, axis=0)
    gap = np.max(np.maximum(lo - P, 0) + np.maximum(P - hi, 0), axis=1) / size
    far = int(np.argmax(gap))
    if gap[far] > 10:
        raise ValueError(f"{label}: landmark {names[far]!r} at {P[far].tolist()} is {gap[far]:.3g} mesh sizes "
                         f"away from the mesh ({size:.3g} units across)")
    if len(names) < 2:
        return
    d = np.linalg.norm(P[:, None] - P[None], axis=2)
    i, j = np.triu_indices(len(names), 1)
    k = int(np.argmin(d[i, j]))
    if d[i[k], j[k]] <= 1e-9 * size:
        raise ValueError(f"{label}: landmarks {names[i[k]]!r} and {names[j[k]]!r} are at the same point "
                         f"{P[i[k]].tolist()}")


@dataclass(frozen=True)
class PlacedParams:
    """What `place_params` returns.

    Attributes
    ----------
    skeleton : Skeleton in the mesh file's frame, the params file's shape centred on the mesh, on its floor.
    params : ControlParams read from the file.
    """

    skeleton: Skeleton
    params: ControlParams


def place_params(mesh, params_path, up, forward) -> PlacedParams:
    """Our skeleton reshaped by a params file and placed on ``mesh`` (centred, on its floor)."""
    from .fit.landmarks import place_skeleton
    from .fit.orient import detect_orientation
    from .skeleton.params_io import load_params

    rest = reference_skeleton()
    params = load_params(params_path, rest)
    sk = apply_params(rest, params)  # canonical: stands on y = 0, faces +Z
    orient = detect_orientation(mesh, up, forward)
    P = sk.world_positions()
    centre = 0.5 * (P.min(axis=0) + P.max(axis=0))
    # Canonical mesh frame: bounding box centred on x = z = 0, floor y = 0.
    T_canon = np.eye(4)
    T_canon[:3, 3] = [-centre[0], 0.0, -centre[2]]
    T_file_canon = np.eye(4)
    T_file_canon[:3, :3] = orient.R_file_canon
    T_file_canon[:3, 3] = orient.t_file_canon
    return PlacedParams(place_skeleton(sk, T_file_canon @ T_canon), params)


def rig_mesh(mesh, mode: str = "auto", landmarks=None, params=None, up=None, forward=None, progress=None) -> RigResult:
    """Fit (or read) a skeleton for ``mesh`` and compute its skin weights.

    Parameters
    ----------
    mesh : `quadrig.io.mesh.Mesh` (``load_mesh``).
    mode : "auto", "landmarks" (needs ``landmarks``, a JSON path), "params" (needs
        ``params``, a params JSON path) or "keep-skeleton" (the mesh's own glTF skin).
    up, forward : optional axis overrides for orientation detection.
    progress : passed to `BoneHeatSolver`.
    """
    t0 = time.perf_counter()
    if mode == "keep-skeleton":
        from .io.gltf_read import read_rig, skeleton_from_rig

        if not mesh.path:
            raise ValueError("mesh: --keep-skeleton needs a mesh loaded from a skinned glTF file")
        rig = read_rig(mesh.path, mesh, clips=False)
        fit = params = None
        skeleton, order = skeleton_from_rig(rig)
        where = np.empty_like(order)
        where[order] = np.arange(len(order))
        bones = rig.bones()  # the deforming joints, along the artist's bone axes
        joint_index, heads, tails = where[bones.joint_index], bones.heads, bones.tails
    else:
        if mode == "landmarks":
            from .fit.landmarks import fit_landmarks, load_landmarks
            from .fit.orient import detect_orientation

            if landmarks is None:
                raise ValueError("landmarks: mode 'landmarks' needs a landmarks JSON path, got None")
            targets = load_landmarks(landmarks)
            check_landmarks(targets, mesh, f"landmarks file {str(landmarks)!r}")
            fit = fit_landmarks(reference_skeleton(), targets, orientation=detect_orientation(mesh, up, forward))
            skeleton, params = fit.skeleton, fit.params
        elif mode == "params":
            if params is None:
                raise ValueError("params: mode 'params' needs a params JSON path, got None")
            fit = None
            placed = place_params(mesh, params, up, forward)
            skeleton, params = placed.skeleton, placed.params
        elif mode == "auto":
            from .fit.auto import fit_auto

            check_mesh_size(mesh)
            fit = fit_auto(mesh, up=up, forward=forward)
            skeleton, params = fit.skeleton, fit.params
        else:
            raise ValueError(f"mode: expected 'auto', 'landmarks', 'params' or 'keep-skeleton', got {mode!r}")
        bones = skeleton.bone_segments()
        joint_index, heads, tails = bones.joint_index, bones.heads, bones.tails
    t1 = time.perf_counter()
    # Weights are unitless: solve at a size near 1 (a power of two, so exactly) whatever the mesh's units.
    k = 2.0 ** -round(np.log2(check_mesh_size(mesh)))
    w = BoneHeatSolver(mesh.vertices * k, mesh.faces, progress=progress).solve(heads * k, tails * k)
    w = w.to_joints(joint_index, skeleton.num_joints)
    return RigResult(skeleton, w, mode, t1 - t0, time.perf_counter() - t1, fit, params,
                     getattr(fit, "standing", None))


@dataclass(frozen=True)
class ClipSummary:
    """One baked gait clip and how well its feet behave.

    Attributes
    ----------
    name : str, the clip (and glTF animation) name.
    gait : str, the canonical gait name.
    speed : float, body speed in mesh units per second.
    froude : float, v² / (g · hip height), with ``hip_height_m`` setting the units.
    duration : float, seconds.
    foot_skating_per_hip_height : float, mean weighted horizontal paw slide per frame
        divided by the hip height (issue 5's metric).
    duty_factor : float or None, mean achieved duty factor over the legs that made a
        full stride (None when none did: a clip shorter than one stride).
    """

    name: str
    gait: str
    speed: float
    froude: float
    duration: float
    foot_skating_per_hip_height: float
    duty_factor: float | None


def animate_glb(rigged, out, gaits=DEFAULT_GAITS, duration: float = 3.0, fps: float = 30.0,
                hip_height_m: float = 0.5, bvh=None, inputs=()) -> list[ClipSummary]:
    """Add one in-place gait clip per name in ``gaits`` to a rigged GLB.

    Parameters
    ----------
    rigged : path of a GLB whose joint nodes carry quadrig's joint names.
    out : path of the animated GLB to write (atomically).
    gaits : gait names (see `quadrig.anim.gait.GAITS`; "gallop" is the rotary gallop).
    duration : seconds per clip (rounded to whole strides so cycles loop).
    fps : frames per second of the baked clips.
    hip_height_m : the animal's real hip height in metres; meshes carry no units, so
        this sets g in mesh units for the Froude-number speed of each gait.
    bvh : optional path: the first clip is also written as BVH.

    Returns
    -------
    list of ClipSummary, one per gait.
    """
    from .anim.frame import clip_to_file, to_canonical
    from .anim.gait import G, generate_gait, hip_height, resolve_gait
    from .anim.metrics import motion_metrics
    from .io.bvh import write_bvh
    from .io.gltf_anim import add_clips_to_glb, read_glb_skeleton

    gaits = tuple(gaits)
    if not gaits:
        raise ValueError("gaits: expected at least one gait name, got none")
    if not (hip_height_m > 0 and np.isfinite(hip_height_m)):
        raise ValueError(f"hip_height_m: expected metres > 0, got {hip_height_m!r}")
    glb = read_glb_skeleton(rigged)
    canon, frame = to_canonical(glb.animation_rest)  # a rig bound sitting still walks standing
    h = hip_height(canon)
    upm = h / hip_height_m
    root = canon.names[[j for j, p in enumerate(canon.parents) if p < 0][0]]
    clips, summaries = [], []
    for name in gaits:
        gait = resolve_gait(name)
        fr = _FROUDE[gait]
        speed = float(np.sqrt(fr * G * upm * h))
        res = generate_gait(canon, gait, speed, duration, fps=fps, in_place=True, name=name, units_per_metre=upm)
        m = motion_metrics(res.clip, canon, paw_targets=res.paw_targets)
        summaries.append(ClipSummary(name, gait, speed, fr, float(res.clip.duration), float(m.foot_skating_hip),
                                     _mean_finite(m.duty)))
        clips.append(clip_to_file(res.clip, frame, root))
    add_clips_to_glb(rigged, clips, out)
    if bvh is not None:
        write_bvh(bvh, clips[0], glb.animation_rest, inputs=[rigged, *inputs])
    return summaries


def _mean_finite(x) -> float | None:
    x = np.asarray(x, dtype=np.float64)
    x = x[np.isfinite(x)]
    return float(x.mean()) if x.size else None


def check_process_options(*, gaits=DEFAULT_GAITS, fps: float = 30.0, duration: float = 3.0,
                          hip_height_m: float = 0.5, up=None, forward=None, landmarks=None, name: str | None = None,
                          report: bool = True) -> None:
    """Check `process_mesh`'s options without a mesh (ValueError naming the option).

    ``quadrig batch`` runs it once before starting any task.
    """
    from .anim.gait import resolve_gait
    from .geometry.parse_axis import parse_axis

    if isinstance(gaits, str) or not all(isinstance(g, str) for g in gaits):
        raise TypeError(f"gaits: expected a sequence of gait names, got {gaits!r}")
    for g in gaits:
        resolve_gait(g)
    for label, v, lo, hi in (("fps", fps, 1.0, 1000.0), ("duration", duration, 1e-9, np.inf),
                             ("hip_height_m", hip_height_m, 1e-9, np.inf)):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (lo <= v <= hi and np.isfinite(v)):
            raise ValueError(f"{label}: expected a number in [{lo:g}, {hi:g}], got {v!r}")
    parse_axis(up, "up")
    parse_axis(forward, "forward")
    if landmarks is not None and not Path(landmarks).is_file():
        raise ValueError(f"landmarks: no such file {str(landmarks)!r}")
    if name is not None and (not isinstance(name, str) or not name or "/" in name or name.startswith(".")):
        raise ValueError(f"name: expected a plain file stem, got {name!r}")
    if not isinstance(report, bool):
        raise TypeError(f"report: expected True or False, got {report!r}")


def process_mesh(input_path, out_dir, *, gaits=DEFAULT_GAITS, fps: float = 30.0, duration: float = 3.0,
                 hip_height_m: float = 0.5, up=None, forward=None, landmarks=None, name: str | None = None,
                 report: bool = True) -> dict:
    """Fit, skin and animate one mesh, writing every output into ``out_dir``.

    Parameters
    ----------
    input_path : mesh file (.glb, .gltf, .obj, .ply, .stl, .off); never modified.
    out_dir : existing or new folder for the outputs.
    gaits, fps, duration, hip_height_m : see `animate_glb`; ``gaits=()`` skips animation.
    up, forward : axis overrides for orientation detection ("+y", "-x", ...).
    landmarks : optional landmarks JSON path (file frame) to fit to instead of the
        automatic fit.
    name : output file stem (default: the input's stem).
    report : also write the three-view PNG of the fit.

    Returns
    -------
    dict with "outputs" (kind → path), "seconds" (stage → s), "params", "fit"
    (mean/max target error in mesh units) and "clips" (per-gait summaries), ready
    for JSON.
    """
    from .files.atomic import OutputPlan, reading, staged_path
    from .io.gltf import write_rigged_glb, write_skeleton_glb
    from .io.mesh import load_mesh
    from .skeleton.params_io import save_params

    check_process_options(gaits=gaits, fps=fps, duration=duration, hip_height_m=hip_height_m, up=up,
                          forward=forward, landmarks=landmarks, name=name, report=report)
    src = Path(input_path)
    out = Path(out_dir)
    stem = name or src.stem
    gaits = tuple(gaits)
    outputs = {"params": str(out / f"{stem}.params.json"), "skeleton": str(out / f"{stem}.skeleton.glb"),
               "rigged": str(out / f"{stem}.rigged.glb")}
    if gaits:
        outputs["animated"] = str(out / f"{stem}.animated.glb")
        outputs["bvh"] = str(out / f"{stem}.{gaits[0]}.bvh")
    seconds: dict[str, float] = {}
    clips: list[ClipSummary] = []
    with OutputPlan(outputs, {"input": src, "landmarks": landmarks}, dirs={"out_dir": out}):
        t = time.perf_counter()
        with reading("input", src):
            mesh = load_mesh(src, up=up, forward=forward)
        seconds["load"] = time.perf_counter() - t

        with reading("landmarks", landmarks):
            rig = rig_mesh(mesh, "auto" if landmarks is None else "landmarks", landmarks=landmarks, up=up,
                           forward=forward)
        fit = rig.fit
        seconds["fit"], seconds["skin"] = rig.fit_seconds, rig.weight_seconds
        t = time.perf_counter()
        save_params(outputs["params"], fit.params)
        write_skeleton_glb(outputs["skeleton"], fit.skeleton)
        write_rigged_glb(outputs["rigged"], mesh, rig.skeleton, rig.weights, standing=rig.standing)
        if report:
            from .fit.report import write_report

            written = write_report(out, mesh, fit, name=stem)
            outputs["fit_table"], outputs["fit_views"] = str(written["table"]), str(written["image"])
        seconds["export"] = time.perf_counter() - t

        if gaits:
            t = time.perf_counter()
            clips = animate_glb(staged_path(outputs["rigged"]), outputs["animated"], gaits, duration=duration,
                                fps=fps, hip_height_m=hip_height_m, bvh=outputs["bvh"])
            seconds["animate"] = time.perf_counter() - t
    from .fit.orient_confirm import confidence_json, orientation_lines

    return {
        "input": str(src),
        "vertices": int(mesh.vertices.shape[0]),
        "outputs": outputs,
        "params": fit.params.to_dict(),
        "fit": {"target_error_mean": float(np.mean(fit.errors.per_joint)),
                "target_error_max": float(np.max(fit.errors.per_joint)),
                **confidence_json(fit.orientation), "warnings": orientation_lines(fit.orientation, str(src))},
        "clips": [c.__dict__ for c in clips],
        "seconds": {k: round(v, 4) for k, v in seconds.items()},
    }


process_mesh.check_options = check_process_options
