"""Command line: argument parsing only. Each command calls one API function and prints its result.

Commands are registered by the packages that own them: each ``serow_lcd/<pkg>/cli.py`` has a
``register(subparsers)`` that adds its sub-commands with ``set_defaults(func=handler)``; a handler
returns an exit code. A :class:`serow_lcd.errors.SerowError` becomes a one-line ``error: ...`` and exit 2.
"""
from __future__ import annotations

import argparse
import importlib
import sys

from ..errors import SerowError

# packages that register commands, in help order; a package whose cli module is missing is skipped
_COMMAND_MODULES = ["serow_lcd.cli.info", "serow_lcd.cli.sim", "serow_lcd.cli.contact",
                    "serow_lcd.cli.run", "serow_lcd.cli.evaluation", "serow_lcd.cli.sweep"]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="serow-lcd", description="Contact-aware base state estimation for humanoids.")
    sub = parser.add_subparsers(dest="command", required=True)
    for name in _COMMAND_MODULES:
        try:
            mod = importlib.import_module(name)
        except ModuleNotFoundError as e:
            if e.name == name:
                continue
            raise
        mod.register(sub)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except SerowError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
