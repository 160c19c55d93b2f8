"""Landmark fitting (the paper's eq. 12): control parameters and placement from target joints.

``fit_landmarks`` minimises Σ wⱼ ‖pⱼ(c, T) − pⱼ*‖² over the control parameters c (all
of them, or those named in ``free``) within their bounds, and over a root placement T
(translation and yaw about the up axis), since a mesh is rarely centred on the origin
facing +Z. Targets and results are in the *file's* frame; an `Orientation` says how
that frame relates to quadrig's canonical one (+Y up, +Z forward), identity by default.

The optimisers (a box Levenberg–Marquardt with Broyden updates by default, scipy
``least_squares`` trust-region reflective as the reference) work in normalised
variables whose bounds are a box: each length is ``scale · (lo₁ + u · (hi₁ − lo₁))``
with ``u ∈ [0, 1]`` and the range ``[lo₁, hi₁]`` of `ParamModel.bounds` at scale 1, each
angle is ``lo + u · (hi − lo)``, and the scale is ``scale₀ · exp(v)``. A length that is
not free keeps its ``u``, so it follows the scale.

Robustness. The LM stops on first-order optimality and relative progress (see
`_lm_box`), not after a count of evaluations, and then restarts out of the local
minima the model is known to have (`quadrig.fit.lm_restarts.restart_starts`): a tail curled the wrong way
(when the tail fits worse than the rest) and an ankle angle beyond its leg's reach
(where the cost is flat in it). Each restart is a short trial, kept only if it gets
below the cost already reached; after one is kept, the minima are looked for again
from its solution (`RESTART_ROUNDS`), since a leg brought into reach may still lie
beyond it at the end (a kind of restart whose trial did not gain is not tried again:
the tail's and the legs' minima barely interact).

Speed (the 10 ms goal for a live drag): the placement and scale columns of the
Jacobian are analytic, the others come from `ParamModel.derivatives` (exact through
the linear and rotation edits, one batched difference of the leg IK); a cold start
(the rest pose) takes its Jacobian from derivatives cached once per `ParamModel`,
which the model's scale equivariance makes valid at any scale; and evaluations inside
the box skip the parameter range check.
"""

from __future__ import annotations

import math
import time
import weakref
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from ..skeleton import PARAM_NAMES, ControlParams, Skeleton, param_model
from ..skeleton.params import ANGLE_PARAMS, LENGTH_PARAMS
from .errors import JointErrors, joint_errors
from .landmark_files import landmark_weights_from_json, landmarks_from_json, load_landmark_weights, load_landmarks
from .lm_box import _forward_differences, _lm_box, stall_fraction
from .lm_restarts import RESTART_ROUNDS, TRIAL_NFEV, restart_starts
from .orient import Orientation

__all__ = ["FitResult", "fit_landmarks", "load_landmarks", "landmarks_from_json", "load_landmark_weights",
           "landmark_weights_from_json", "ROOT_DOFS", "SHAPE_PARAMS",
           "place_skeleton", "identity_orientation"]

#: Every control parameter but the scale: what a fit to the semantic joints alone solves
#: for (`fit_auto`, the viewer's landmark drag). With every length and both leg stretches
#: free, those joints barely feel the scale (about 1e-4 relative): a free scale would end
#: wherever the noise puts it, and with it the size of the joints no target reaches (ears,
#: jaw, toes). Held, it keeps its start (the similarity size, or the user's choice).
SHAPE_PARAMS: tuple[str, ...] = tuple(n for n in PARAM_NAMES if n != "scale")

#: Degrees of freedom of the root placement: translation along canonical x, y, z and yaw about +Y.
ROOT_DOFS: tuple[str, ...] = ("x", "y", "z", "yaw")


