"""Command line: argument parsing only. Each command calls one API function and prints its result.

Commands are registered by the packages that own them: each ``serow_lcd/<pkg>/cli.py`` has a
``register(subparsers)`` that adds its sub-commands with ``set_defaults(func=handler)``; a handler
returns an exit code.

One guard around every command (:func:`main`): a :class:`serow_lcd.errors.SerowError` or a bad option
becomes a one-line ``error: ...`` and exit 2; a :class:`serow_lcd.errors.SerowWarning` a one-line
``warning: ...``; any other exception a one-line ``error: internal error in 'serow-lcd CMD': ...`` and exit 1
(``--debug`` shows the traceback instead); a closed stdout (``serow-lcd info LOG | head -1``) ends quietly;
Ctrl-C exits 130 and SIGTERM 143, both through the commands' clean-up (no partial outputs).
"""
from __future__ import annotations

import argparse
import importlib
import os
import signal
import sys
import traceback
import warnings

from ..errors import SerowError, SerowWarning

# packages that register commands, in help order; a package whose cli module is missing is skipped
_COMMAND_MODULES = ["serow_lcd.cli.info", "serow_lcd.cli.check", "serow_lcd.cli.sim", "serow_lcd.cli.contact",
                    "serow_lcd.cli.run", "serow_lcd.cli.evaluation", "serow_lcd.cli.sweep",
                    "serow_lcd.cli.view"]


def _one_line(text: str) -> str:
    lines = [s.strip() for s in str(text).splitlines() if s.strip()]
    return "; ".join(lines) if len(lines) <= 3 else "; ".join(lines[:3]) + " ..."


class _Parser(argparse.ArgumentParser):
    """argparse with a one-line ``error: serow-lcd CMD: ...`` (exit 2) instead of usage + message."""

    def error(self, message):
        raise _UsageError(f"{self.prog}: {_one_line(message)} (see {self.prog} --help)")


class _UsageError(Exception):
    pass


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="serow-lcd", description="Contact-aware base state estimation for humanoids.")
    parser.add_argument("--debug", action="store_true", help="show the traceback of an internal error")
    sub = parser.add_subparsers(dest="command", required=True)
    for name in _COMMAND_MODULES:
        try:
            mod = importlib.import_module(name)
        except ModuleNotFoundError as e:
            if e.name == name:
                continue
            raise
        mod.register(sub)
    for p in sub.choices.values():  # --debug also after the command
        p.add_argument("--debug", action="store_true", default=argparse.SUPPRESS, help=argparse.SUPPRESS)
    return parser


def _stdout_gone() -> None:
    """stdout's reader has gone: point stdout at /dev/null so that the interpreter's final flush is silent."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError, AttributeError):  # stdout is not a real file (capture in tests)
        pass


def _show_warning(message, category, filename, lineno, file=None, line=None):
    if issubclass(category, SerowWarning):
        print(f"warning: {_one_line(message)}", file=sys.stderr)
    else:
        _default_showwarning(message, category, filename, lineno, file, line)


_default_showwarning = warnings.showwarning


def _sigterm(signum, frame):
    raise SystemExit(128 + signum)


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    command = next((a for a in argv if not a.startswith("-")), "")
    debug = "--debug" in argv
    old_term = None
    try:
        old_term = signal.signal(signal.SIGTERM, _sigterm)
    except ValueError:  # not the main thread
        pass
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("always", SerowWarning)
            warnings.showwarning = _show_warning
            args = build_parser().parse_args(argv)
            command = args.command
            rc = int(args.func(args) or 0)
        sys.stdout.flush()
        return rc
    except _UsageError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except (SerowError, SerowWarning) as e:  # a warning the caller's filter turned into an error
        print(f"error: {_one_line(e)}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        _stdout_gone()
        return 141  # as a command killed by SIGPIPE
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return 130
    except SystemExit as e:
        if isinstance(e.code, int) and e.code == 0 or e.code is None:
            return 0  # --help
        return e.code if isinstance(e.code, int) else 1
    except Exception as e:  # noqa: BLE001 - the last line of defence: one line, never a traceback
        if debug:
            traceback.print_exc()
        where = f"'serow-lcd {command}'" if command else "serow-lcd"
        print(f"error: internal error in {where}: {type(e).__name__}: {_one_line(e) or '(no message)'}; "
              "rerun with --debug for the traceback and report it", file=sys.stderr)
        return 1
    finally:
        if old_term is not None:
            signal.signal(signal.SIGTERM, old_term)


if __name__ == "__main__":
    sys.exit(main())
