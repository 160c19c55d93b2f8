"""The ``quadrig`` command line: one subcommand per pipeline stage.

Each subcommand lives in its own module with ``add_parser(subparsers)`` and
``run(args) -> int``. `main` is the one error handler: whatever a subcommand raises
becomes one line on stderr and an exit status (docs/errors.md), never a traceback:

- 0: done; 1: a batch finished with failed items;
- 2: bad input or option (the line names the file or the option);
- 3: an internal error (a bug): the traceback goes to a log file the line names;
- 4: out of memory;
- 130 / 143: interrupted by SIGINT / SIGTERM (temporary files removed).
"""

from __future__ import annotations

import argparse
import contextlib
import datetime
import importlib
import os
import signal
import sys
import tempfile
import traceback
import warnings
import zipfile
from pathlib import Path

from ..files.atomic import input_label

__all__ = ["main", "COMMANDS", "EXIT_OK", "EXIT_PARTIAL", "EXIT_INPUT", "EXIT_BUG", "EXIT_MEMORY"]

#: Subcommand modules, in pipeline order (``quadrig.cli.<module>``).
COMMANDS: tuple[str, ...] = ("demo", "skeleton_cmd", "fit_cmd", "rig_cmd", "animate_cmd", "view_cmd", "batch_cmd")

EXIT_OK, EXIT_PARTIAL, EXIT_INPUT, EXIT_BUG, EXIT_MEMORY = 0, 1, 2, 3, 4
EXIT_SIGINT, EXIT_SIGTERM = 130, 143

#: Errors that describe the input or the options, not a bug: exit 2.
_INPUT_ERRORS = (ValueError, TypeError, KeyError, OSError, OverflowError, RecursionError, zipfile.BadZipFile,
                 EOFError)


class UserError(Exception):
    """An error to report in one line, without a traceback."""


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised like Ctrl-C so every ``finally`` and temp-file cleanup runs."""


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (``quadrig fit: error: ...``) instead of a usage block."""

    def error(self, message):
        self.exit(EXIT_INPUT, f"{self.prog}: error: {message} (see {self.prog} -h)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="quadrig", description="Rig and animate four-legged animals.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for mod in COMMANDS:
        importlib.import_module(f"quadrig.cli.{mod}").add_parser(sub)
    return parser


def _message(e: BaseException) -> str:
    if isinstance(e, KeyError) and e.args:
        msg = str(e.args[0])
    elif isinstance(e, OSError) and e.strerror:
        msg = f"{e.strerror}: {e.filename!r}" if e.filename else e.strerror
    elif isinstance(e, RecursionError):
        msg = "nested too deeply to read"
    elif isinstance(e, OverflowError):
        msg = f"a number is too large ({e})"
    else:
        msg = str(e) or type(e).__name__
    if not isinstance(e, (ValueError, TypeError, KeyError, OSError)):
        msg = f"{type(e).__name__}: {msg}"
    where = input_label(e)
    if where and where.split(" ", 1)[-1].strip("'") not in msg:
        msg = f"{where}: {msg}"
    return " ".join(msg.split())


def _log_traceback(command: str, e: BaseException) -> Path | None:
    """Write the traceback to a log file; its path, or None if no folder is writable."""
    stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
    for folder in (os.environ.get("QUADRIG_LOG_DIR"), Path.home() / ".cache" / "quadrig", tempfile.gettempdir()):
        if not folder:
            continue
        try:
            Path(folder).mkdir(parents=True, exist_ok=True)
            path = Path(folder) / f"quadrig-{command}-{stamp}-{os.getpid()}.log"
            path.write_text("".join(traceback.format_exception(e)), encoding="utf-8")
            return path
        except OSError:
            continue
    return None


@contextlib.contextmanager
def _warnings_after(prefix: str, stream: bool):
    """Hold the libraries' warnings and print each, once, as one line when the command succeeds.

    When it fails, only the error line is printed: warnings about bad data are its
    consequences. ``stream`` (a long-running command) prints them as they come.
    The block calls the yielded ``done()`` when it succeeded.
    """
    def line(w) -> str:
        return f"{prefix}: warning: {' '.join(str(w.message).split())} ({w.category.__name__})"

    if stream:
        old = warnings.showwarning
        warnings.showwarning = lambda m, c, *a, **k: print(line(warnings.WarningMessage(m, c, "", 0)),
                                                            file=sys.stderr)
        try:
            yield lambda: None
        finally:
            warnings.showwarning = old
        return
    with warnings.catch_warnings(record=True) as caught:  # the interpreter's filters still apply
        ok = []
        yield lambda: ok.append(True)
    if ok:
        for text in dict.fromkeys(line(w) for w in caught):
            print(text, file=sys.stderr)


def _on_sigterm(signum, frame):
    raise Terminated()


def main(argv=None) -> int:
    """Run ``quadrig`` with ``argv`` (default: ``sys.argv[1:]``); return the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    prefix = f"quadrig {args.command}"
    old = None
    try:
        old = signal.signal(signal.SIGTERM, _on_sigterm)
    except ValueError:  # not the main thread: leave signals alone
        pass
    try:
        with _warnings_after(prefix, stream=args.command == "view") as done:
            code = int(args.run(args) or 0)
            done()
        return code
    except BrokenPipeError:  # output piped into e.g. `head`
        return EXIT_OK
    except Terminated:
        print(f"{prefix}: terminated", file=sys.stderr)
        return EXIT_SIGTERM
    except KeyboardInterrupt:
        print(f"{prefix}: interrupted", file=sys.stderr)
        return EXIT_SIGINT
    except MemoryError:
        print(f"{prefix}: error: out of memory (see docs/errors.md for the size limits)", file=sys.stderr)
        return EXIT_MEMORY
    except (UserError, *_INPUT_ERRORS) as e:
        print(f"{prefix}: error: {_message(e)}", file=sys.stderr)
        if not isinstance(e, (UserError, ValueError, TypeError, KeyError, OSError)):
            _log_traceback(args.command, e)
        return EXIT_INPUT
    except Exception as e:  # a bug: one line here, the traceback in a log file
        log = _log_traceback(args.command, e)
        where = f"; traceback in {log}" if log else ""
        if input_label(e):  # a reader failed on a file in a way it does not check for
            print(f"{prefix}: error: cannot read {_message(e)}{where}", file=sys.stderr)
            return EXIT_INPUT
        print(f"{prefix}: internal error: {_message(e)}{where}", file=sys.stderr)
        return EXIT_BUG
    finally:
        if old is not None:
            signal.signal(signal.SIGTERM, old)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
