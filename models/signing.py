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
- **Restarts**: the spec lets a receiver persist the last timestamp of each incoming
  stream (link, system, component). We do, beside the key, one file per *receiving*
  (system, component) (``streams_path_for``: agents sharing a key file do not clobber each
  other's), written atomically (tmp, fsync, rename) at most once every
  ``STREAMS_PERSIST_EVERY_S`` when something changed, and on close; it is loaded when
  signing is enabled. A crash can still lose up to that second of accepted packets, so we
  add an equivalent rule that closes the gap: a receiver accepts a stream only with a
  timestamp newer than max(its persisted value, the receiver's start time minus
  ``START_CLOCK_SKEW_S``). Genuine senders stamp at least their wall clock (ours start at
  max(now, persisted + 1); every sender moves up to the newest timestamp it hears), so
  they pass, while a packet captured before the restart carries an older timestamp and is
  refused, even for a stream the file never saw. What is left: a packet captured less than
  ``START_CLOCK_SKEW_S`` before a restart, by a receiver whose file missed it (it was
  accepted in the last second before a crash) - a process restart takes longer than that.
  The cost: a sender whose clock runs more than the allowance behind ours loses its
  packets until it hears one of ours and moves up (``before_start`` in the stats).
- Unsigned packets are rejected except ``RADIO_STATUS`` (commonly accepted unsigned).
- Key files must not be open to group or others (``SigningKey.load`` refuses them with
  the ``chmod 600`` fix, unless ``allow_open_permissions=True``).
- **Passphrases**: stock ground stations (MAVProxy ``signing setup|key PASSPHRASE``,
  Mission Planner, QGroundControl) derive the key as SHA-256(passphrase), so
  ``SigningKey.from_passphrase`` gives the key they sign with. Such a key is only as strong
  as its passphrase: anyone who records one signed packet can test guesses offline, so we
  refuse an empty one and, unless asked, one under ``MIN_PASSPHRASE_CHARS``.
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
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from models.durable import write_atomic
from models.errors import ModelsError

EPOCH_2015_S = 1420070400
UNITS_PER_S = 100_000  # 10 us
NEW_STREAM_SLACK = 60 * UNITS_PER_S  # a new stream may start at most one minute behind us
PERSIST_EVERY_S = 30.0
STREAMS_PERSIST_EVERY_S = 1.0  # incoming stream timestamps are written at most this often (and on close)
START_CLOCK_SKEW_S = 1.0  # a sender's clock may run this far behind the receiver's at its start [s]
UNSIGNED_ALLOWED = {mavlink.MAVLINK_MSG_ID_RADIO_STATUS}
MIN_PASSPHRASE_CHARS = 8
_SOURCES_WITHOUT_FILE = ("", "generated", "passphrase")  # key sources that name no key file to keep state beside


class SigningError(ModelsError):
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
    def from_passphrase(cls, passphrase: str, source: str = "passphrase", *, allow_short: bool = False) -> "SigningKey":
        """The key a stock GCS derives from ``passphrase``: SHA-256 of its UTF-8 bytes.

        An empty passphrase is refused; one under ``MIN_PASSPHRASE_CHARS`` characters too,
        unless ``allow_short``. MAVProxy reads the passphrase as one ASCII word, so a GCS
        typing it there needs one without spaces or non-ASCII characters.
        """
        if not passphrase:
            raise SigningError(f"{source}: the passphrase is empty; "
                               f"choose one of at least {MIN_PASSPHRASE_CHARS} characters")
        if len(passphrase) < MIN_PASSPHRASE_CHARS and not allow_short:
            raise SigningError(f"{source}: the passphrase has {len(passphrase)} characters, fewer than "
                               f"{MIN_PASSPHRASE_CHARS}: anyone who records one signed packet can guess it offline; "
                               f"choose a longer one")
        return cls(hashlib.sha256(passphrase.encode("utf-8")).digest(), source)

    @classmethod
    def load(cls, path: str | Path, *, allow_open_permissions: bool = False) -> "SigningKey":
        """Read a key file; one that group or others may read or write is refused unless allowed."""
        path = Path(path)
        try:
            mode = path.stat().st_mode
            text = path.read_text(encoding="ascii").strip()
        except FileNotFoundError:
            raise SigningError(f"{path}: no such key file (create one with `python -m ground keygen {path}`)") from None
        except (OSError, UnicodeDecodeError) as error:
            raise SigningError(f"{path}: cannot read the key file ({type(error).__name__})") from None
        if mode & 0o077 and os.name == "posix" and not allow_open_permissions:
            raise SigningError(f"{path}: key file mode {mode & 0o777:04o} lets group or others read or write the key; "
                               f"fix it with `chmod 600 {path}` (or allow it explicitly with --allow-open-key)")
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

    def save_atomic(self, path: str | Path) -> None:
        """Replace ``path`` with this key so that a crash leaves the old key or the new one, whole.

        Written to a tmp file (mode 0600) beside it, fsynced, renamed over ``path``, then the
        folder is fsynced. ``SigningError`` (with the reason, never the key) if that fails;
        ``path`` is then untouched.
        """
        path = Path(path)
        try:
            write_atomic(path, (self._secret.hex() + "\n").encode("ascii"), mode=0o600)
        except OSError as error:
            raise SigningError(f"{path}: cannot write the key file ({error.strerror or error})") from None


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
    if key.source in _SOURCES_WITHOUT_FILE:
        return None
    path = Path(key.source)
    return path.with_name(f"{path.name}.sys{system_id}-comp{component_id}.timestamp")


def streams_path_for(key: SigningKey, system_id: int, component_id: int) -> Path | None:
    """Where a receiver keeps its incoming streams' timestamps: beside the key, per receiving (system, component)."""
    if key.source in _SOURCES_WITHOUT_FILE:
        return None
    path = Path(key.source)
    return path.with_name(f"{path.name}.sys{system_id}-comp{component_id}.streams.timestamp")


def _fsync_folder(folder: Path) -> None:
    """Make a rename durable; some file systems cannot open a folder, and then the rename is all we get."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass  # no durable rename here; the start-time rule covers a lost write
    finally:
        os.close(fd)


Stream = tuple[int, int, int]  # (link id, system id, component id) of an incoming stream


class StreamStore:
    """Persists the last accepted timestamp of every incoming stream of one receiver.

    ``save`` writes atomically (tmp file, fsync, rename), at most every
    ``STREAMS_PERSIST_EVERY_S`` unless forced. A write that fails (disk full, read-only
    folder) is kept in ``error`` and retried later rather than stopping the receiver: the
    start-time rule still refuses what was captured before a restart.
    """

    def __init__(self, path: Path | None) -> None:
        self.path = path
        self.error: str | None = None
        self._last_saved_s = -1e18

    def load(self) -> dict[Stream, int]:
        if self.path is None or not self.path.exists():
            return {}
        try:
            rows = json.loads(self.path.read_text())["streams"]
            return {(int(link), int(system), int(component)): int(stamp) for link, system, component, stamp in rows}
        except (OSError, ValueError, KeyError, TypeError):
            return {}  # a damaged file only loses the history; the start-time rule still holds

    def due(self) -> bool:
        return time.monotonic() - self._last_saved_s >= STREAMS_PERSIST_EVERY_S

    def save(self, streams: dict[Stream, int], force: bool = False) -> None:
        if self.path is None or not (force or self.due()):
            return
        self._last_saved_s = time.monotonic()
        rows = [[link, system, component, stamp] for (link, system, component), stamp in sorted(streams.items())]
        tmp = self.path.with_name(f"{self.path.name}.{os.getpid()}.tmp")
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
            try:
                os.write(fd, json.dumps({"streams": rows}).encode("ascii"))
                os.fsync(fd)
            finally:
                os.close(fd)
            os.replace(tmp, self.path)
            _fsync_folder(self.path.parent)
            self.error = None
        except OSError as error:
            self.error = f"{self.path}: cannot save the incoming stream timestamps: {error.strerror or error}"


@dataclass
class SigningStats:
    accepted: int = 0
    unsigned_rejected: int = 0
    bad_signature: int = 0
    replayed: int = 0
    stale_stream: int = 0
    before_start: int = 0  # stamped before this receiver started (captured before a restart, or a lagging clock)
    unsigned_allowed: int = 0

    @property
    def rejected(self) -> int:
        return self.unsigned_rejected + self.bad_signature + self.replayed + self.stale_stream + self.before_start


class SecureMAVLink(mavlink.MAVLink):  # type: ignore[misc]  # pymavlink is untyped: its MAVLink is Any
    """pymavlink's MAVLink with the signature checked before the timestamp is accepted."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.signing_stats = SigningStats()
        self._sign_unpack = struct.Struct("<IH")
        self.failed_signature = False  # the packet being parsed carried a signature that failed
        self.stream_floor = 0  # every stream's timestamp must be newer: our start time less the skew allowance
        self.stream_store = StreamStore(None)
        self._streams_changed = False

    def persist_streams(self, force: bool = False) -> None:
        """Write the incoming streams' timestamps if they changed (at most once a second unless forced)."""
        if self._streams_changed and (force or self.stream_store.due()):
            self._streams_changed = False
            self.stream_store.save(self.signing.stream_timestamps, force=True)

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
        if last is not None and timestamp <= last:
            self.signing_stats.replayed += 1
            return False
        if timestamp <= self.stream_floor:
            self.signing_stats.before_start += 1
            return False
        if last is None and timestamp + NEW_STREAM_SLACK < self.signing.timestamp:
            self.signing_stats.stale_stream += 1
            return False
        self.signing.stream_timestamps[stream] = timestamp
        self.signing.timestamp = max(self.signing.timestamp, timestamp)
        self.signing_stats.accepted += 1
        self.failed_signature = False
        self._streams_changed = True
        self.persist_streams()
        return True


def enable_signing(mav: SecureMAVLink, key: SigningKey, link_id: int, store: TimestampStore,
                   streams: StreamStore | None = None) -> None:
    """Sign everything ``mav`` sends and reject unsigned input except ``RADIO_STATUS``.

    ``streams`` holds the incoming streams' timestamps of an earlier run (loaded here); from
    now on every stream must also be newer than this start less ``START_CLOCK_SKEW_S``.
    """
    stats = mav.signing_stats

    def allow_unsigned(_mav: Any, msg_id: int) -> bool:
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
    mav.stream_store = streams or StreamStore(None)
    mav.signing.stream_timestamps.update(mav.stream_store.load())
    mav.stream_floor = now_units() - int(START_CLOCK_SKEW_S * UNITS_PER_S)