@dataclass(frozen=True)
class FitResult:
    """The outcome of a skeleton fit.

    Attributes
    ----------
    params : ControlParams, lengths in mesh units.
    skeleton : Skeleton in the file's frame (its root carries the placement).
    skeleton_canonical : Skeleton standing on y = 0 facing +Z (``apply_params`` output).
    errors : JointErrors of the fitted joints against the targets (file frame, mesh units).
    total_sum, total_rss : float, Σeⱼ and √(Σeⱼ²) of ``errors``.
    seconds : float, wall time of the fit.
    iterations : int, objective evaluations of the optimiser (with method "lm", a
        Jacobian counts as one).
    T_file_skel : (4, 4) float64, maps ``skeleton_canonical`` points into the file frame.
    yaw : float, radians about canonical +Y. translation : (3,) canonical-frame offset.
    orientation : Orientation between file and canonical frames.
    targets : dict name → (3,) file-frame targets that were fitted.
    standing : Skeleton or None, file frame: the skeleton the control parameters give
        (standing, placed) when a pose stage (`quadrig.fit.pose`) posed ``skeleton`` to
        the mesh; the same bones, only local rotations differ. None when no pose stage ran.
    """

    params: ControlParams
    skeleton: Skeleton
    skeleton_canonical: Skeleton
    errors: JointErrors
    total_sum: float
    total_rss: float
    seconds: float = field(compare=False)
    iterations: int
    T_file_skel: np.ndarray
    yaw: float
    translation: np.ndarray
    orientation: Orientation
    targets: dict
    standing: Skeleton | None = None

    def joints(self) -> dict[str, list[float]]:
        """Every joint's position in the file frame, name → [x, y, z]."""
        return self.skeleton.joint_dict()

    def to_json(self) -> dict:
        from .orient_confirm import confidence_json

        return {"params": self.params.to_dict(), "joints": self.joints(), "seconds": self.seconds,
                **confidence_json(self.orientation)}


def identity_orientation() -> Orientation:
    """The orientation of a file that is already canonical (+Y up, +Z forward, no offset)."""
    return Orientation(np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0]), np.eye(3), np.zeros(3), 0.0, ())


