"""Params files: JSON ``{"format_version": 1, "params": {name: value}}``, validated on load."""

from __future__ import annotations

import json

from ..files.atomic import atomic_write_text
from ..files.json_file import read_json
from .apply import param_model
from .params import PARAM_NAMES, ControlParams

__all__ = ["FORMAT_VERSION", "load_params", "save_params", "params_from_json"]

FORMAT_VERSION = 1
_TOP_KEYS = {"format_version", "params", "units", "skeleton"}


def params_from_json(doc, skeleton=None) -> ControlParams:
    """Parse a params document. Missing parameters take the rest value of ``skeleton``
    (at the document's scale); unknown keys are errors. Values are range-checked
    when ``skeleton`` is given.
    """
    if not isinstance(doc, dict):
        raise ValueError(f"params file: expected a JSON object, got {type(doc).__name__}")
    unknown = set(doc) - _TOP_KEYS
    if unknown:
        raise ValueError(f"params file: unknown key(s) {sorted(unknown)}; expected {sorted(_TOP_KEYS)}")
    if doc.get("format_version") != FORMAT_VERSION:
        raise ValueError(f"params file: format_version must be {FORMAT_VERSION}, got {doc.get('format_version')!r}")
    values = doc.get("params")
    if not isinstance(values, dict):
        raise ValueError("params file: 'params' must be an object of name → number")
    bad = set(values) - set(PARAM_NAMES)
    if bad:
        raise ValueError(f"params file: unknown parameter(s) {sorted(bad)}; known: {list(PARAM_NAMES)}")
    for k, v in values.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ValueError(f"params file: {k} must be a number, got {v!r}")
    if skeleton is None:
        return ControlParams.from_dict(values)
    model = param_model(skeleton)
    scale = values.get("scale", 1.0)
    params = ControlParams.from_dict(values, base=model.rest_params(float(scale)))
    model.validate(params)
    return params


def load_params(path, skeleton=None) -> ControlParams:
    """Read and validate a params file."""
    doc = read_json(path, "params file")
    try:
        return params_from_json(doc, skeleton)
    except ValueError as e:
        raise ValueError(f"{path}: {e}") from None


def params_document(params: ControlParams) -> dict:
    return {"format_version": FORMAT_VERSION, "params": params.to_dict()}


def save_params(path, params: ControlParams) -> None:
    """Write a params file atomically."""
    atomic_write_text(path, json.dumps(params_document(params), indent=2) + "\n")
