"""quadrig's build of viser's page: viser's own client with a small patch.

viser serves its page from one prebuilt file, ``viser/client/build/index.html``.
quadrig ships a build of the same client source with ``client/viser-1.1.1.patch``
applied (``tools/build_viewer_client.sh`` makes it; the result is committed as
``client/index.html``, so no Node is needed to run the viewer). The patch:

- sends a `SceneNodeHoverMessage` when the pointer enters or leaves a scene node
  that has a click handler (stock viser sends clicks only), so the viewer can
  name joints on hover;
- sends a slider change (mouse press or drag on the track, thumb keys) at once,
  and changes the slider's DOM only when the server's answer is queued, so the
  answer's bone transforms reach the page's main thread in one frame (a DOM
  change made Chromium draw a frame before delivering it); while the answer is
  awaited it also drops a pending idle "settle" frame (software WebGL frames
  block the main thread for 50-100 ms) — see docs/viewer.md;
- fixes the skinned-mesh cleanup that crashes the page when a skinned mesh is
  removed (it tested a React ref for ``undefined`` while React sets it to null).

The build speaks viser's protocol of one version only (`CLIENT_VISER_VERSION`);
with another viser installed, the stock page is served instead, with a warning,
and joint names show on click only.
"""

from __future__ import annotations

import dataclasses
import threading
import warnings
from pathlib import Path
from typing import Optional

import viser
from viser import _messages, infra

__all__ = ["CLIENT_DIR", "CLIENT_VISER_VERSION", "SceneNodeHoverMessage", "ServerStart", "on_scene_node_hover",
           "patched_client_dir", "start_viser_server"]

#: The viser version whose client source the patch applies to and the build was made from.
CLIENT_VISER_VERSION = "1.1.1"
#: Directory served as the page's HTTP root: the patched ``index.html``.
CLIENT_DIR = Path(__file__).resolve().parent / "client"

# ViserServer builds its WebsockServer (HTTP root included) and starts it inside its
# constructor; this lock keeps two of our constructions from swapping the class at once.
_SWAP_LOCK = threading.Lock()


@dataclasses.dataclass
class SceneNodeHoverMessage(_messages.Message, include_in_scene_serialization=False):
    """Client → server: the pointer entered or left a clickable scene node (patched page only).

    Attributes
    ----------
    name : scene node name, e.g. ``"/skeleton/joints"``.
    instance_index : the hovered instance of a batched node (its index in the batch);
        None when leaving, and for nodes that are not batched.
    hovered : True when the pointer entered the node (or moved to another instance).
    """

    name: str
    instance_index: Optional[int]  # typing.Optional, as viser's messages spell it
    hovered: bool


# viser maps a message's wire name to its class through a cached list of Message
# subclasses; drop a list made before this class existed.
_messages.Message._subclass_from_type_string.__func__.cache_clear()


def patched_client_dir() -> Path | None:
    """`CLIENT_DIR` when the installed viser is the one the build is for, else None (with a warning)."""
    if viser.__version__ != CLIENT_VISER_VERSION:
        warnings.warn(f"quadrig viewer: viser {viser.__version__} is installed but the patched page is built for "
                      f"{CLIENT_VISER_VERSION}; serving viser's stock page (joint names on click only, no hover)",
                      RuntimeWarning, stacklevel=2)
        return None
    if not (CLIENT_DIR / "index.html").is_file():
        warnings.warn(f"quadrig viewer: {CLIENT_DIR / 'index.html'} is missing; serving viser's stock page",
                      RuntimeWarning, stacklevel=2)
        return None
    return CLIENT_DIR


@dataclasses.dataclass(frozen=True)
class ServerStart:
    """What `start_viser_server` returns.

    Attributes
    ----------
    server : viser.ViserServer, started.
    patched : bool, whether it serves the patched page (else viser's stock page).
    """

    server: object
    patched: bool


def start_viser_server(host: str, port: int, verbose: bool, patched: bool = True) -> ServerStart:
    """A started `viser.ViserServer`, serving the patched page when possible.

    Parameters
    ----------
    host, port, verbose : as for `viser.ViserServer`.
    patched : bool, try the patched page (see `patched_client_dir`); False serves the stock one.

    Returns
    -------
    ServerStart with ``server`` (the ViserServer) and ``patched`` (bool, whether the
    patched page is served).

    Notes
    -----
    viser has no option for the page's directory: ``ViserServer.__init__`` creates
    ``viser.infra.WebsockServer(http_server_root=<viser>/client/build, ...)`` and
    starts it. While our server is constructed, ``viser.infra.WebsockServer`` is a
    subclass that only replaces that argument; it is restored right after.
    """
    root = patched_client_dir() if patched else None
    if root is None:
        return ServerStart(viser.ViserServer(host=host, port=port, verbose=verbose), False)

    stock = infra.WebsockServer

    class _PatchedPageServer(stock):
        def __init__(self, *args, **kwargs) -> None:
            kwargs["http_server_root"] = root
            super().__init__(*args, **kwargs)

    with _SWAP_LOCK:
        infra.WebsockServer = _PatchedPageServer
        try:
            server = viser.ViserServer(host=host, port=port, verbose=verbose)
        finally:
            infra.WebsockServer = stock
    return ServerStart(server, True)


def on_scene_node_hover(server, callback) -> None:
    """Call ``callback(client_id, message)`` for every `SceneNodeHoverMessage` ``server`` receives.

    ``callback`` may be a coroutine function; it runs on viser's event loop, so it
    must be quick. viser's websocket server keeps per-message-type handler lists;
    this adds one to them (``WebsockServer.register_handler``).
    """
    ws = getattr(server, "_websock_server", None)
    if ws is None:
        raise TypeError(f"server: expected a viser.ViserServer, got {type(server).__name__}")
    ws.register_handler(SceneNodeHoverMessage, callback)
