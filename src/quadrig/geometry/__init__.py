"""Geometry on triangle meshes: one public function per module, shapes in the docstrings."""

from .cotangent_laplacian import CotangentLaplacian, cotangent_laplacian
from .face_normals import face_normals
from .merge_on_grid import merge_on_grid
from .mesh import Mesh, MeshPart, mesh_from_arrays
from .parse_axis import parse_axis
from .point_segment_distance import PointSegmentDistance, point_segment_distance
from .subdivide_to_size import subdivide_to_size
from .unique_rows import unique_rows
from .vertex_normals import vertex_normals
from .weld import WeldedMesh, weld
from .winding_number import WindingNumberTree, winding_number

__all__ = [
    "CotangentLaplacian", "Mesh", "MeshPart", "PointSegmentDistance", "WeldedMesh", "WindingNumberTree",
    "cotangent_laplacian", "face_normals", "merge_on_grid", "mesh_from_arrays", "parse_axis", "point_segment_distance",
    "subdivide_to_size", "unique_rows", "vertex_normals", "weld", "winding_number",
]
