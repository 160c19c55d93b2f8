"""quadrig's build of viser's page: viser's own client with a small patch.

viser serves its page from one prebuilt file, ``viser/client/build/index.html``.
quadrig ships a build of the same client source with ``client/viser-1.1.1.patch``
applied (``tools/build_viewer_client.sh`` makes it; the result is committed as
``client/index.html``, so no Node is needed to run the viewer). The patch:

- reports when the pointer enters or leaves a scene node that has a click handler
  (stock viser sends clicks only), so the viewer can name joints on hover: as a new
  value of a hidden GUI text input labelled `HOVER_LABEL` (`HoverEvent`, read with
  viser's public ``on_update``);
- sends a slider change (mouse press or drag on the track, thumb keys) at once,
  and changes the slider's DOM only when the server's answer is queued, so the
  answer's bone transforms reach the page's main thread in one frame (a DOM
  change made Chromium draw a frame before delivering it); while the answer is
  awaited it also drops a pending idle "settle" frame — see docs/viewer.md;
- fixes the skinned-mesh cleanup that crashes the page when a skinned mesh is
  removed (it tested a React ref for ``undefined`` while React sets it to null).

The build speaks viser's protocol of one version only (`CLIENT_VISER_VERSION`);
with another viser installed, the stock page is served instead, with a warning,
and joint names show on click only.

viser has no option for the page it serves, so the patched page has its own small
HTTP server (`PageServer`) and connects to viser's websocket on viser's port, which
viser's client reads from the page's ``websocket`` URL parameter.
"""

from __future__ import annotations

import dataclasses
import http.server
import json
import threading
import warnings
from pathlib import Path

import viser

__all__ = ["CLIENT_DIR", "CLIENT_VISER_VERSION", "HOVER_LABEL", "HoverEvent", "PageServer", "ServerStart",
           "add_hover_input", "parse_hover", "patched_client_dir", "start_viser_server"]

#: The viser version whose client source the patch applies to and the build was made from.
CLIENT_VISER_VERSION = "1.1.1"
#: Directory served as the page's HTTP root: the patched ``index.html``.
CLIENT_DIR = Path(__file__).resolve().parent / "client"
#: Label of the hidden GUI text input the patched page reports hovers in.
HOVER_LABEL = "quadrig-hover"
#: Ports tried after a busy one, as viser does for its own.
_PORT_TRIES = 100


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


