"""Calibration of `AutoConstants` from artist rigs: what each rig implies, and medians.

`benchmarks/bench_fit.py` uses these for its leave-one-out figure (constants from
the other rigs, error on the one left out).
"""

from __future__ import annotations

import numpy as np

from .estimate import (_FRONT_LEG, _NUMBER_FIELDS, _PAIR_FIELDS, DEFAULT_CONSTANTS, LEG_JOINTS, SPINE_JOINTS,
                       TORSO_JOINTS,
                       AutoConstants, AutoTargets, _leg_column)
from .estimate_legs import _at_height
from .estimate_neck import _arc_at
from .estimate_torso import _neck_anchor, _spine_coords, _torso_frame

__all__ = ["measure_constants", "calibrate_constants", "conditioned_constants", "shared_rig_measures", "MIN_RIGS"]

#: A constant is calibrated only when at least this many rigs measure it.
MIN_RIGS = 2


def measure_constants(est: AutoTargets, truth: dict) -> dict:
    """The constants one artist rig implies, measured as `estimate_targets` applies them.

    Parameters
    ----------
    est : AutoTargets of the rig's mesh (its geometric measures are used, not its targets).
    truth : dict semantic name → (3,) artist joint position in the canonical frame
        (``orientation.to_canonical`` of the landmarks), mesh units. Left/right pairs
        count by their mean; joints the rig does not map are skipped.

    Returns
    -------
    dict key → float, keys ``"torso.<name>.0"`` / ``".1"``, ``"spine.<name>.0"`` / ``".1"``,
    ``"leg.<name>.0"`` / ``".1"``,
    ``"head_arc"``, ``"neck_arc"``, ``"paw_lift"``, ``"knee_top"`` (the fields of `AutoConstants`).
    """
    L, H, b = est.body_length, est.height, est.body
    T = {n: np.asarray(v, dtype=np.float64) for n, v in truth.items()}
    for n in ("hip", "shoulder", "knee", "hock", "elbow", "wrist", "front_paw", "hind_paw"):
        if f"{n}_l" in T and f"{n}_r" in T:
            T[n] = 0.5 * (T[f"{n}_l"] + T[f"{n}_r"])
    out = {}
    for n in TORSO_JOINTS:
        if n in T:
            base, unit, z, trunk = _torso_frame(b, n, L)
            out[f"torso.{n}.0"] = (T[n][1] - base) / unit
            out[f"torso.{n}.1"] = (T[n][2] - z) / trunk
    for n, end in zip(SPINE_JOINTS, ("neck_base", "head")):
        # The rig's own spine: its joint between its own pelvis and neck base (head).
        if n in T and "pelvis" in T and end in T:
            out[f"spine.{n}.0"], out[f"spine.{n}.1"] = _spine_coords(T["pelvis"], T[end], T[n])
    for n in LEG_JOINTS:
        root = "shoulder" if n in _FRONT_LEG else "hip"
        if n in T and root in T and T[root][1] > 0:
            out[f"leg.{n}.0"] = T[n][1] / T[root][1]
            zs = [_at_height(_leg_column(est, n, s), T[n][1])[1] for s in "lr"]
            out[f"leg.{n}.1"] = (T[n][2] - float(np.mean(zs))) / L
    if "knee" in T:
        out["knee_top"] = T["knee"][1] / float(np.mean([est.leg_tops[f"hind_{s}"] for s in "lr"]))
    paws = [T[n][1] for n in ("front_paw", "hind_paw") if n in T]
    if paws:
        out["paw_lift"] = float(np.mean(paws)) / H
    line = est.head_line
    if len(line) >= 3:
        if "head" in T:
            a_head = _arc_at(line, T["head"])
            out["head_arc"] = a_head / L
        if "neck_base" in T and "head" in T:
            a_back = _arc_at(line, _neck_anchor(b))
            if a_back > a_head:
                out["neck_arc"] = (_arc_at(line, T["neck_base"]) - a_head) / (a_back - a_head)
    return out


