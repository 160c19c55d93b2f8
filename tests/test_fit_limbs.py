"""`quadrig.fit.limbs`: which branches of the curve skeleton are the legs, in any pose."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from quadrig.fit.bones import LEG_CHAINS
from quadrig.fit.limbs import LIMB_CONSTANTS, Limb, _match, find_limbs
from quadrig.fit.orient import axis_name, detect_orientation
from quadrig.geometry import mesh_from_arrays

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import variants  # noqa: E402  (benchmarks/variants.py: posed rigs with ground truth)

#: The body's surface, for the midline and the width: a box 0.6 wide, 1 high, 2 long.
BODY = np.array([[x, y, z] for x in (-0.3, 0.3) for y in (0.0, 1.0) for z in (-1.0, 1.0)])


def _branch(tip, junction):
    """A branch from ``tip`` straight to ``junction`` and on to the torso's centre (canonical)."""
    line = np.vstack([np.linspace(tip, junction, 5), np.linspace(junction, [0.0, 0.6, 0.0], 4)[1:]])
    return Limb(line, np.full(len(line), 0.05), 5, np.asarray(tip, dtype=np.float64))


def _legs(cands):
    legs, _, _, _ = _match(cands, BODY, 1.0, 2.0, LIMB_CONSTANTS)
    return {k: next((i for i, c in enumerate(cands) if c is lb), -1) for k, lb in legs.items()}


def test_a_low_branch_without_a_mirror_partner_is_not_taken_for_a_leg():
    # A lying animal: four folded legs with their paws raised, two by two mirrored, and a
    # bushy tail's fork on the floor on one side behind them: the four lowest tips hold three
    # on one side, so the legs are taken by pairs.
    cands = [_branch([0.25, 0.22, 0.5], [0.15, 0.4, 0.5]), _branch([-0.25, 0.215, 0.5], [-0.15, 0.4, 0.5]),
             _branch([0.25, 0.20, -0.2], [0.15, 0.4, -0.2]), _branch([-0.25, 0.21, -0.2], [-0.15, 0.4, -0.2]),
             _branch([-0.2, 0.02, -0.8], [-0.05, 0.3, -0.7])]
    assert _legs(cands) == {"front_l": 0, "front_r": 1, "hind_l": 2, "hind_r": 3}


def test_four_lowest_tips_two_on_each_side_stay_the_legs():
    # A raised foreleg whose mirror image lies nearer a bump on the other side than the
    # planted paw there: two tips on each side among the four lowest, so the lowest are kept.
    cands = [_branch([0.25, 0.0, -0.6], [0.15, 0.3, -0.6]), _branch([-0.25, 0.0, -0.6], [-0.15, 0.3, -0.6]),
             _branch([-0.2, 0.01, 0.6], [-0.15, 0.3, 0.5]), _branch([0.2, 0.12, 0.35], [0.15, 0.5, 0.5]),
             _branch([-0.2, 0.23, 0.33], [-0.15, 0.4, 0.4])]
    assert _legs(cands) == {"front_l": 3, "front_r": 2, "hind_l": 0, "hind_r": 1}


@pytest.mark.parametrize("model, pose", [("fox", "sitting_other"), ("quaternius-deer", "sitting_other")])
def test_posed_variants_legs_end_at_their_own_paws(model, pose):
    # Three of the four lowest tips lie on one side of these sitting animals: before
    # pairing, a hind leg was taken for a foreleg on both.
    rig = variants.load_rig(next(p for p in variants.rigged_models() if p.parent.name == model))
    v = variants.posed(rig, [pose])[0]
    mesh = mesh_from_arrays(v.vertices, v.faces)
    o = detect_orientation(mesh, axis_name(v.up), axis_name(v.forward))
    w = mesh.welded()
    limbs = find_limbs(o.to_canonical(w.vertices), w.faces, trace=False)
    body = float(np.ptp(v.vertices @ v.forward))
    for key, chain in LEG_CHAINS.items():
        paw = o.to_canonical(v.truth[[n for n in chain if n in v.truth][-1]])
        assert np.linalg.norm(limbs.legs[key].tip - paw) < 0.12 * body, key
