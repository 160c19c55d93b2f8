"""Geometry on triangle meshes: one public function per module, shapes in the docstrings."""

from .mesh import Mesh, MeshPart, mesh_from_arrays
from .parse_axis import parse_axis
from .weld import WeldedMesh, weld
from .winding_number import WindingNumberTree, winding_number

__all__ = ["Mesh", "MeshPart", "WeldedMesh", "mesh_from_arrays", "parse_axis", "weld", "winding_number",
           "WindingNumberTree"]
