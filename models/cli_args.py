"""argparse ``type=`` helpers: every port, URL, file and number argument checked at parse time.

Each helper takes the argument's text and returns the parsed value, or raises
``argparse.ArgumentTypeError`` with a one-line reason; argparse then prints the usage and
``error: argument --NAME: REASON`` and exits 2, so a bad command line never ends in a
traceback. Host names are resolved here (``socket.getaddrinfo``), so a name that does
not resolve is an error at start, not a link that silently drops everything.

    parser.add_argument("--gcs", type=cli_args.udp_url, default="udpout:127.0.0.1:14550")
    parser.add_argument("--key", type=cli_args.existing_file)

How the flags of ``python -m twin``, ``python -m agent`` and ``python -m ground ...`` are
named (``tests/test_cli_conventions.py`` walks every parser and checks the rules marked *):

- A flag's unit ends its name: ``--physics-hz``, ``--battery-wh``, ``--size-px``,
  ``--delay-ms``. A share of a whole in 0..1 (a state of charge, a wheel speed over its
  limit) ends in ``-frac``; the fault proxy's probabilities keep the names of its
  ``--netem`` SPEC (``--drop``, ``--duplicate``...), which are probabilities by definition.
- * A time in seconds says which clock: ``--sim-...-s`` for simulated time (the twin's
  clock), ``--wall-...-s`` for wall-clock time (timeouts, waits, how long a process
  runs): ``--sim-duration-s`` stops a twin at a simulated time, ``--wall-duration-s`` an
  agent after wall seconds. Milliseconds (``-ms``) are the fault proxy's network latencies
  and always wall clock.
- One meaning per name: ``--robots N`` is a count (the scenario's first N robots),
  ``--robot-ids 1,2`` a list of robot ids, ``--id`` the process's own robot id.
- * Every flag has a ``help`` text, and every command has ``--log-level``
  (``models.logs``): diagnostics go to stderr through :mod:`logging`, results to stdout.
- A renamed flag keeps its old spelling working through :func:`old_spelling`: hidden from
  ``--help``, it logs a one-line deprecation warning on stderr when used.
- The one line a command exits on when it cannot do its job (a bad scenario, a missing key)
  has argparse's form, ``error: REASON``, whatever found the problem (:func:`print_error`);
  everything said before it goes through :mod:`logging`.
"""

from __future__ import annotations

import argparse
import logging
import math
import socket
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar, cast

from models.errors import ConfigError

T = TypeVar("T")


def _integer(text: str, what: str) -> int:
    try:
        return int(text.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"{what} {text!r} is not a whole number") from None


def port(text: str) -> int:
    """A UDP/TCP port, 1..65535."""
    value = _integer(text, "port")
    if not 1 <= value <= 65535:
        raise argparse.ArgumentTypeError(f"port {value} is out of range 1..65535")
    return value


def port_or_zero(text: str) -> int:
    """A port to bind, 0..65535; 0 lets the OS choose a free one."""
    value = _integer(text, "port")
    if not 0 <= value <= 65535:
        raise argparse.ArgumentTypeError(f"port {value} is out of range 0..65535 (0 lets the OS choose)")
    return value


def int_range(low: int, high: int, what: str = "value") -> Callable[[str], int]:
    """A whole number in low..high (a factory: ``type=int_range(1, 250, "robot id")``)."""

    def check(text: str) -> int:
        value = _integer(text, what)
        if not low <= value <= high:
            raise argparse.ArgumentTypeError(f"{what} {value} is out of range {low}..{high}")
        return value

    check.__name__ = what.replace(" ", "_")
    return check


def resolve_host(host: str, port_number: int) -> str:
    """The IPv4 address of ``host``; ``ArgumentTypeError`` if it does not resolve."""
    try:
        infos = socket.getaddrinfo(host, port_number, socket.AF_INET, socket.SOCK_DGRAM)
    except (OSError, UnicodeError) as error:
        reason = getattr(error, "strerror", None) or str(error) or type(error).__name__
        raise argparse.ArgumentTypeError(f"host {host!r} does not resolve ({reason})") from None
    return cast(str, infos[0][4][0])  # AF_INET: the sockaddr is (host, port)


def bind_host(text: str) -> str:
    """An address to bind (``127.0.0.1``, ``0.0.0.0``, a local name); it must resolve. Returns the text."""
    resolve_host(text.strip(), 0)
    return text.strip()


def host_port(text: str) -> tuple[str, int]:
    """``HOST:PORT`` with a port 1..65535 and a host that resolves; returns (IPv4 address, port)."""
    host, sep, port_text = text.strip().rpartition(":")
    if not sep or not host:
        raise argparse.ArgumentTypeError(f"{text!r}: expected HOST:PORT, e.g. 127.0.0.1:14550")
    value = port(port_text)
    return resolve_host(host, value), value


