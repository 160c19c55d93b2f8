"""Write src/quadrig/fit/data/rig_measures.json: what each artist rig of ../shared/models
implies for `AutoConstants` (`measure_constants`), for `conditioned_constants`.

Run: ``.venv/bin/python scripts/measure_rigs.py [MODELS_DIR]``

Rigs: Quaternius (CC0), Fox (rig CC BY 4.0 PixelMannen/tomkranis/Khronos); the file
holds numbers measured on them (joint positions relative to the mesh), not the models.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from quadrig.files.atomic import atomic_write_text
from quadrig.fit.auto import estimate_targets, measure_constants
from quadrig.fit.landmarks import load_landmarks
from quadrig.fit.orient import detect_orientation
from quadrig.io.mesh import load_mesh

ROOT = Path(__file__).resolve().parents[1]


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    models = Path(argv[0]) if argv else ROOT.parent / "shared" / "models"
    rigs = {}
    for lm in sorted(models.glob("*/*.landmarks.json")):
        mesh = load_mesh(lm.with_name(lm.name.replace(".landmarks.json", ".glb")))
        orient = detect_orientation(mesh)
        truth = {n: orient.to_canonical(p) for n, p in load_landmarks(lm).items()}
        rigs[lm.parent.name] = {k: round(float(v), 6) for k, v in
                                sorted(measure_constants(estimate_targets(mesh, orient), truth).items())}
    out = {"source": "scripts/measure_rigs.py on ../shared/models (Quaternius CC0; Fox rig CC BY 4.0 "
                     "PixelMannen/tomkranis/Khronos)", "rigs": rigs}
    atomic_write_text(ROOT / "src" / "quadrig" / "fit" / "data" / "rig_measures.json", json.dumps(out, indent=1) + "\n")
    print(f"{len(rigs)} rigs measured")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
