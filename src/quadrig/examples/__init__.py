"""Bundled example models (see README.md in this folder for credits and licences)."""

from importlib import resources
from pathlib import Path

__all__ = ["example_path"]


def example_path(name: str = "Husky.glb") -> Path:
    """Path of a bundled example file."""
    p = Path(str(resources.files("quadrig.examples").joinpath(name)))
    if not p.is_file():
        raise FileNotFoundError(f"no bundled example named {name!r}")
    return p
