"""Reading a JSON document from a file with errors a person can act on."""

from __future__ import annotations

import json
import math
from pathlib import Path

__all__ = ["read_json"]


def read_json(path, what: str):
    """Parse the JSON file ``path``; ``what`` names it in errors ("keys file", ...).

    Raises ``ValueError`` saying which file could not be read or where its JSON breaks.
    Numbers must fit a float64: NaN, Infinity, ``1e400`` and integers of more than
    308 digits are refused, as is nesting too deep for the parser.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as e:
        raise ValueError(f"{what} {str(path)!r}: cannot read ({e.strerror})") from None
    except UnicodeDecodeError as e:
        raise ValueError(f"{what} {str(path)!r}: not UTF-8 text (byte {e.object[e.start]:#04x} at {e.start})") from None
    try:
        return json.loads(text, parse_int=_int, parse_float=_float, parse_constant=_constant)
    except json.JSONDecodeError as e:
        raise ValueError(f"{what} {str(path)!r}: not valid JSON ({e.msg} at line {e.lineno})") from None
    except _NumberError as e:
        raise ValueError(f"{what} {str(path)!r}: {e}") from None
    except RecursionError:
        raise ValueError(f"{what} {str(path)!r}: nested too deeply to read") from None


class _NumberError(Exception):
    """A JSON number no float64 holds (or a NaN/Infinity, which JSON does not have)."""


def _int(text: str) -> int:
    if len(text.lstrip("-")) > 308:  # past float64's range: every reader here wants a float
        raise _NumberError(f"the integer {text[:12]}... ({len(text)} digits) is too large")
    return int(text)


def _float(text: str) -> float:
    v = float(text)
    if not math.isfinite(v):
        raise _NumberError(f"the number {text} is too large for a float")
    return v


def _constant(name: str):
    raise _NumberError(f"{name} is not a JSON number (JSON has no NaN or Infinity)")
