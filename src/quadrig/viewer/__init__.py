"""The real-time browser viewer (``quadrig view``), built on viser.

viser is an optional dependency (``pip install "quadrig[viewer]"``): it is imported
only when a viewer is started, so ``import quadrig.viewer`` works without it.
`ViewerSession` holds the viewer's state and needs no browser.
"""

from .session import ErrorTable, Placement, SliderSpec, ViewerSession, initial_placement, read_landmarks

__all__ = [
    "ErrorTable", "Placement", "SliderSpec", "ViewerApp", "ViewerSession", "initial_placement", "read_landmarks",
    "serve",
]


def __getattr__(name: str):
    # `ViewerApp` and `serve` live in app.py, which needs viser only when an app is built.
    if name in ("ViewerApp", "serve"):
        from . import app

        return getattr(app, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
