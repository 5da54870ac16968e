"""MAVLink 2 message signing: keys, timestamps that never repeat, and a correct check.

- **Key file**: 32 random bytes written as 64 hex digits, mode 0600
  (``python -m ground keygen PATH``). ``SigningKey`` never shows the key in its
  ``repr``/``str``, so it cannot leak into a log line, an error or an MCAP record.
- **Timestamps** are in 10 us units since 2015-01-01 and must strictly increase per
  (link, system, component). Ours start at the later of the wall clock and the last value
  persisted for this sender (a small file beside the key, written at least once a minute
  and on close), so a restart never reuses one.
- **The check**: pymavlink 2.4.50 records a stream's timestamp *before* it checks the
  signature, so one forged packet with a far-future timestamp blocks the genuine stream
  (``REFERENCE.md``). ``SecureMAVLink`` verifies the signature first and only then
  accepts and records the timestamp; it also keeps the reason of every rejection.
- Unsigned packets are rejected except ``RADIO_STATUS`` (commonly accepted unsigned).
"""

from __future__ import annotations

import hashlib
import hmac
import json
import os
import secrets
import struct
import time
from dataclasses import dataclass
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

from models.errors import EpuckFleetError

EPOCH_2015_S = 1420070400
UNITS_PER_S = 100_000  # 10 us
NEW_STREAM_SLACK = 60 * UNITS_PER_S  # a new stream may start at most one minute behind us
PERSIST_EVERY_S = 30.0
UNSIGNED_ALLOWED = {mavlink.MAVLINK_MSG_ID_RADIO_STATUS}


class SigningError(EpuckFleetError):
    """A key file is missing, unreadable or malformed (the message never contains the key)."""


def now_units() -> int:
    return int((time.time() - EPOCH_2015_S) * UNITS_PER_S)


class SigningKey:
    """A 32-byte signing secret. Its text forms never reveal it."""

    __slots__ = ("_secret", "source")

    def __init__(self, secret: bytes, source: str = "") -> None:
        if len(secret) != 32:
            raise SigningError(f"{source or 'signing key'}: a signing key is 32 bytes, got {len(secret)}")
        self._secret = secret
        self.source = source

    @property
    def secret(self) -> bytes:
        return self._secret

    def fingerprint(self) -> str:
        """A short, one-way id of the key (safe to print) to check both sides use the same one."""
        return hashlib.sha256(b"epuck-fleet key id" + self._secret).hexdigest()[:12]

    def __repr__(self) -> str:
        return f"SigningKey(fingerprint={self.fingerprint()}, source={self.source!r})"

    __str__ = __repr__

    @classmethod
    def generate(cls) -> "SigningKey":
        return cls(secrets.token_bytes(32), "generated")

    @classmethod
    def load(cls, path: str | Path) -> "SigningKey":
        path = Path(path)
        try:
            text = path.read_text(encoding="ascii").strip()
        except FileNotFoundError:
            raise SigningError(f"{path}: no such key file (create one with `python -m ground keygen {path}`)") from None
        except (OSError, UnicodeDecodeError) as error:
            raise SigningError(f"{path}: cannot read the key file ({type(error).__name__})") from None
        if len(text) != 64 or any(c not in "0123456789abcdefABCDEF" for c in text):
            raise SigningError(f"{path}: expected 64 hexadecimal digits (a 32-byte key), got {len(text)} characters")
        return cls(bytes.fromhex(text), str(path))

    def save(self, path: str | Path, overwrite: bool = False) -> None:
        """Write the key with mode 0600; refuses to replace an existing key unless asked."""
        path = Path(path)
        if path.exists() and not overwrite:
            raise SigningError(f"{path}: already exists; refusing to overwrite a key (use --force)")
        path.parent.mkdir(parents=True, exist_ok=True)
        flags = os.O_WRONLY | os.O_CREAT | os.O_TRUNC
        fd = os.open(path, flags, 0o600)
        try:
            os.fchmod(fd, 0o600)
            os.write(fd, (self._secret.hex() + "\n").encode("ascii"))
        finally:
            os.close(fd)