# -- placement --------------------------------------------------------------------------
def _yaw_matrix(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _T_file_skel(orientation: Orientation, yaw: float, translation: np.ndarray) -> np.ndarray:
    R_fc = orientation.R_file_canon
    T = np.eye(4)
    T[:3, :3] = R_fc @ _yaw_matrix(yaw)
    T[:3, 3] = R_fc @ (translation - orientation.t_canon_file)
    return T


def place_skeleton(skeleton: Skeleton, T_file_skel: np.ndarray) -> Skeleton:
    """``skeleton`` with its root(s) moved by the rigid transform ``T_file_skel`` (4, 4)."""
    t = skeleton.translations.copy()
    q = skeleton.rotations.copy()
    R = T_file_skel[:3, :3]
    r = Rotation.from_matrix(R)
    for j, p in enumerate(skeleton.parents):
        if p < 0:
            t[j] = R @ t[j] + T_file_skel[:3, 3]
            q[j] = (r * Rotation.from_quat(q[j])).as_quat()
    return skeleton.with_locals(translations=t, rotations=q)


def _similarity_init(P: np.ndarray, Q: np.ndarray, w: np.ndarray):
    """Scale, yaw and translation that best map rest points P onto canonical targets Q."""
    wn = w / w.sum()
    pc, qc = wn @ P, wn @ Q
    dp, dq = P - pc, Q - qc
    sp = float(wn @ (dp * dp).sum(axis=1))
    sq = float(wn @ (dq * dq).sum(axis=1))
    scale = math.sqrt(sq / sp) if sp > 0 and sq > 0 else None
    # Yaw about +Y: with a = z + i·x, Ry(θ) multiplies a by e^{iθ}.
    a = (dp[:, 2] + 1j * dp[:, 0]) * (scale or 1.0)
    b = dq[:, 2] + 1j * dq[:, 0]
    z = complex((wn * np.conj(a) * b).sum())
    yaw = math.atan2(z.imag, z.real) if abs(z) > 1e-12 * (np.abs(b).max() + 1e-300) ** 2 else 0.0
    return scale, yaw, qc, pc


# -- the fit ----------------------------------------------------------------------------
def _positions(model, params: ControlParams) -> np.ndarray:
    """``model.world_positions(params)`` without the range check (the caller keeps every
    value inside its bounds)."""
    return model.positions_from_vector(params.to_vector())


class _Problem:
    """Normalised variables ↔ (params, placement), and the eq. 12 residuals."""

    def __init__(self, model, init: ControlParams, free, root_free, idx, Q, sw, reg):
        self.model = model
        self.b1 = model.bounds(1.0)
        self.init = init
        self.free = free
        self.root_free = root_free
        self.idx = idx
        self.Q = Q  # canonical-frame targets
        self.sw = sw  # sqrt weights, (N, 1)
        self.reg = reg
        self.s0 = init.scale
        self.u0 = {n: self._to_u(n, getattr(init, n), init.scale) for n in PARAM_NAMES if n != "scale"}
        # Vector form of the map u → value, in PARAM_NAMES order (the scale's slot is set apart).
        self._si = PARAM_NAMES.index("scale")
        self._lo = np.array([0.0 if n == "scale" else self.b1[n][0] for n in PARAM_NAMES])
        self._span = np.array([0.0 if n == "scale" else self.b1[n][1] - self.b1[n][0] for n in PARAM_NAMES])
        self._u = np.array([0.0 if n == "scale" else self.u0[n] for n in PARAM_NAMES])
        self._is_len = np.array([n in LENGTH_PARAMS for n in PARAM_NAMES])
        self._fixed_ang = np.array([n in ANGLE_PARAMS and n not in free for n in PARAM_NAMES])
        self._init_vec = np.array(init.to_vector())
        self._free_ix = np.array([PARAM_NAMES.index(n) for n in free], dtype=int)
        self._scale_pos = free.index("scale") if "scale" in free else None
        self._k = len(free)
        self._len_ix = np.flatnonzero(self._is_len)
        self._fixed_ang_ix = np.flatnonzero(self._fixed_ang)
        self._fixed_ang_val = self._init_vec[self._fixed_ang_ix]
        self._yaw_pos = self._k + root_free.index("yaw") if "yaw" in root_free else None
        self._tr_ix = np.array([i for i, d in enumerate("xyz") if d in root_free], dtype=int)
        self._tr_pos = np.array([self._k + root_free.index(d) for d in "xyz" if d in root_free], dtype=int)
        self.nfev = 0
        # For `jacobian`: the free parameters other than the scale, each one's d value / d u
        # at scale 1 (its span) and whether it is a length (times the scale).
        self._not_scale = np.array([n != "scale" for n in free], dtype=bool)
        self._other_names = [n for n in free if n != "scale"]
        other_ix = self._free_ix[self._not_scale]
        self._other_span, self._other_len = self._span[other_ix], self._is_len[other_ix]

    def _to_u(self, name, value, scale):
        lo, hi = self.b1[name]
        if name in LENGTH_PARAMS:
            value = value / scale
        return (value - lo) / (hi - lo)

    def bounds_box(self):
        lo, hi = [], []
        for n in self.free:
            if n == "scale":
                a, b = self.b1["scale"]
                lo.append(math.log(a / self.s0))
                hi.append(math.log(b / self.s0))
            else:
                lo.append(0.0)
                hi.append(1.0)
        lo += [-np.inf] * len(self.root_free)
        hi += [np.inf] * len(self.root_free)
        return np.array(lo), np.array(hi)

    def x0(self, yaw0, tr0):
        x = [0.0 if n == "scale" else min(max(self.u0[n], 0.0), 1.0) for n in self.free]
        root = {"x": tr0[0] / self.s0, "y": tr0[1] / self.s0, "z": tr0[2] / self.s0, "yaw": yaw0}
        return np.array(x + [root[d] for d in self.root_free])

    def with_values(self, x: np.ndarray, values: dict) -> np.ndarray:
        """A copy of ``x`` with free angles or ratios set to ``values`` (name → value,
        clipped into range); names that are not free are ignored."""
        x = x.copy()
        for n, v in values.items():
            if n in self.free and n not in LENGTH_PARAMS and n != "scale":
                lo, hi = self.b1[n]
                x[self.free.index(n)] = min(max((v - lo) / (hi - lo), 0.0), 1.0)
        return x

    def decode(self, x, yaw0, tr0):
        """Normalised variables → (parameter vector in `PARAM_NAMES` order, yaw, canonical
        translation); the vector is inside the box, as `ParamModel.positions_from_vector` needs."""
        k = self._k
        u = self._u.copy()
        u[self._free_ix] = x[:k]
        # u is kept a hair inside [0, 1] so rounding never leaves the validated range.
        np.minimum(np.maximum(u, 1e-13, out=u), 1.0 - 1e-13, out=u)
        scale = self.s0 * math.exp(x[self._scale_pos]) if self._scale_pos is not None else self.s0
        v = self._lo + u * self._span
        v[self._len_ix] *= scale
        v[self._fixed_ang_ix] = self._fixed_ang_val
        v[self._si] = scale
        yaw = x[self._yaw_pos] if self._yaw_pos is not None else yaw0
        tr = np.array(tr0, dtype=np.float64)
        tr[self._tr_ix] = x[self._tr_pos] * self.s0
        return v, yaw, tr

    def residuals(self, x, yaw0, tr0):
        self.nfev += 1
        v, yaw, tr = self.decode(x, yaw0, tr0)
        P = self.model.positions_from_vector(v)[self.idx]
        r = ((P @ _yaw_matrix(yaw).T + tr - self.Q) * self.sw).ravel()
        if self.reg > 0:
            # The pull towards init: u − u₀ for each free parameter, log-scale itself.
            r = np.concatenate([r, self.reg * self.s0 * (x[: self._k] - self._u[self._free_ix])])
        return r


    def _assemble(self, dP, P, yaw):
        """Residual Jacobian from dP (n_free, N, 3), the model joints' derivatives with
        respect to the free parameters' normalised variables, and the joints P (N, 3):
        the placement columns are analytic (translation, yaw), and so are the
        regularisation rows."""
        R = _yaw_matrix(yaw)
        c, s = math.cos(yaw), math.sin(yaw)
        dR = np.array([[-s, 0.0, c], [0.0, 0.0, 0.0], [-c, 0.0, -s]])
        N, k = len(P), len(dP)
        J = np.zeros((3 * N + (k if self.reg > 0 else 0), k + len(self.root_free)))
        if k:
            J[: 3 * N, :k] = (np.einsum("kna,ba->knb", dP, R) * self.sw).reshape(k, -1).T
        for i, dof in enumerate(self.root_free, start=k):
            if dof == "yaw":
                J[: 3 * N, i] = ((P @ dR.T) * self.sw).ravel()
            else:
                J["xyz".index(dof): 3 * N: 3, i] = self.s0 * self.sw[:, 0]
        if self.reg > 0:
            J[3 * N + np.arange(k), np.arange(k)] = self.reg * self.s0
        return J

    def jacobian(self, x, f, yaw0, tr0, hi):
        """(m, n) Jacobian at x, analytic for the placement and the scale (the model is
        scale-equivariant: the derivative of log-scale is P itself), from
        `ParamModel.derivatives` for the other parameters (exact for the linear and
        rotation edits, forward differences of the leg IK and the rotation angles,
        stepping inwards at an upper bound); returns (J, evaluations)."""
        k = self._k
        yaw = x[self._yaw_pos] if self._yaw_pos is not None else yaw0
        base = self.decode(x, yaw0, tr0)[0]
        h = 1.49e-8 * np.maximum(1.0, np.abs(x[:k]))
        h = np.where(x[:k] + h > hi[:k], -h, h)
        others = self._not_scale
        by_scale = np.where(self._other_len, base[0], 1.0)
        P_all, D = self.model.derivatives(base, self._other_names, h[others] * self._other_span * by_scale)
        dP = np.empty((k, len(self.idx), 3))
        dP[others] = D[:, self.idx] * (self._other_span * by_scale)[:, None, None]
        if self._scale_pos is not None:
            dP[self._scale_pos] = P_all[self.idx]
        self.nfev += 1
        return self._assemble(dP, P_all[self.idx], yaw), 1

    def rest_jacobian(self, x, yaw0, P):
        """The Jacobian at the rest parameters (``init`` = rest), from the model's cached
        derivatives at scale 1: the model is scale-equivariant, so at scale s every
        derivative is s times the one at scale 1, and that of log-scale is P itself
        (the targeted joints (N, 3) at ``init``, which the caller has)."""
        dP = self.s0 * _rest_derivatives(self.model)[self._free_ix][:, self.idx]
        if self._scale_pos is not None:
            dP[self._scale_pos] = P
        yaw = x[self._yaw_pos] if self._yaw_pos is not None else yaw0
        return self._assemble(dP, P, yaw)


_REST_DERIVATIVES: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def _rest_derivatives(model) -> np.ndarray:
    """(len(PARAM_NAMES), J, 3) derivatives of every joint with respect to each parameter's
    normalised variable u, at the rest parameters and scale 1 (central differences,
    computed once per `ParamModel`). The scale's row is unused (0)."""
    D = _REST_DERIVATIVES.get(model)
    if D is None:
        rest = model.rest_params(1.0)
        b1 = model.bounds(1.0)
        D = np.zeros((len(PARAM_NAMES), model.skeleton.num_joints, 3))
        for i, n in enumerate(PARAM_NAMES):
            if n == "scale":
                continue
            lo, hi = b1[n]
            h = 1e-6 * (hi - lo)
            v = getattr(rest, n)
            a = _positions(model, rest.replace(**{n: v + h}))
            b = _positions(model, rest.replace(**{n: v - h}))
            D[i] = (a - b) / 2e-6
        _REST_DERIVATIVES[model] = D
    return D


def _check_names(names, skeleton: Skeleton, label: str):
    unknown = [n for n in names if not skeleton.has(n)]
    if unknown:
        raise ValueError(f"{label}: unknown joint name(s) {unknown}; the skeleton has {list(skeleton.names)}")


def fit_landmarks(skeleton: Skeleton, targets: dict, weights: dict | None = None, free=None, *,
                  init: ControlParams | None = None, orientation: Orientation | None = None,
                  root_free=ROOT_DOFS, root_fixed: dict | None = None, regularization: float = 0.0, tol: float = 1e-10,
                  method: str = "lm", max_nfev: int | None = None, restarts: bool = True) -> FitResult:
    """Fit control parameters and root placement to target joint positions (paper eq. 12).

    Parameters
    ----------
    skeleton : Skeleton, the rest skeleton (e.g. `reference_skeleton()`), +Y up, +Z forward.
    targets : dict joint name → (3,) position in the file frame, mesh units.
    weights : dict joint name → weight ≥ 0 (default 1 for every target).
    free : iterable of parameter names to optimise (default: all of `PARAM_NAMES`).
        The others keep their value in ``init`` (lengths keep their ratio to the scale).
    init : ControlParams to start from (default: the rest values at the scale that best
        matches the targets' spread).
    orientation : Orientation from the file frame to the canonical one (default: identity,
        the file is already +Y up and +Z forward).
    root_free : subset of `ROOT_DOFS` of the placement to optimise (others stay at the
        similarity estimate, or at ``root_fixed``).
    root_fixed : dict dof → value fixing placement dofs not in ``root_free``: "x", "y", "z"
        in canonical mesh units, "yaw" in radians (e.g. ``{"y": 0.0}`` keeps the paws on
        the detected floor).
    regularization : float ≥ 0, pulls each free normalised parameter towards ``init``
        (useful with few targets; 0 reproduces eq. 12 exactly).
    tol : float, relative tolerance on the cost decrease, the step and the gradient;
        the LM also stops where ``min(1e-3, 1e5·tol)`` of the cost is all that five
        steps and a measured model can gain (a crawl along a flat, curved valley).
    method : "lm" (default: box Levenberg–Marquardt with Broyden updates and restarts
        out of known local minima, fast) or "trf" (scipy ``least_squares`` with a
        finite-difference Jacobian, from the start only: the reference).
    max_nfev : int or None, cap on objective evaluations.
    restarts : bool, whether method "lm" then tries the known local minima
        (`quadrig.fit.lm_restarts.restart_starts`); False for a refit from an ``init`` that already went
        through them, which should stay in its basin.

    Returns
    -------
    FitResult, joints in the file frame.

    Raises
    ------
    ValueError for unknown joint or parameter names, non-finite targets, negative weights.
    """
    t_start = time.perf_counter()
    if not isinstance(skeleton, Skeleton):
        raise TypeError(f"skeleton: expected Skeleton, got {type(skeleton).__name__}")
    if not isinstance(targets, dict) or not targets:
        raise ValueError(f"targets: expected a non-empty dict of joint name → (3,) position, got {targets!r:.80}")
    model = param_model(skeleton)
    names = list(targets)
    _check_names(names, skeleton, "targets")
    T = np.array([np.asarray(targets[n], dtype=np.float64).reshape(-1) for n in names]) if names else None
    if T.shape != (len(names), 3):
        raise ValueError(f"targets: each position must be (3,), got array of shape {T.shape}")
    if not np.isfinite(T).all():
        raise ValueError("targets: positions must be finite numbers")
    w = np.ones(len(names))
    if weights is not None:
        if not isinstance(weights, dict):
            raise TypeError(f"weights: expected a dict name → weight, got {type(weights).__name__}")
        extra = set(weights) - set(names)
        if extra:
            raise ValueError(f"weights: name(s) {sorted(extra)} are not in targets")
        for i, n in enumerate(names):
            if n in weights:
                v = float(weights[n])
                if not (math.isfinite(v) and v >= 0):
                    raise ValueError(f"weights: {n!r} must be a finite number ≥ 0, got {weights[n]!r}")
                w[i] = v
        if not w.sum() > 0:
            raise ValueError("weights: at least one target needs a positive weight")
    free = tuple(PARAM_NAMES) if free is None else tuple(free)
    bad = [n for n in free if n not in PARAM_NAMES]
    if bad:
        raise ValueError(f"free: unknown parameter(s) {bad}; known: {list(PARAM_NAMES)}")
    free = tuple(n for n in PARAM_NAMES if n in free)
    root_free = tuple(root_free)
    bad = [d for d in root_free if d not in ROOT_DOFS]
    if bad:
        raise ValueError(f"root_free: unknown placement dof(s) {bad}; expected a subset of {list(ROOT_DOFS)}")
    if not isinstance(restarts, bool):
        raise TypeError(f"restarts: expected a bool, got {type(restarts).__name__}")
    if method not in ("lm", "trf"):
        raise ValueError(f"method: expected 'lm' or 'trf', got {method!r}")
    if not (isinstance(regularization, (int, float)) and regularization >= 0):
        raise ValueError(f"regularization: expected a number ≥ 0, got {regularization!r}")
    orientation = orientation or identity_orientation()
    if not isinstance(orientation, Orientation):
        raise TypeError(f"orientation: expected Orientation, got {type(orientation).__name__}")

    idx = np.array([skeleton.index(n) for n in names])
    tail_joints = set(skeleton.descendants(skeleton.index("tail_base")).tolist()) - {skeleton.index("tail_base")}
    tail_rows = np.array([i in tail_joints for i in idx.tolist()])
    Q = orientation.to_canonical(T)
    P1 = model.world_positions(model.rest_params(1.0))[idx]
    s_est, yaw0, qc, pc = _similarity_init(P1, Q, w)
    at_rest = init is None
    if init is None:
        scale = s_est if s_est and len(names) >= 3 else 1.0
        lo, hi = model.bounds(1.0)["scale"]
        init = model.rest_params(min(max(scale, lo), hi))
    elif not isinstance(init, ControlParams):
        raise TypeError(f"init: expected ControlParams, got {type(init).__name__}")
    model.validate(init)
    root_fixed = dict(root_fixed or {})
    for dof in root_fixed:
        if dof not in ROOT_DOFS or dof in root_free:
            raise ValueError(f"root_fixed: {dof!r} must be one of {list(ROOT_DOFS)} "
                             f"and not in root_free {list(root_free)}")
    yaw0 = float(root_fixed.get("yaw", yaw0))
    # Translation that puts the (scaled, yawed) rest centroid on the target centroid.
    P_init = model.world_positions(init)[idx]
    tr0 = qc - _yaw_matrix(yaw0) @ (P_init.T @ (w / w.sum()))
    for i, dof in enumerate("xyz"):
        if dof in root_fixed:
            tr0[i] = float(root_fixed[dof])

    prob = _Problem(model, init, free, root_free, idx, Q, np.sqrt(w)[:, None], float(regularization))
    lo, hi = prob.bounds_box()
    x0 = np.clip(prob.x0(yaw0, tr0), lo, hi)
    # The cached rest Jacobian holds only where the start is the rest pose itself (a
    # custom skeleton's rest value may lie outside a range, and the start is clipped).
    at_rest = at_rest and all(0.0 <= u <= 1.0 for u in prob.u0.values())
    if len(x0):
        def fun(x):
            return prob.residuals(x, yaw0, tr0)

        if method == "lm":
            def jac(x, f):
                return prob.jacobian(x, f, yaw0, tr0, hi)

            J0 = prob.rest_jacobian(x0, yaw0, P_init) if at_rest else None
            # Exact targets are met to rounding: stop there (1e-13 of the size, per target).
            floor = (1e-13 * prob.s0) ** 2 * len(names)
            cap = max_nfev or 200 * (len(x0) + 1)
            x, f, J = _lm_box(fun, x0, lo, hi, tol, cap, jac, J0, floor)
            cost = float(f @ f)
            lost = set()  # the kinds of restart whose trial did not gain
            for _ in range(RESTART_ROUNDS if restarts else 0):
                if cost <= floor:
                    break
                gained = False
                for kind, xs, related in restart_starts(prob, x, f, tail_rows, yaw0, tr0):
                    if kind in lost:
                        continue  # tried in vain from an earlier solution
                    # The start differs from x in a few variables: only their columns (and
                    # those of the parameters they interact with) are measured again.
                    cols = sorted(set(np.flatnonzero(xs != x).tolist()) | related)
                    fs = fun(xs)
                    Js = J.copy()
                    Js[:, cols] = _forward_differences(fun, xs, fs, hi, cols)[:, cols]
                    # A short trial first: most restarts do not lead below the cost
                    # already reached, and are dropped after `TRIAL_NFEV` evaluations.
                    xr, fr, Jr = _lm_box(fun, xs, lo, hi, tol, TRIAL_NFEV, jac, Js, floor, fs)
                    # It must gain more than the LM's stopping leaves ungained: a trial that
                    # falls back into the same minimum ties it to rounding, and is dropped.
                    if float(fr @ fr) < cost * (1.0 - stall_fraction(tol)):
                        xr, fr, Jr = _lm_box(fun, xr, lo, hi, tol, cap, jac, Jr, floor, fr)
                        x, f, J, cost = xr, fr, Jr, float(fr @ fr)
                        gained = True
                        break  # the known minima are looked for again from the new solution
                    lost.add(kind)
                if not gained:
                    break
        else:
            x = least_squares(fun, x0, bounds=(lo, hi), method="trf", x_scale="jac",
                              ftol=tol, xtol=tol, gtol=tol, max_nfev=max_nfev).x
    else:
        x = x0
    v, yaw, tr = prob.decode(x, yaw0, tr0)
    return _result(skeleton, ControlParams.from_vector(v), yaw, tr, orientation, targets, names, prob.nfev, t_start)


def _result(skeleton, params, yaw, tr, orientation, targets, names, nfev, t_start) -> FitResult:
    model = param_model(skeleton)
    canon = model.apply(params)
    T = _T_file_skel(orientation, yaw, tr)
    placed = place_skeleton(canon, T)
    P = placed.world_positions()
    actual = {n: P[skeleton.index(n)] for n in names}
    errs = joint_errors(actual, {n: np.asarray(targets[n], dtype=np.float64) for n in names})
    return FitResult(params, placed, canon, errs, errs.total_sum, errs.total_rss,
                     time.perf_counter() - t_start, int(nfev), T, float(yaw), np.asarray(tr, dtype=np.float64),
                     orientation, {n: np.asarray(targets[n], dtype=np.float64) for n in names})
