"""``python -m ground keygen PATH``: write a new 32-byte MAVLink signing key (mode 0600)."""

from __future__ import annotations

import argparse
import sys

from models import cli_args
from models.signing import SigningKey


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m ground keygen",
        description="Write a new random 32-byte MAVLink 2 signing key to PATH with mode 0600. Give the same file to "
                    "the ground (--key) and to every agent (--key). The key itself is never printed; the fingerprint is.",
    )
    parser.add_argument("path", type=cli_args.output_file, help="where to write the key")
    parser.add_argument("--force", action="store_true", help="replace an existing key file")
    args = parser.parse_args(argv)
    key = SigningKey.generate()
    key.save(args.path, overwrite=args.force)
    print(f"signing key written to {args.path} (mode 0600), fingerprint {key.fingerprint()}")
    return 0


def load_key_or_insecure(path: str | None, insecure: bool, who: str, allow_open: bool = False):
    """The key to sign with, or None with a loud warning when ``--insecure`` was given.

    A key file that group or others may read is refused unless ``allow_open`` (``--allow-open-key``).
    """
    if insecure:
        print(f"{who}: WARNING: --insecure: the fleet link is not signed; anyone on the network can command the fleet",
              file=sys.stderr)
        return None
    if not path:
        from models.signing import SigningError

        raise SigningError("a signing key is required: pass --key FILE (make one with `python -m ground keygen FILE`) "
                           "or --insecure")
    return SigningKey.load(path, allow_open_permissions=allow_open)