def udp_url(text: str) -> str:
    """A link URL ``udpin:HOST:PORT``, ``udpout:HOST:PORT`` or ``udp://HOST:PORT``.

    Returns the URL text unchanged (what ``UdpEndpoint`` takes); a ``udpout`` host must resolve.
    """
    from models.mavlink_io import parse_url  # pymavlink loads only when a URL is parsed

    try:
        url = parse_url(text)
    except ConfigError as error:
        raise argparse.ArgumentTypeError(str(error)) from None
    if url.mode == "out":
        resolve_host(url.host, url.port)
    return text.strip()


def or_none(helper: Callable[[str], T]) -> Callable[[str], T | str]:
    """``helper``, or the word 'none' itself (``--bridge none``, ``--log none``), passed on as ``"none"``."""

    def check(text: str) -> T | str:
        return "none" if text.strip().lower() == "none" else helper(text)

    check.__name__ = helper.__name__
    return check


def existing_file(text: str) -> Path:
    """A path to a readable regular file."""
    path = Path(text)
    if not path.exists():
        raise argparse.ArgumentTypeError(f"{text}: no such file")
    if not path.is_file():
        raise argparse.ArgumentTypeError(f"{text}: not a regular file")
    try:
        with path.open("rb"):
            pass
    except OSError as error:
        raise argparse.ArgumentTypeError(f"{text}: cannot read ({error.strerror or error})") from None
    return path


def existing_dir(text: str) -> Path:
    """A path to an existing folder."""
    path = Path(text)
    if not path.is_dir():
        raise argparse.ArgumentTypeError(f"{text}: no such folder")
    return path


def output_file(text: str) -> Path:
    """A file to write: not a folder, and its folder exists or can be created."""
    path = Path(text)
    if path.is_dir():
        raise argparse.ArgumentTypeError(f"{text}: is a folder, expected a file to write")
    parent = next((p for p in [path.parent, *path.parent.parents] if p.exists()), Path("."))
    if not parent.is_dir():
        raise argparse.ArgumentTypeError(f"{text}: {parent} is not a folder")
    return path


def output_dir(text: str) -> Path:
    """A folder to write into: it exists as a folder, or nothing is in its way."""
    path = Path(text)
    if path.exists() and not path.is_dir():
        raise argparse.ArgumentTypeError(f"{text}: exists and is not a folder")
    return path


def _number(text: str) -> float:
    try:
        value = float(text.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
    return value


def positive_float(text: str) -> float:
    """A finite number > 0."""
    value = _number(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"{value:g} must be positive")
    return value


def non_negative_float(text: str) -> float:
    """A finite number >= 0."""
    value = _number(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"{value:g} must not be negative")
    return value


def positive_int(text: str) -> int:
    """A whole number >= 1."""
    value = _integer(text, "value")
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value} must be at least 1")
    return value


def fraction(text: str) -> float:
    """A fraction (probability, state of charge) in 0..1."""
    value = _number(text)
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"{value:g} is not a fraction in 0..1")
    return value


class _OldSpelling(argparse.Action):
    """An option string kept for a renamed flag: it does what the new flag does, after a warning."""

    def __init__(self, option_strings: list[str], dest: str, target: argparse.Action, new: str,
                 **_ignored: Any) -> None:
        kind = target.type if not isinstance(target.type, str) else None  # a registered type name: not ours
        super().__init__(option_strings, target.dest, nargs=target.nargs, const=target.const,
                         default=argparse.SUPPRESS, type=kind, choices=target.choices,
                         help=argparse.SUPPRESS, metavar=target.metavar)
        self.target, self.new = target, new

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, values: Any,
                 option_string: str | None = None) -> None:
        log = logging.getLogger(__name__)
        if not logging.getLogger().handlers:  # parsing comes before the command's logs.setup()
            from models import logs

            logs.setup("warning")
        log.warning("%s is deprecated: it is now spelled %s", option_string, self.new)
        self.target(parser, namespace, values, self.new)


def old_spelling(parser: argparse.ArgumentParser, old: str, new: str) -> None:
    """Keep the option string ``old`` working as the flag ``new`` (added to ``parser`` before).

    ``old`` takes the same values as ``new``, is not shown in ``--help`` and logs a one-line
    deprecation warning (``models.cli_args``, level warning) on stderr when it is used.
    """
    target = next((a for a in parser._actions if new in a.option_strings), None)
    if target is None:
        raise ValueError(f"{parser.prog}: no flag {new} to keep {old} for")
    parser.add_argument(old, action=_OldSpelling, target=target, new=new)


def is_old_spelling(action: argparse.Action) -> bool:
    """Whether ``action`` is an old spelling kept by :func:`old_spelling` (for checkers of parsers)."""
    return isinstance(action, _OldSpelling)


def print_error(reason: object) -> None:
    """Print the line a command exits on, ``error: REASON``, on stderr: the form argparse's own errors have."""
    print(f"error: {reason}", file=sys.stderr, flush=True)
