"""Lazy import of viser, the viewer's optional dependency."""

from __future__ import annotations

import importlib

__all__ = ["require_viser"]


def require_viser():
    """The ``viser`` module, or an ``ImportError`` that names the extra to install."""
    try:
        return importlib.import_module("viser")
    except ImportError as e:
        raise ImportError(
            f"the quadrig viewer needs viser, which is not installed ({e}); "
            'install the viewer extra: pip install "quadrig[viewer]"'
        ) from None
