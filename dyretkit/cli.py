"""The `dyret` command. Thin: each stage registers its own sub-commands (a `register(subparsers)` in its
`cli` module); this file only dispatches and turns user errors, and the operating system's refusals (a read-only or
full output path), into one line and exit status 2, and keeps a reader that went away (`dyret ... | head -1`)
from ending a command (decision 0035)."""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import sys
import warnings
from typing import Any, TextIO

from dyretkit import __version__
from dyretkit.cliargs import Parser
from dyretkit.errors import UserError, os_error_text
from dyretkit.userdata import printable

# the status a shell gives a command killed by SIGPIPE (128 + 13): what `yes | head -1` reports under pipefail
READER_GONE_STATUS = 141


class ReaderGone:
    """stdout or stderr whose reader may go away (`dyret run ... | head -1`): the first write that finds the
    pipe closed (EPIPE; Python ignores SIGPIPE, so the write raises instead of the process dying) ends the
    printing, not the command. Later writes are dropped and the stream's descriptor is pointed at /dev/null,
    so what Python still holds in its buffer flushes there at exit instead of printing "Exception ignored".
    Why not die as `cat` does: a command's work is not its printing. `dyret run` prints its report after the
    ramp to rest, and a BrokenPipeError there skipped its exit status (a fault's reason and exit 1 were
    lost: it said "dyret: error: Broken pipe", exit 2); `dyret export` or `dyret evolve` cut short by their
    reader would leave half their work. An output that cannot be written (`> /dev/full`) ends the printing
    the same way and is said once at the end (`error`). A descriptor closed before the start (`>&-`: Python's
    stream is None) takes every write without a word, as print() on None does. Everything else is the
    wrapped stream's."""

    def __init__(self, stream: TextIO | None) -> None:
        self.stream = stream
        self.gone = False  # the reader went away (EPIPE)
        self.error: OSError | None = None  # any other failure to write (a full disk)

    def _stop(self, exc: OSError) -> None:
        if isinstance(exc, BrokenPipeError):
            self.gone = True
        else:
            self.error = exc
        try:
            fd = self.stream.fileno()  # type: ignore[union-attr]  # (write and flush never call this on None)
        except (OSError, ValueError, AttributeError):  # a test's capture buffer has no descriptor
            return
        devnull = os.open(os.devnull, os.O_WRONLY)
        try:
            os.dup2(devnull, fd)
        finally:
            os.close(devnull)

    def write(self, text: str) -> int:
        if not (self.gone or self.error or self.stream is None):
            try:
                return self.stream.write(text)
            except OSError as exc:
                self._stop(exc)
        return len(text)

    def writelines(self, lines: Any) -> None:
        for line in lines:
            self.write(line)

    def flush(self) -> None:
        if self.gone or self.error or self.stream is None:
            return
        try:
            self.stream.flush()
        except OSError as exc:
            self._stop(exc)
            with contextlib.suppress(OSError):
                self.stream.flush()  # into /dev/null now: Python's buffer is emptied, nothing left for exit

    def __getattr__(self, name: str) -> Any:
        return getattr(self.stream, name)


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
    out, err = ReaderGone(sys.stdout), ReaderGone(sys.stderr)
    saved_streams, (sys.stdout, sys.stderr) = (sys.stdout, sys.stderr), (out, err)
    try:
        try:
            status = _dispatch(argv)
        except SystemExit as exc:  # --help, --version: argparse exits; the status below is still theirs
            if not isinstance(exc.code, int | None):
                raise
            status = exc.code or 0
    finally:  # flushed here, not at exit: a reader gone by now still changes the status (and --help's exit)
        out.flush()
        err.flush()
        sys.stdout, sys.stderr = saved_streams
    if out.error is not None:  # said last, once: the report above it (if any) is cut short
        err.write(f"dyret: error: the output could not be written ({os_error_text(out.error)}): it is incomplete\n")
        err.flush()
    if status != 0:  # the command's own failure (a fault, a bad input) is what its status says
        return status
    if out.error is not None:
        return 2
    # the work was done, its printing was not all read: the shell's SIGPIPE status
    return READER_GONE_STATUS if out.gone or err.gone else 0


def _dispatch(argv: list[str] | None) -> int:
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
