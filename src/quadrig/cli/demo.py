"""``quadrig demo``: run every pipeline stage on the bundled husky example.

It is `quadrig.pipeline.process_mesh` on ``quadrig/examples/Husky.glb`` (by
Quaternius, CC0): automatic fit, skin weights, walk / trot / gallop clips, then
``husky.params.json``, ``husky.skeleton.glb``, ``husky.rigged.glb``,
``husky.animated.glb``, ``husky.walk.bvh`` and the fit report in ``--out``.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from ..examples import example_path


def add_parser(sub) -> None:
    p = sub.add_parser("demo", help="run the whole pipeline on the bundled husky example")
    p.add_argument("--out", metavar="DIR", default="quadrig-demo", help="output folder (default: ./quadrig-demo)")
    p.set_defaults(run=run)


def run(args) -> int:
    from ..pipeline import process_mesh  # the whole pipeline: imported when the demo runs, not for the parser

    out = Path(args.out)
    t0 = time.perf_counter()
    # The husky's hip is about 0.5 m high: that sets g in mesh units for the gait speeds.
    result = process_mesh(example_path("Husky.glb"), out, name="husky", fps=60.0, duration=3.0, hip_height_m=0.5)
    summary = {
        "mesh": result["input"],
        "credit": "Husky.glb by Quaternius (CC0 1.0)",
        "outputs": sorted(str(p) for p in out.iterdir() if p.is_file()),
        "scale": result["params"]["scale"],
        "clips": {c["name"]: {"gait": c["gait"], "foot_skating_per_hip_height": round(c["foot_skating_per_hip_height"], 7),
                              "duty_factor": None if c["duty_factor"] is None else round(c["duty_factor"], 3)}
                  for c in result["clips"]},
        "seconds": {**result["seconds"], "total": round(time.perf_counter() - t0, 3)},
    }
    print(json.dumps(summary, indent=1))
    return 0
