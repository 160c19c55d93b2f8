"""The ``quadrig`` command line: one subcommand per pipeline stage.

Each subcommand lives in its own module with ``add_parser(subparsers)`` and
``run(args) -> int``. Errors a user can act on (bad files, bad values, missing
joints) print one line on stderr and exit with status 2, with no traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys

__all__ = ["main", "COMMANDS"]

#: Subcommand modules, in pipeline order (``quadrig.cli.<module>``).
COMMANDS: tuple[str, ...] = ("demo", "skeleton_cmd", "fit_cmd", "rig_cmd", "animate_cmd", "view_cmd", "batch_cmd")


class UserError(Exception):
    """An error to report in one line, without a traceback."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="quadrig", description="Rig and animate four-legged animals.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for mod in COMMANDS:
        importlib.import_module(f"quadrig.cli.{mod}").add_parser(sub)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.run(args) or 0)
    except (UserError, ValueError, TypeError, KeyError, FileNotFoundError, IsADirectoryError, PermissionError) as e:
        msg = e.args[0] if isinstance(e, KeyError) and e.args else str(e)
        print(f"quadrig {args.command}: error: {msg}".replace("\n", " "), file=sys.stderr)
        return 2
    except BrokenPipeError:  # output piped into e.g. `head`
        return 0
    except KeyboardInterrupt:
        print(f"quadrig {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
