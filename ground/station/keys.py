"""``python -m ground keygen PATH [--passphrase [TEXT]]``: write a 32-byte MAVLink signing key (mode 0600).

Without ``--passphrase`` the key is random. With it the key is SHA-256(passphrase), the key
a stock GCS derives from the same passphrase (MAVProxy ``signing key PASSPHRASE``, Mission
Planner, QGroundControl), so such a GCS and our fleet sign with one key. The passphrase is
read without echo from a terminal (asked twice), or as one line from a pipe; given as TEXT
it works but lands in the shell history, and we say so.
"""

from __future__ import annotations

import argparse
import getpass
import logging
import sys

from models import cli_args, logs
from models.signing import SigningError, SigningKey

log = logging.getLogger(__name__)

_ASK = object()  # --passphrase given without TEXT: read it from the terminal or stdin


def _read_passphrase() -> str:
    """The passphrase from the terminal (no echo, asked twice) or one line of stdin (its newline dropped)."""
    if sys.stdin.isatty():
        try:
            first = getpass.getpass("passphrase: ")
            second = getpass.getpass("passphrase again: ")
        except EOFError:
            raise SigningError("passphrase: the terminal closed before it was typed") from None
        if first != second:
            raise SigningError("passphrase: the two entries differ; nothing written")
        return first
    line = sys.stdin.readline()
    if not line:
        raise SigningError("passphrase: nothing on stdin (pipe one line, or run in a terminal to be asked)")
    return line.removesuffix("\n").removesuffix("\r")


def _gcs_caveats(passphrase: str) -> list[str]:
    """Why a stock GCS may not derive the same key from this passphrase."""
    caveats = []
    if any(c.isspace() for c in passphrase):
        caveats.append("it contains whitespace: MAVProxy's `signing key` takes only its first word")
    if not passphrase.isascii():
        caveats.append("it is not ASCII: MAVProxy cannot encode it (we hash its UTF-8 bytes)")
    return caveats


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m ground keygen",
        description="Write a 32-byte MAVLink 2 signing key to PATH with mode 0600. Give the same file to the ground "
                    "(--key) and to every agent (--key). Without --passphrase the key is random. With --passphrase the "
                    "key is SHA-256(passphrase), the one a stock GCS derives from the same passphrase (MAVProxy: "
                    "`signing key PASSPHRASE`; Mission Planner, QGroundControl): it is asked twice without echo in a "
                    "terminal, or read as one line from stdin (`... --passphrase < file`); passing TEXT also works but "
                    "leaves it in the shell history. The key itself is never printed; its fingerprint is.",
    )
    parser.add_argument("path", type=cli_args.output_file, help="where to write the key")
    parser.add_argument("--force", action="store_true", help="replace an existing key file")
    parser.add_argument("--passphrase", nargs="?", const=_ASK, default=None, metavar="TEXT",
                        help="derive the key from a passphrase (at least 8 characters) instead of drawing it at "
                             "random; put it after PATH; without TEXT it is read from the terminal or stdin")
    logs.add_argument(parser)
    args = parser.parse_args(argv)
    logs.setup(args.log_level)
    if args.path.exists() and not args.force:  # before asking for a passphrase that would be thrown away
        raise SigningError(f"{args.path}: already exists; refusing to overwrite a key (use --force)")
    if args.passphrase is None:
        key = SigningKey.generate()
    else:
        if args.passphrase is _ASK:
            passphrase = _read_passphrase()
        else:
            passphrase = args.passphrase
            log.warning("a passphrase given on the command line lands in the shell history (and `ps`); "
                        "use `--passphrase` alone to be asked for it")
        key = SigningKey.from_passphrase(passphrase)
        for caveat in _gcs_caveats(passphrase):
            log.warning("passphrase: %s", caveat)
    key.save(args.path, overwrite=args.force)
    print(f"signing key written to {args.path} (mode 0600), fingerprint {key.fingerprint()}")
    if args.passphrase is not None:
        print("a GCS using the same passphrase (MAVProxy: `signing key PASSPHRASE`) signs with this key")
    return 0


def load_key_or_insecure(path: str | None, insecure: bool, who: str, allow_open: bool = False):
    """The key to sign with, or None with a loud warning when ``--insecure`` was given.

    A key file that group or others may read is refused unless ``allow_open`` (``--allow-open-key``).
    """
    if insecure:
        log.warning("%s: --insecure: the fleet link is not signed; anyone on the network can command the fleet", who)
        return None
    if not path:
        raise SigningError("a signing key is required: pass --key FILE (make one with `python -m ground keygen FILE`) "
                           "or --insecure")
    return SigningKey.load(path, allow_open_permissions=allow_open)
