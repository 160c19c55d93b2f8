"""File helpers, the bottom layer: atomic writes and JSON reading with errors a person can act on."""

from .atomic import atomic_path, atomic_write_bytes, atomic_write_text
from .json_file import read_json

__all__ = ["atomic_path", "atomic_write_bytes", "atomic_write_text", "read_json"]