class TimestampStore:
    """Persists the last signing timestamp this sender used."""

    def __init__(self, path: Path | None) -> None:
        self.path = path
        self._last_saved_s = -1e18

    def load(self) -> int:
        if self.path is None or not self.path.exists():
            return 0
        try:
            return int(json.loads(self.path.read_text())["timestamp"])
        except (OSError, ValueError, KeyError, TypeError):
            return 0  # a damaged state file only loses the history; the wall clock still moves us on

    def save(self, timestamp: int, force: bool = False) -> None:
        if self.path is None:
            return
        now = time.monotonic()
        if not force and now - self._last_saved_s < PERSIST_EVERY_S:
            return
        self._last_saved_s = now
        tmp = self.path.with_suffix(self.path.suffix + ".tmp")
        tmp.write_text(json.dumps({"timestamp": timestamp}))
        os.replace(tmp, self.path)


def state_path_for(key: SigningKey, system_id: int, component_id: int) -> Path | None:
    """Where a sender's timestamp is kept: beside the key file."""
    if not key.source or key.source == "generated":
        return None
    path = Path(key.source)
    return path.with_name(f"{path.name}.sys{system_id}-comp{component_id}.timestamp")


@dataclass
class SigningStats:
    accepted: int = 0
    unsigned_rejected: int = 0
    bad_signature: int = 0
    replayed: int = 0
    stale_stream: int = 0
    unsigned_allowed: int = 0

    @property
    def rejected(self) -> int:
        return self.unsigned_rejected + self.bad_signature + self.replayed + self.stale_stream


class SecureMAVLink(mavlink.MAVLink):
    """pymavlink's MAVLink with the signature checked before the timestamp is accepted."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.signing_stats = SigningStats()
        self._sign_unpack = struct.Struct("<IH")
        self.failed_signature = False  # the packet being parsed carried a signature that failed

    def check_signature(self, msgbuf: bytearray, srcSystem: int, srcComponent: int) -> bool:  # noqa: N803 - pymavlink's names
        key = self.signing.secret_key
        assert key is not None
        expected = hashlib.sha256(key + bytes(msgbuf[:-6])).digest()[:6]
        self.failed_signature = True
        if not hmac.compare_digest(expected, bytes(msgbuf[-6:])):
            self.signing_stats.bad_signature += 1
            return False
        low, high = self._sign_unpack.unpack(bytes(msgbuf[-12:-6]))
        timestamp = low + (high << 32)
        stream = (msgbuf[-13], srcSystem, srcComponent)
        last = self.signing.stream_timestamps.get(stream)
        if last is not None:
            if timestamp <= last:
                self.signing_stats.replayed += 1
                return False
        elif timestamp + NEW_STREAM_SLACK < self.signing.timestamp:
            self.signing_stats.stale_stream += 1
            return False
        self.signing.stream_timestamps[stream] = timestamp
        self.signing.timestamp = max(self.signing.timestamp, timestamp)
        self.signing_stats.accepted += 1
        self.failed_signature = False
        return True


def enable_signing(mav: SecureMAVLink, key: SigningKey, link_id: int, store: TimestampStore) -> None:
    """Sign everything ``mav`` sends and reject unsigned input except ``RADIO_STATUS``."""
    stats = mav.signing_stats

    def allow_unsigned(_mav, msg_id: int) -> bool:
        # pymavlink asks this for unsigned packets and for signed ones that failed our check
        signed_but_failed, mav.failed_signature = mav.failed_signature, False
        if msg_id in UNSIGNED_ALLOWED and not signed_but_failed:
            stats.unsigned_allowed += 1
            return True
        if not signed_but_failed:
            stats.unsigned_rejected += 1
        return False

    mav.signing.secret_key = key.secret
    mav.signing.link_id = link_id & 0xFF
    mav.signing.sign_outgoing = True
    mav.signing.allow_unsigned_callback = allow_unsigned
    mav.signing.timestamp = max(now_units(), store.load() + 1)