def calibrate_constants(measurements, base: AutoConstants = DEFAULT_CONSTANTS) -> AutoConstants:
    """AutoConstants from the medians of `measure_constants` over several rigs.

    Parameters
    ----------
    measurements : iterable of dicts returned by `measure_constants`.
    base : AutoConstants whose values stay where fewer than `MIN_RIGS` rigs measure a
        constant.

    Returns
    -------
    AutoConstants.

    Raises
    ------
    ValueError for an empty ``measurements`` or a key `measure_constants` never makes.
    """
    measurements = list(measurements)
    if not measurements:
        raise ValueError("measurements: expected at least one dict from measure_constants, got none")
    values: dict[str, list] = {}
    for m in measurements:
        for k, v in m.items():
            values.setdefault(k, []).append(float(v))
    known = {f"{g}.{n}.{i}" for g, names in _PAIR_FIELDS for n in names for i in (0, 1)} | set(_NUMBER_FIELDS)
    bad = sorted(set(values) - known)
    if bad:
        raise ValueError(f"measurements: unknown key(s) {bad}; expected keys made by measure_constants")
    med = {k: float(np.median(v)) for k, v in values.items() if len(v) >= MIN_RIGS}

    def pairs(group, names):
        old = getattr(base, group)
        return {n: tuple(med.get(f"{group}.{n}.{i}", old[n][i]) for i in (0, 1)) for n in names}

    return AutoConstants(**{g: pairs(g, names) for g, names in _PAIR_FIELDS},
                         **{f: med.get(f, getattr(base, f)) for f in _NUMBER_FIELDS})


def shared_rig_measures() -> dict:
    """The `measure_constants` of each artist rig `DEFAULT_CONSTANTS` was calibrated on:
    dict rig folder name → measures (``fit/data/rig_measures.json``, written by
    ``scripts/measure_rigs.py`` from ``../shared/models``), in the order of the names."""
    import json
    from importlib import resources

    data = json.loads(resources.files("quadrig.fit").joinpath("data/rig_measures.json").read_text())
    return {name: data["rigs"][name] for name in sorted(data["rigs"])}


def conditioned_constants(given: dict, rigs, base: AutoConstants = DEFAULT_CONSTANTS) -> AutoConstants:
    """AutoConstants from the rigs whose conventions are nearest what a few landmarks imply.

    A landmark says where its rig puts that joint relative to the mesh (``given``: the
    `measure_constants` of the landmarks alone); rigs that agree there tend to agree on
    the joints it does not name (a rig that lifts its paw joints to the fetlock also
    puts its pelvis over the tail base). The nearer half of ``rigs``, by the RMS of the
    keys both measure, each divided by its spread over the rigs, gives the medians
    (`calibrate_constants`).

    Parameters
    ----------
    given : dict key → float, `measure_constants` of the landmarks on this mesh.
    rigs : sequence of `measure_constants` dicts (e.g. `shared_rig_measures()`'s values), at least
        `MIN_RIGS`.
    base : AutoConstants for what fewer than `MIN_RIGS` of the nearer rigs measure.

    Returns
    -------
    AutoConstants; `calibrate_constants` of all ``rigs`` when no key of ``given`` is
    measured by every rig.

    Raises
    ------
    ValueError for fewer than `MIN_RIGS` rigs.
    """
    rigs = list(rigs)
    if len(rigs) < MIN_RIGS:
        raise ValueError(f"rigs: expected at least {MIN_RIGS} measure_constants dicts, got {len(rigs)}")
    keys = [k for k in given if all(k in m for m in rigs)]
    if not keys:
        return calibrate_constants(rigs, base)
    A = np.array([[m[k] for k in keys] for m in rigs])
    spread = A.std(axis=0)
    spread[spread == 0] = 1.0
    d = np.sqrt((((A - np.array([given[k] for k in keys])) / spread) ** 2).mean(axis=1))
    near = np.argsort(d, kind="stable")[:max(MIN_RIGS, (len(rigs) + 1) // 2)]
    return calibrate_constants([rigs[i] for i in near], base)
