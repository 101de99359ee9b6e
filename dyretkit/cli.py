"""The `dyret` command. Thin: each stage registers its own sub-commands (a `register(subparsers)` in its
`cli` module); this file only dispatches and turns user errors, and the operating system's refusals (a read-only or
full output path), into one line and exit status 2."""

from __future__ import annotations

import argparse
import importlib
import sys
import warnings

from dyretkit import __version__
from dyretkit.cliargs import Parser
from dyretkit.errors import UserError, os_error_text
from dyretkit.userdata import printable

# (module, doc) — each module's register() adds one or more sub-commands.
COMMAND_MODULES = [
    "dyretkit.evaluate.cli",
    "dyretkit.bench",
    "dyretkit.evolve.cli",
    "dyretkit.library.cli",
    "dyretkit.record.cli",
    "dyretkit.experiment.cli",
    "dyretkit.can.cli",
    "dyretkit.runtime.cli",
    "dyretkit.remote.cli",
    "dyretkit.lab.cli",
]


def build_parser() -> argparse.ArgumentParser:
    """Every command's parser, registered by the stages' `cli` modules; building it imports no MuJoCo, pyribs
    or Rerun (tests/test_design.py), so `--help` is instant."""
    parser = Parser(prog="dyret", description="DyRET gait primitives: evolve, export, run, log, replay.")
    parser.add_argument("--version", action="version", version=f"dyretkit {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser)
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def _show_warning(message, category, filename, lineno, file=None, line=None):
    """Our own warnings (a library version skipped, a model mismatch allowed) as one `dyret: warning:` line,
    whichever command meets them; anyone else's as Python prints them."""
    if issubclass(category, UserWarning) and category.__module__.startswith("dyretkit."):
        sys.stderr.write(f"dyret: warning: {printable(str(message), 2000)}\n")
    else:
        _python_showwarning(message, category, filename, lineno, file, line)


_python_showwarning = warnings.showwarning


def main(argv: list[str] | None = None) -> int:
    """The `dyret` entry point: a user error or a refused path is one line and exit 2, never a traceback."""
    parser = build_parser()
    saved, warnings.showwarning = warnings.showwarning, _show_warning
    try:
        args = parser.parse_args(argv)  # a bad argument is a UserError too (cliargs.Parser.error)
        if not getattr(args, "func", None):
            parser.print_help()
            return 2
        return int(args.func(args) or 0)
    except UserError as exc:
        sys.stderr.write(f"dyret: error: {printable(str(exc), 2000)}\n")
        return 2
    except OSError as exc:  # an output path that cannot be written, a full disk, a file that vanished
        sys.stderr.write(f"dyret: error: {os_error_text(exc)}\n")
        return 2
    except KeyboardInterrupt:
        sys.stderr.write("dyret: interrupted\n")
        return 130
    finally:
        warnings.showwarning = saved


if __name__ == "__main__":
    raise SystemExit(main())
