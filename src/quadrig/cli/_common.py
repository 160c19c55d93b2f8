"""Options shared by several subcommands."""

from __future__ import annotations

from .. import limits

__all__ = ["add_limit_options", "limits_from"]


def add_limit_options(p) -> None:
    """``--max-frames`` and ``--max-samples``: raise the size limits of `quadrig.limits`."""
    d = limits.Limits()
    p.add_argument("--max-frames", metavar="N", type=int, default=None,
                   help=f"largest clip to bake, in frames (default {d.frames:,})")
    p.add_argument("--max-samples", metavar="N", type=int, default=None,
                   help=f"largest internal time grid or footfall schedule (default {d.samples:,})")


def limits_from(args):
    """A context in which the limits given by ``args``' options hold."""
    given = {k: getattr(args, f"max_{k}", None) for k in limits.OPTIONS}
    return limits.raised(**{k: v for k, v in given.items() if v is not None})
