"""Shared test fixtures: real models, the Khronos validator, Blender's venv.

Real-model tests skip with a reason when ``../shared/models`` is absent (a user's
fresh clone). CI sets QUADRIG_REQUIRE_MODELS=1, and there a missing folder or tool
is a failure, not a skip.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import pytest
from hypothesis import settings

ROOT = Path(__file__).resolve().parents[1]
MODELS = ROOT.parent / "shared" / "models"
REQUIRE = os.environ.get("QUADRIG_REQUIRE_MODELS") == "1"
BLENDER_PY = ROOT / ".venv-blender" / "bin" / "python"
VALIDATOR = ROOT / "tools" / "validate_gltf.mjs"


# CI runs property tests on a fixed sequence of examples (the same inputs every run, so a
# red CI points at a change, not at the draw); local runs keep drawing new examples.
settings.register_profile("ci", derandomize=True, print_blob=True)
if REQUIRE:
    settings.load_profile("ci")


def _missing(what: str):
    if REQUIRE:
        pytest.fail(f"{what} is required in CI (QUADRIG_REQUIRE_MODELS=1) but missing")
    pytest.skip(f"{what} not available")


@pytest.fixture(scope="session")
def models_dir() -> Path:
    """``../shared/models``: real quadruped models with licences and landmarks."""
    if not MODELS.is_dir():
        _missing(f"real models folder {MODELS}")
    return MODELS


def rigged_models() -> list[Path]:
    """GLB files in ../shared/models that carry an artist rig and landmarks."""
    if not MODELS.is_dir():
        return []
    return sorted(p.with_name(p.name.replace(".landmarks.json", ".glb")) for p in MODELS.glob("*/*.landmarks.json"))


@pytest.fixture(scope="session")
def gltf_validator():
    """Function path → Khronos glTF-Validator report (dict)."""
    node = shutil.which("node")
    if node is None or not (ROOT / "node_modules" / "gltf-validator").is_dir():
        _missing("node with the gltf-validator package (run `npm ci`)")

    def run(path) -> dict:
        out = subprocess.run([node, str(VALIDATOR), str(path)], capture_output=True, text=True, timeout=300)
        if out.returncode != 0:
            raise RuntimeError(f"validator failed on {path}: {out.stderr.strip()}")
        return json.loads(out.stdout)

    return run


@pytest.fixture(scope="session")
def blender_python() -> Path:
    """The Python of the separate bpy venv (.venv-blender)."""
    if not BLENDER_PY.exists():
        _missing("Blender venv .venv-blender (make test-deps)")
    return BLENDER_PY


@pytest.fixture(scope="session")
def husky_rig(tmp_path_factory) -> Path:
    """The bundled husky (Quaternius, CC0), rigged by ``quadrig rig`` (tests must not modify it)."""
    from quadrig.cli import main
    from quadrig.examples import example_path

    out = tmp_path_factory.mktemp("rig") / "husky.rig.glb"
    assert main(["rig", str(example_path("Husky.glb")), "-o", str(out)]) == 0
    return out
