"""Orientation detection on every model of ../shared/models, and on rotated copies.

Models: Quaternius (CC0), Fox (mesh CC0, rig CC BY 4.0), shiba by zixisun02 (CC BY 4.0),
Spot by Keenan Crane (public domain), koala by Yahoo Japan (CC BY 3.0), cat by BillyD
(CC BY 4.0); see each folder's SOURCE.txt.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from quadrig.fit.orient import axis_name, detect_orientation
from quadrig.io.mesh import load_mesh, mesh_from_arrays

# Up and forward of each file, read off its *.qa.png views: the cat runs along X with
# its head at -X, Spot faces -Z, every other model faces +Z; all stand on -Y.
EXPECTED = {
    "cat-billyd-thingiverse/cat-low-resolution.obj": "-x",
    "fox/Fox.glb": "+z",
    "koala-yahoojapan-thingiverse/koala.obj": "+z",
    "koala-yahoojapan-thingiverse/koala_low_resolution.obj": "+z",
    "quaternius-cow/Cow.glb": "+z",
    "quaternius-deer/Deer.glb": "+z",
    "quaternius-farm-cow/Cow.glb": "+z",
    "quaternius-farm-horse/Horse.glb": "+z",
    "quaternius-farm-llama/Llama.glb": "+z",
    "quaternius-farm-pig/Pig.glb": "+z",
    "quaternius-farm-pug/Pug.glb": "+z",
    "quaternius-farm-sheep/Sheep.glb": "+z",
    "quaternius-farm-zebra/Zebra.glb": "+z",
    "quaternius-horse/Horse.glb": "+z",
    "quaternius-husky/Husky.glb": "+z",
    "shiba-zixisun02/scene.gltf": "+z",
    "spot-keenan-crane/spot_triangulated.obj": "-z",
}


def test_expected_covers_every_model(models_dir):
    files = sorted(str(p.relative_to(models_dir)) for ext in ("glb", "gltf", "obj")
                   for p in models_dir.glob(f"*/*.{ext}"))
    assert files == sorted(EXPECTED)


@pytest.mark.parametrize("rel", sorted(EXPECTED))
def test_detected_on_every_model(models_dir, rel):
    m = load_mesh(models_dir / rel)
    o = detect_orientation(m)
    assert (axis_name(o.up), axis_name(o.forward)) == ("+y", EXPECTED[rel])
    C = o.to_canonical(m.vertices)
    assert abs(C[:, 1].min()) < 1e-9  # floor at y = 0
    np.testing.assert_allclose(o.to_file(C), m.vertices, atol=1e-9)
    assert np.isclose(np.linalg.det(o.R_canon_file), 1.0)


# Right-angle turns of the file (extrinsic xyz Euler angles, degrees); none keeps +Y up.
ROTATIONS = [(90, 0, 0), (-90, 0, 0), (0, 0, 90), (180, 0, 0), (90, 90, 0), (0, 90, -90)]


@pytest.mark.parametrize("rel", ["quaternius-husky/Husky.glb", "cat-billyd-thingiverse/cat-low-resolution.obj",
                                 "spot-keenan-crane/spot_triangulated.obj", "fox/Fox.glb",
                                 "quaternius-farm-llama/Llama.glb"])
@pytest.mark.parametrize("euler", ROTATIONS)
def test_detected_whichever_way_the_file_is_turned(models_dir, rel, euler):
    m = load_mesh(models_dir / rel)
    R = np.round(Rotation.from_euler("xyz", euler, degrees=True).as_matrix())
    turned = mesh_from_arrays(m.vertices @ R.T + [3.0, -2.0, 1.0], m.faces)
    o = detect_orientation(turned)
    fwd = {"+z": [0, 0, 1], "-z": [0, 0, -1], "-x": [-1, 0, 0]}[EXPECTED[rel]]
    np.testing.assert_allclose(o.up, R @ [0, 1, 0], atol=1e-9)
    np.testing.assert_allclose(o.forward, R @ np.array(fwd, dtype=float), atol=1e-9)


def test_overrides(models_dir):
    m = load_mesh(models_dir / "quaternius-husky" / "Husky.glb")
    o = detect_orientation(m, up="+y", forward="-z")
    assert o.detected == () and axis_name(o.forward) == "-z"
    o = detect_orientation(m, forward="+x")
    assert o.detected == ("up",) and axis_name(o.up) == "+y"
    m2 = load_mesh(models_dir / "quaternius-husky" / "Husky.glb", up="+y", forward="-x")
    assert axis_name(detect_orientation(m2).forward) == "-x"


def test_bad_overrides(models_dir):
    m = load_mesh(models_dir / "quaternius-husky" / "Husky.glb")
    with pytest.raises(ValueError, match="two different axes"):
        detect_orientation(m, up="+y", forward="-y")
    with pytest.raises(ValueError, match="forward: expected one of"):
        detect_orientation(m, forward="ahead")
    with pytest.raises(TypeError, match="expected a quadrig Mesh"):
        detect_orientation(m.vertices)
