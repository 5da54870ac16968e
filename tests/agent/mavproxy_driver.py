"""Stock MAVProxy in its own process, driven line by line through its prompt, as a user types.

MAVProxy reads commands from stdin in its interactive loop even when stdin is a pipe
(``input()`` without a terminal); ``--daemon`` and ``--non-interactive`` stop it reading
stdin at all, so neither is used. Closing stdin makes it exit; ``close()`` also kills it.

The driver itself (``MAVProxy``) lives in ``ground.station.stock_gcs``, which ``bench link`` uses too.
What it prints is read in a background thread. Its prompt (``MANUAL> ``, ``AUTO> ``: the
vehicle's mode name from MAVProxy's own table) is written, without a newline, each time it
reads a line; the reader takes prompts off the start of lines and keeps them apart, so a
pattern sees the text alone, and ``mode()`` reads the prompt MAVProxy prints after an
empty line (the mode it believes in at that moment).

``mavproxy_station()`` is the whole rig: MAVProxy on ``udpin:127.0.0.1:PORT`` (an
OS-chosen port), the twin and one agent as processes (``harness.Fleet`` with
``gcs_port=PORT``), the fleet link signed with a key both derive from one passphrase
(``signing key PASSPHRASE`` at MAVProxy's prompt, as a user would), connected.
"""

from __future__ import annotations

import contextlib
import secrets
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

from ground.station.stock_gcs import MODULES, MAVProxy, MAVProxyError, free_udp_port, mavproxy_script  # noqa: F401


def passphrase_key_file(path: Path, passphrase: str) -> Path:
    """The agent's key file for ``passphrase``: SHA-256 of it, what MAVProxy's ``signing key`` uses."""
    from models.signing import SigningKey

    SigningKey.from_passphrase(passphrase).save(path)
    return path


@dataclass
class Station:
    fleet: object  # harness.Fleet (twin and agent processes)
    mavproxy: MAVProxy
    robot_id: int
    scenario: Path


@contextlib.contextmanager
def mavproxy_station(tmp_path: Path, scenario: Path, robot_id: int = 1, *, speed: float = 0.0,
                     agent_args: dict | None = None, modules: str = MODULES,
                     connect_timeout_s: float = 60.0) -> Iterator[Station]:
    """MAVProxy, the twin and robot ``robot_id``'s agent, signed and connected; everything stopped after."""
    from harness import Fleet

    passphrase = secrets.token_hex(16)
    key = passphrase_key_file(tmp_path / "mavproxy.key", passphrase)
    port = free_udp_port()
    fleet = None
    with MAVProxy(port, tmp_path / "mavproxy-home", modules=modules) as mavproxy:
        try:
            mavproxy.expect(r"Waiting for heartbeat", 30)  # bound: the agent's first packets are not lost
            mavproxy.command(f"signing key {passphrase}", r"Setup signing key", 10)
            # Fleet gives every agent its own generated key with --key; a later --key wins (argparse).
            args = {robot_id: {**(agent_args or {}).get(robot_id, {}), "key": key}}
            fleet = Fleet(tmp_path, scenario, [robot_id], agent_args=args, speed=speed, gcs_port=port)
            mavproxy.expect(rf"Detected vehicle {robot_id}:1 on link 0", connect_timeout_s)
            mavproxy.expect(rf"online system {robot_id}", 10)
            yield Station(fleet, mavproxy, robot_id, scenario)
        finally:
            if fleet is not None:
                fleet.close()
