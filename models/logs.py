"""One logging set-up for every command line of the project (``--log-level``).

Diagnostics (what a process is doing, warnings, why it gave up) go through :mod:`logging`
to stderr, so they can be filtered by level and never mix with what a command is asked to
print on stdout (tables, the live fleet view, JSON). Each module logs to
``logging.getLogger(__name__)``; a command adds the flag and calls :func:`setup` once:

    logs.add_argument(parser)
    args = parser.parse_args(argv)
    logs.setup(args.log_level)

The format carries the level and the logger's name (``agent.runner``, ``twin.bridge_server``),
so a fleet's interleaved stderr streams still say who spoke.
"""

from __future__ import annotations

import argparse
import logging
import sys
from typing import TextIO

LEVELS = ("debug", "info", "warning", "error")
DEFAULT_LEVEL = "info"
FORMAT = "%(levelname)s %(name)s: %(message)s"
PACKAGES = ("models", "twin", "agent", "ground")  # the loggers --log-level sets (their modules log below them)


def add_argument(parser: argparse.ArgumentParser, default: str = DEFAULT_LEVEL) -> None:
    """Add ``--log-level {debug,info,warning,error}`` to ``parser``."""
    parser.add_argument("--log-level", choices=LEVELS, default=default,
                        help="how much the process reports on stderr: debug, info, warning or error "
                             "(default: %(default)s)")


class _StderrHandler(logging.StreamHandler):  # type: ignore[type-arg]
    """Writes to whatever ``sys.stderr`` is when a record comes (pytest's capture, a redirect),
    not to the stream that was current at set-up, which may be closed by then."""

    def __init__(self) -> None:
        super().__init__()

    @property
    def stream(self) -> TextIO:
        return sys.stderr

    @stream.setter
    def stream(self, value: TextIO) -> None:
        pass  # always sys.stderr


def setup(level: str = DEFAULT_LEVEL, stream: TextIO | None = None) -> None:
    """Send the project's log records at ``level`` and above to ``stream`` (default: stderr).

    Replaces only the handler a previous call installed, so calling it again (tests, a
    command run in-process twice) changes the level instead of doubling every line, and
    handlers that others installed on the root logger (pytest's caplog) stay.
    """
    if level not in LEVELS:
        raise ValueError(f"log level {level!r} is not one of {', '.join(LEVELS)}")
    root = logging.getLogger()
    for previous in list(root.handlers):
        if getattr(previous, "_epuck_fleet", False):
            root.removeHandler(previous)
    handler: logging.Handler = _StderrHandler() if stream is None else logging.StreamHandler(stream)
    setattr(handler, "_epuck_fleet", True)  # noqa: B010  (marks the handler this module installed)
    handler.setFormatter(logging.Formatter(FORMAT))
    root.addHandler(handler)
    # Our packages at the chosen level; everybody else's (onnxscript, flwr, matplotlib) only
    # from warnings up, so that `--log-level info` is about this project's processes.
    chosen = getattr(logging, level.upper())
    root.setLevel(max(chosen, logging.WARNING))
    for name in PACKAGES:
        logging.getLogger(name).setLevel(chosen)
