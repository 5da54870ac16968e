#!/usr/bin/env python3
"""Set up the project's ``.venv`` and run its main job or its tests.

    python3.11 dev.py demo [ARGS...]   # set up if needed, then run the main job
    python3.11 dev.py test [ARGS...]   # set up if needed, then run the whole test suite

Set-up is idempotent: the virtual environment in ``.venv`` is created on first use and
re-installed only when ``pyproject.toml`` or ``constraints.txt`` change (a stamp file
holds their hash). Only the Python standard library is used here, so a fresh machine
needs nothing but Python 3.11 and the package registry.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
import venv
from pathlib import Path

ROOT = Path(__file__).resolve().parent
VENV = ROOT / ".venv"
STAMP = VENV / ".epuck-fleet-installed"
PYTHON = VENV / "bin" / "python"


def _wanted_stamp() -> str:
    digest = hashlib.sha256()
    for name in ("pyproject.toml", "constraints.txt"):
        digest.update((ROOT / name).read_bytes())
    return digest.hexdigest()


def ensure_venv() -> None:
    """Create ``.venv`` and install the project with its extras, unless already done."""
    if sys.version_info < (3, 11):
        sys.exit(f"dev.py: Python >= 3.11 is required, this is {sys.version.split()[0]}")
    if not PYTHON.exists():
        print(f"dev.py: creating {VENV}", flush=True)
        venv.EnvBuilder(with_pip=True).create(VENV)
    wanted = _wanted_stamp()
    if STAMP.exists() and STAMP.read_text() == wanted:
        return
    print("dev.py: installing epuck-fleet and its dependencies into .venv", flush=True)
    pip = [str(PYTHON), "-m", "pip", "install", "--disable-pip-version-check"]
    subprocess.run(pip + ["--upgrade", "pip"], check=True, cwd=ROOT)
    subprocess.run(
        pip + ["-c", "constraints.txt", "-e", ".[train,dev,flower]"], check=True, cwd=ROOT
    )
    STAMP.write_text(wanted)


def main(argv: list[str]) -> int:
    if not argv or argv[0] in ("-h", "--help"):
        print(__doc__)
        return 0 if argv else 2
    command, rest = argv[0], argv[1:]
    ensure_venv()
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    if command == "demo":
        args = [str(PYTHON), "-m", "ground", "demo", *rest]  # the fleet demo; extra args go to it
    elif command == "test":
        args = [str(PYTHON), "-m", "pytest", "-n", "2", "-q", *rest]
    elif command == "setup":
        return 0
    else:
        print(f"dev.py: unknown command {command!r}; use demo, test or setup", file=sys.stderr)
        return 2
    return subprocess.run(args, cwd=ROOT, env=env).returncode


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
