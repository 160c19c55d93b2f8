"""Reading a JSON document from a file with errors a person can act on."""

from __future__ import annotations

import json
from pathlib import Path

__all__ = ["read_json"]


def read_json(path, what: str):
    """Parse the JSON file ``path``; ``what`` names it in errors ("keys file", ...).

    Raises ``ValueError`` saying which file could not be read or where its JSON breaks.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as e:
        raise ValueError(f"{what} {str(path)!r}: cannot read ({e.strerror})") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as e:
        raise ValueError(f"{what} {str(path)!r}: not valid JSON ({e.msg} at line {e.lineno})") from None
