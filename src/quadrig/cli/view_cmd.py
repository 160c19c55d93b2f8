"""``quadrig view``: open the real-time browser viewer on a mesh."""

from __future__ import annotations


_LOCAL_HOSTS = ("127.0.0.1", "localhost", "::1")


def add_parser(sub) -> None:
    p = sub.add_parser("view", help="real-time browser viewer: fit, skin, animate, export")
    p.add_argument("mesh", nargs="?", metavar="MESH", help="mesh file (default: the bundled husky example)")
    p.add_argument("--host", default="127.0.0.1", help="interface to listen on (default: 127.0.0.1, this machine only)")
    p.add_argument("--port", type=int, default=8080, help="port (default: 8080; 0 picks a free one)")
    p.set_defaults(run=run)


def run(args) -> int:
    from ..viewer._deps import require_viser

    try:
        require_viser()
    except ImportError as e:
        raise ValueError(str(e)) from None
    import sys
    import time

    from ..viewer.app import ViewerApp

    if not 0 <= args.port <= 65535:
        raise ValueError(f"--port: expected 0..65535, got {args.port}")
    app = ViewerApp(args.mesh, host=args.host, port=args.port, verbose=False)
    try:
        if args.port and app.port != args.port:
            print(f"quadrig view: port {args.port} is busy; using port {app.port} instead", file=sys.stderr)
        if args.host not in _LOCAL_HOSTS:
            print(f"quadrig view: listening on {args.host}: the viewer is reachable from the network, "
                  "by anyone who can reach this machine", file=sys.stderr)
        print(f"quadrig viewer: open {app.url}  (Ctrl-C to stop)", flush=True)
        while True:
            time.sleep(3600)
    finally:
        app.stop()
