"""``quadrig view``: open the real-time browser viewer on a mesh."""

from __future__ import annotations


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
    from ..viewer.app import serve

    serve(args.mesh, host=args.host, port=args.port)
    return 0
