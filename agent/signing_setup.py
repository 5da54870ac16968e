"""``SETUP_SIGNING`` on the vehicle: a GCS gives the agent a new signing key.

Policy, and why:

- **Accepted only over a signed link.** Our keyed codec delivers a packet only when its
  signature verified with the current key (``models.signing``), so a ``SETUP_SIGNING``
  that reached a keyed codec was signed by a holder of the current key: the operator.
- **Refused on an unsigned agent** (``--insecure``): the key would travel in clear over a
  link anyone can write to, and a vehicle that took an attacker's key would then lock
  out its real operator. Start the agent with ``--key FILE`` instead.
- **Refused for an all-zero key**, which MAVProxy (``signing remove``) and ArduPilot use
  for "disable signing": signing cannot be switched off remotely; restart the agent with
  ``--insecure`` to run unsigned.
- **Kept across a restart or not taken at all.** The key is saved atomically over the
  agent's key file (tmp 0600, fsync, rename, fsync folder) *before* the codec switches;
  if it cannot be written the change is refused and the old key stays in use, so memory
  and file never disagree. Note that every process that reads that file (the ground, other
  agents sharing it) gets the new key at its next start.
- On acceptance the codec signs and checks with the new key from the next packet on, and
  the message's ``initial_timestamp`` raises our outgoing timestamp if it is ahead.
- ``SETUP_SIGNING`` carries the key in its payload: it is never logged nor forwarded; the
  endpoint's log hook must skip it.
"""

from __future__ import annotations

from pathlib import Path

from models.mavlink_io import MavCodec
from models.signing import SigningError, SigningKey

KEY_BYTES = 32
MAX_TIMESTAMP = 2**48 - 1  # the signature block holds 48 bits of timestamp
_PATH_CHARS = 60  # a STATUSTEXT stays near 150 characters: long paths keep their end


def _short(path: Path) -> str:
    text = str(path)
    return text if len(text) <= _PATH_CHARS else "..." + text[-(_PATH_CHARS - 3):]


def handle_setup_signing(codec: MavCodec, key_path: Path | None, message) -> tuple[bool, str]:
    """Take the key in a ``SETUP_SIGNING`` ``message`` or refuse it: (accepted, text for a STATUSTEXT).

    ``key_path`` is the agent's key file (None when it has none). The text never holds the key.
    """
    if not codec.signed:
        return False, ("SETUP_SIGNING refused: this agent runs unsigned (--insecure), a key sent in clear could come "
                       "from anyone; restart it with --key FILE")
    target = message.target_system
    if target not in (0, codec.system_id):
        return False, f"SETUP_SIGNING refused: it is for system {target}, this is {codec.system_id}"
    secret = bytes(message.secret_key)
    if len(secret) != KEY_BYTES:
        return False, f"SETUP_SIGNING refused: the key has {len(secret)} bytes, expected {KEY_BYTES}"
    if not any(secret):
        return False, ("SETUP_SIGNING refused: an all-zero key means 'disable signing', which cannot be done "
                       "remotely; restart the agent with --insecure for that")
    initial_timestamp = int(message.initial_timestamp)
    if not 0 <= initial_timestamp <= MAX_TIMESTAMP:
        return False, f"SETUP_SIGNING refused: initial_timestamp {initial_timestamp} does not fit in 48 bits"
    if key_path is None:
        return False, "SETUP_SIGNING refused: this agent has no key file to keep the new key across a restart"
    key = SigningKey(secret, str(key_path))
    try:
        key.save_atomic(key_path)
    except SigningError as error:  # its text: the file and the OS's reason
        return False, f"SETUP_SIGNING refused, old key kept: {str(error).replace(str(key_path), _short(key_path))}"
    try:
        codec.rekey(key, initial_timestamp)
    except OSError as error:  # the folder took the key a moment ago; a full disk can still refuse the timestamps
        return False, (f"SETUP_SIGNING: key {key.fingerprint()} saved in {_short(key_path)} but not in use "
                       f"({error.strerror or error}); restart the agent to use it")
    return True, f"signing key changed to {key.fingerprint()}, saved in {_short(key_path)}"