class PageServer:
    """Serves one page (``GET /``) on its own port, pointing it at a viser websocket.

    Parameters
    ----------
    page : Path of the page's single-file HTML.
    host, port : where to listen; a busy port moves on to the next (0: a free one).
    websocket_port : the viser server's port. A script put first in the page sets its
        ``websocket`` URL parameter to that port on the page's own host name, unless the
        address already names one.
    """

    def __init__(self, page: Path, host: str, port: int, websocket_port: int) -> None:
        script = ('<script>(() => {const u = new URL(location.href); if (!u.searchParams.has("websocket")) '
                  f'{{u.searchParams.set("websocket", `ws://${{location.hostname}}:{int(websocket_port)}`); '
                  'history.replaceState(null, "", u);}})();</script>')
        html = page.read_bytes()
        head = html.find(b"<head>")
        if head < 0:
            raise ValueError(f"page: no <head> in {str(page)!r}")
        body = html[:head + 6] + script.encode() + html[head + 6:]

        class Handler(http.server.BaseHTTPRequestHandler):
            def do_GET(self) -> None:  # noqa: N802 (http.server's name)
                if self.path.partition("?")[0] not in ("/", "/index.html"):
                    self.send_error(404)
                    return
                self.send_response(200)
                self.send_header("Content-Type", "text/html; charset=utf-8")
                self.send_header("Content-Length", str(len(body)))
                self.send_header("Cache-Control", "no-store")
                self.end_headers()
                self.wfile.write(body)

            def log_message(self, format, *args) -> None:  # quiet, as viser is without verbose
                pass

        for attempt in range(port, port + _PORT_TRIES) if port else (0,):
            try:
                self._httpd = http.server.ThreadingHTTPServer((host, attempt), Handler)
                break
            except OSError:  # in use
                continue
        else:
            raise OSError(f"port: {port}..{port + _PORT_TRIES - 1} are all in use")
        self._httpd.daemon_threads = True
        self.host = host
        self.port = int(self._httpd.server_address[1])
        self._thread = threading.Thread(target=self._httpd.serve_forever, name="quadrig-page", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._httpd.shutdown()
        self._httpd.server_close()


@dataclasses.dataclass(frozen=True)
class ServerStart:
    """What `start_viser_server` returns.

    Attributes
    ----------
    server : viser.ViserServer, started.
    patched : bool, whether the patched page is served (else viser's stock page).
    page : PageServer serving the patched page, or None (the stock page is viser's own).
    """

    server: object
    patched: bool
    page: PageServer | None = None

    @property
    def port(self) -> int:
        """The page's port: the one to open."""
        return self.page.port if self.page is not None else self.server.get_port()

    @property
    def url(self) -> str:
        """The page's address."""
        return f"http://{self.server.get_host()}:{self.port}/"

    def stop(self) -> None:
        if self.page is not None:
            self.page.stop()
        self.server.stop()


def start_viser_server(host: str, port: int, verbose: bool, patched: bool = True) -> ServerStart:
    """A started `viser.ViserServer`, and the patched page's server when the page can be served.

    Parameters
    ----------
    host, port, verbose : as for `viser.ViserServer`; ``port`` is the page's (with the
        patched page, viser's websocket takes a free port of its own).
    patched : bool, try the patched page (see `patched_client_dir`); False serves the stock one.

    Returns
    -------
    ServerStart.
    """
    root = patched_client_dir() if patched else None
    if root is None:
        return ServerStart(viser.ViserServer(host=host, port=port, verbose=verbose), False)
    server = viser.ViserServer(host=host, port=0, verbose=verbose)
    try:
        page = PageServer(root / "index.html", host, port, server.get_port())
    except BaseException:
        server.stop()
        raise
    return ServerStart(server, True, page)


@dataclasses.dataclass(frozen=True)
class HoverEvent:
    """The pointer entered or left a clickable scene node (patched page only).

    Attributes
    ----------
    name : scene node name, e.g. ``"/skeleton/joints"``.
    instance_index : the hovered instance of a batched node (its index in the batch);
        None when leaving, and for nodes that are not batched.
    hovered : True when the pointer entered the node (or moved to another instance).
    """

    name: str
    instance_index: int | None
    hovered: bool


def parse_hover(value: str) -> HoverEvent:
    """The `HoverEvent` in a value the page wrote to the hover input (JSON
    ``{"name": str, "instance_index": int or null, "hovered": bool}``)."""
    try:
        d = json.loads(value)
    except (TypeError, json.JSONDecodeError):
        raise ValueError(f"hover: expected a JSON object, got {value!r}") from None
    if not (isinstance(d, dict) and isinstance(d.get("name"), str) and isinstance(d.get("hovered"), bool)
            and (d.get("instance_index") is None or type(d.get("instance_index")) is int)):
        raise ValueError(f"hover: expected {{name: str, instance_index: int or null, hovered: bool}}, got {value!r}")
    return HoverEvent(d["name"], d.get("instance_index"), d["hovered"])


def add_hover_input(server, callback):
    """Add the hidden GUI text input the patched page reports hovers in, and call
    ``callback(HoverEvent)`` for each report (viser's public ``on_update``).

    ``callback`` runs on viser's event loop, so it must be quick. Returns the input's handle.
    """
    gui = getattr(server, "gui", None)
    if not isinstance(server, viser.ViserServer) or gui is None:
        raise TypeError(f"server: expected a viser.ViserServer, got {type(server).__name__}")
    handle = gui.add_text(HOVER_LABEL, initial_value="", visible=False)

    async def on_update(event) -> None:
        if event.client is not None:  # the page's report, not our own assignment
            callback(parse_hover(handle.value))

    handle.on_update(on_update)
    return handle
