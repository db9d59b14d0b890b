"""The ``kcalib`` command line: ``main`` parses, runs the command, and turns a user's mistake into one line."""

from __future__ import annotations

import logging
import sys
import warnings

from kcalib.cli._parser import build_parser

__all__ = ["build_parser", "main"]


def main(argv: list[str] | None = None) -> int:
    """Entry point: user mistakes (missing files, bad values) print one line and exit with status 2."""
    args = build_parser().parse_args(argv)
    shown = warnings.showwarning
    warnings.showwarning = _one_line_warning(args.command)
    # kcalib's own log (kcalib.inputs, kcalib.data.bag) says its warnings the same way.
    handler = logging.StreamHandler(sys.stderr)
    handler.setLevel(logging.WARNING)
    handler.setFormatter(logging.Formatter(f"kcalib {args.command}: warning: %(message)s"))
    logger = logging.getLogger("kcalib")
    logger.addHandler(handler)
    try:
        return args.func(args)
    except FileExistsError as err:
        hint = " (pass --force to overwrite)" if hasattr(args, "force") else ""
        if args.command == "train":
            hint = " (pass --resume to continue that run, or another --out)"
        print(f"kcalib {args.command}: error: {err}{hint}", file=sys.stderr)
        return 2
    except (FileNotFoundError, ValueError) as err:
        print(f"kcalib {args.command}: error: {err}", file=sys.stderr)
        return 2
    finally:
        warnings.showwarning = shown
        logger.removeHandler(handler)


def _one_line_warning(command: str):
    """Return a ``warnings.showwarning`` printing ``kcalib COMMAND: warning: ...``, not the source line behind it."""

    def show(message, category, filename, lineno, file=None, line=None) -> None:
        print(f"kcalib {command}: warning: {message}", file=file or sys.stderr)

    return show
