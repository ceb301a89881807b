"""The `gidrmbo` command line: a thin layer over the library.

Every module in :mod:`tools.commands` defines ``register(subparsers)`` which adds one (or a group
of) sub-command(s) and sets ``func`` on its parser; ``func(args) -> int`` does the work.
"""
from __future__ import annotations

import argparse
import importlib
import os
import pkgutil
import sys

import tools.commands


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="gidrmbo",
        description="Render synthetic multi-camera silhouettes and estimate 40-dim poses from them.",
    )
    from tools import __version__

    parser.add_argument("--version", action="version", version=f"gidrmbo {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for info in sorted(pkgutil.iter_modules(tools.commands.__path__), key=lambda m: m.name):
        module = importlib.import_module(f"tools.commands.{info.name}")
        module.register(sub)
    return parser


class UserError(Exception):
    """An error caused by the user's input: printed as one line, exit code 2."""


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 1
    try:
        return int(args.func(args) or 0)
    except BrokenPipeError:
        try:  # is it our own output, piped into `head` and the like? Then it is not an error.
            sys.stdout.flush()
        except BrokenPipeError:
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
            return 0
        raise
    except _user_errors() as exc:
        if os.environ.get("GIDRMBO_DEBUG"):  # the full traceback, for bug reports
            raise
        msg = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
        print(f"gidrmbo {args.command}: error: {msg}", file=sys.stderr)
        return 2


def _user_errors() -> tuple:
    """Exceptions that carry a one-line message for the user (bad input, missing files, no GL
    context, an asset that cannot be fetched); set GIDRMBO_DEBUG=1 to see their tracebacks."""
    from render.context import GLContextError
    from scenes.assets import AssetError

    return (UserError, ValueError, FileNotFoundError, FileExistsError, KeyError, GLContextError, AssetError)


if __name__ == "__main__":
    sys.exit(main())
