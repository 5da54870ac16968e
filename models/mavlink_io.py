"""The one place pymavlink is wrapped: MAVLink 2 packing and parsing over UDP sockets.

We use pymavlink's generated ``common`` dialect directly (no ``mavutil``, no environment
variables read at import): a ``MavCodec`` packs messages with its own sequence counter
and parses datagrams that may hold several messages. ``UdpEndpoint`` is a plain
non-blocking UDP socket bound to a local address; URLs follow pymavlink's spelling:

- ``udpin:HOST:PORT`` binds and answers whoever it heard from,
- ``udpout:HOST:PORT`` (also ``udp://HOST:PORT``) binds an ephemeral port and sends there.

Port 0 in ``udpin`` asks the OS for a free port (tests always do).
"""

from __future__ import annotations

import socket
import struct
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any, TypeAlias, cast

from pymavlink.dialects.v20 import common as mavlink

from models.errors import ConfigError
from models.signing import (START_CLOCK_SKEW_S, UNITS_PER_S, SecureMAVLink, SigningError, SigningKey, SigningStats,
                            StreamStore, TimestampStore, enable_signing, now_units, state_path_for, streams_path_for)


Message: TypeAlias = mavlink.MAVLink_message  # Any to the type checker: pymavlink is untyped


def _with_extensions(base: Any, extra: list[tuple[str, str, str]]) -> Any:
    """A message class with the current spec's extension fields appended.

    Extension fields are outside CRC_EXTRA and come after every base field on the wire,
    so the bytes stay readable by older definitions (they ignore the tail) and ours read
    older senders' messages with the extensions as zero.
    """
    names = [name for name, _, _ in extra]
    fmt = bytes(base.native_format).decode() + "".join(code for _, code, _ in extra)
    n_base = len(base.fieldnames)

    def __init__(self: Any, *args: Any, **kwargs: Any) -> None:  # noqa: N807 - pymavlink builds messages positionally
        values = dict(zip(names, args[n_base:]))
        values.update({name: kwargs.pop(name) for name in names if name in kwargs})
        base.__init__(self, *args[:n_base], **kwargs)
        self._fieldnames = cls.fieldnames
        for name in names:
            setattr(self, name, values.get(name, 0))

    def pack(self: Any, mav: Any, force_mavlink1: bool = False) -> bytes:
        payload = cls.unpacker.pack(*(getattr(self, name) for name in cls.ordered_fieldnames))
        return cast(bytes, self._pack(mav, self.crc_extra, payload, force_mavlink1=force_mavlink1))

    cls: Any = type(base.__name__, (base,), {
        "fieldnames": base.fieldnames + names,
        "ordered_fieldnames": base.ordered_fieldnames + names,
        "fieldtypes": base.fieldtypes + [kind for _, _, kind in extra],
        "native_format": bytearray(fmt.encode()),
        "orders": base.orders + list(range(n_base, n_base + len(extra))),
        "lengths": base.lengths + [1] * len(extra),
        "array_lengths": base.array_lengths + [0] * len(extra),
        "unpacker": struct.Struct(fmt),
        "__init__": __init__,
        "pack": pack,
    })
    mavlink.mavlink_map[base.id] = cls
    return cls


# pymavlink 2.4.50's common.xml predates the mission opaque ids of the current MAVLink
# spec; register those extension fields so missions carry an id that changes with each
# new mission (MISSION_CURRENT.mission_id, MISSION_COUNT.opaque_id, MISSION_ACK.opaque_id).
MissionCurrent = _with_extensions(mavlink.MAVLink_mission_current_message, [("mission_id", "I", "uint32_t")])
MissionCount = _with_extensions(mavlink.MAVLink_mission_count_message, [("opaque_id", "I", "uint32_t")])
MissionAck = _with_extensions(mavlink.MAVLink_mission_ack_message, [("opaque_id", "I", "uint32_t")])
class ProtocolVersion(mavlink.MAVLink_message):  # type: ignore[misc]  # pymavlink is untyped: its message class is Any
    """``PROTOCOL_VERSION`` (id 300), the answer to ``MAV_CMD_REQUEST_PROTOCOL_VERSION``: in the current
    common.xml but not in pymavlink 2.4.50's, so defined here the way pymavlink generates messages."""

    id = 300
    msgname = "PROTOCOL_VERSION"
    fieldnames = ["version", "min_version", "max_version", "spec_version_hash", "library_version_hash"]
    ordered_fieldnames = list(fieldnames)
    fieldtypes = ["uint16_t", "uint16_t", "uint16_t", "uint8_t", "uint8_t"]
    fielddisplays_by_name: dict[str, str] = {}
    fieldenums_by_name: dict[str, str] = {}
    fieldunits_by_name: dict[str, str] = {}
    native_format = bytearray(b"<HHHBB")
    orders = [0, 1, 2, 3, 4]
    lengths = [1, 1, 1, 8, 8]
    array_lengths = [0, 0, 0, 8, 8]
    crc_extra = 217
    unpacker = struct.Struct("<HHH8B8B")
    instance_field = None
    instance_offset = -1

    def __init__(self, version: int, min_version: int, max_version: int, spec_version_hash: Iterable[int],
                 library_version_hash: Iterable[int]) -> None:
        mavlink.MAVLink_message.__init__(self, ProtocolVersion.id, ProtocolVersion.msgname)
        self._fieldnames = ProtocolVersion.fieldnames
        self._instance_field = None
        self._instance_offset = -1
        self.version, self.min_version, self.max_version = version, min_version, max_version
        self.spec_version_hash = list(spec_version_hash)
        self.library_version_hash = list(library_version_hash)

    def pack(self, mav: Any, force_mavlink1: bool = False) -> bytes:
        payload = self.unpacker.pack(self.version, self.min_version, self.max_version, *self.spec_version_hash,
                                     *self.library_version_hash)
        return cast(bytes, self._pack(mav, self.crc_extra, payload, force_mavlink1=force_mavlink1))


mavlink.mavlink_map[ProtocolVersion.id] = ProtocolVersion


SOCKET_BUFFER_BYTES = 4 * 1024 * 1024
MAX_DATAGRAM_BYTES = 65_507


class MavCodec:
    """Packs and parses MAVLink 2 messages for one (system, component).

    With a ``key`` every packet sent is signed and every packet received must carry a
    valid signature with a fresh timestamp (``models.signing``); without one the codec
    neither signs nor checks (the bridge, which never leaves the robot, runs that way).
    A keyed codec keeps, beside the key file, its own last timestamp and those of the
    streams it received, so neither a restart of it nor of its peers lets a replay in.
    """

    def __init__(self, system_id: int, component_id: int, key: SigningKey | None = None, link_id: int = 0) -> None:
        self.system_id = system_id
        self.component_id = component_id
        self._mav = SecureMAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self._mav.robust_parsing = True
        self.bad_messages = 0
        self.signed = key is not None
        self._seq: dict[object, int] = {}  # the next sequence number of each peer's link
        self._store = TimestampStore(state_path_for(key, system_id, component_id) if key else None)
        if key is not None:
            streams = StreamStore(streams_path_for(key, system_id, component_id))
            enable_signing(self._mav, key, link_id, self._store, streams)

    @property
    def signing_stats(self) -> SigningStats:
        return self._mav.signing_stats

    def pack(self, message: Message, peer: object = None) -> bytes:
        """Pack ``message`` as the next packet of the link to ``peer``.

        MAVLink's ``seq`` counts a sender's packets on one link, so that the receiver reads
        its loss from the gaps; a sender with several peers on one socket (the ground, one
        link per robot) keeps one counter per peer, else every peer would see the others'
        packets as lost. pymavlink advances ``seq`` only in ``MAVLink.send``, which we do not
        use, so the counter is kept here.
        """
        seq = self._seq.get(peer, 0)
        self._mav.seq = seq
        if self.signed:
            self._mav.signing.timestamp = max(self._mav.signing.timestamp, now_units())
            data: bytes = message.pack(self._mav)
            self._store.save(self._mav.signing.timestamp)
            self._mav.persist_streams()
        else:
            data = message.pack(self._mav)
        self._seq[peer] = (seq + 1) % 256
        return data

    def close(self) -> None:
        """Persist the signing timestamp and the incoming streams' (safe to call twice)."""
        if self.signed:
            self._store.save(self._mav.signing.timestamp, force=True)
            self._mav.persist_streams(force=True)

    def rekey(self, key: SigningKey, initial_timestamp: int = 0) -> None:
        """Sign and check with ``key`` from the next packet on (``SETUP_SIGNING``); keyed codecs only.

        Our timestamp never goes back: it becomes the newest of the current one, the wall
        clock, ``initial_timestamp`` [10 us since 2015-01-01] and the last one persisted
        beside the new key. The old key's files get their last state first; from now on the
        timestamps go beside the new key (``state_path_for``/``streams_path_for`` of its
        ``source``). Incoming streams keep their timestamps (a stream never goes back,
        whatever the key), and, as at a start, every stream must be newer than now less
        ``START_CLOCK_SKEW_S``, so nothing recorded under an earlier use of ``key`` is
        accepted. Nothing changes if a file write raises ``OSError``.
        """
        if not self.signed:
            raise SigningError(f"system {self.system_id}: an unsigned codec cannot take a signing key "
                               f"(start it with one)")
        self.close()  # the old key's timestamp and streams, as a close would leave them
        store = TimestampStore(state_path_for(key, self.system_id, self.component_id))
        timestamp = max(self._mav.signing.timestamp, now_units(), initial_timestamp, store.load() + 1)
        store.save(timestamp, force=True)
        streams = StreamStore(streams_path_for(key, self.system_id, self.component_id))
        for stream, stamp in streams.load().items():
            known = self._mav.signing.stream_timestamps.get(stream, stamp)
            self._mav.signing.stream_timestamps[stream] = max(known, stamp)
        self._store = store
        self._mav.stream_store = streams
        self._mav.signing.secret_key = key.secret
        self._mav.signing.timestamp = timestamp
        self._mav.stream_floor = max(self._mav.stream_floor, now_units() - int(START_CLOCK_SKEW_S * UNITS_PER_S))
        streams.save(self._mav.signing.stream_timestamps, force=True)

    def parse(self, data: bytes) -> list[Message]:
        """All complete, CRC-valid messages in ``data`` (bad ones are counted, not returned)."""
        try:
            messages = self._mav.parse_buffer(data) or []
        except mavlink.MAVError:
            self.bad_messages += 1
            return []
        good = []
        for message in messages:
            if message.get_type() == "BAD_DATA":
                if "signature" not in str(getattr(message, "reason", "")):
                    self.bad_messages += 1  # signature rejections are counted in signing_stats
            else:
                good.append(message)
        return good


@dataclass(frozen=True)
class UdpUrl:
    mode: str  # "in" or "out"
    host: str
    port: int

    def __str__(self) -> str:
        return f"udp{self.mode}:{self.host}:{self.port}"


def parse_url(url: str) -> UdpUrl:
    """Parse ``udpin:H:P``, ``udpout:H:P`` or ``udp://H:P`` (= udpout)."""
    text = url.strip()
    if text.startswith("udp://"):
        mode, rest = "out", text[len("udp://"):]
    elif text.startswith("udpin:"):
        mode, rest = "in", text[len("udpin:"):]
    elif text.startswith("udpout:"):
        mode, rest = "out", text[len("udpout:"):]
    else:
        raise ConfigError(f"link URL {url!r}: expected udpin:HOST:PORT, udpout:HOST:PORT or udp://HOST:PORT")
    host, sep, port_text = rest.rpartition(":")
    if not sep or not host:
        raise ConfigError(f"link URL {url!r}: missing HOST:PORT")
    try:
        port = int(port_text)
    except ValueError:
        raise ConfigError(f"link URL {url!r}: port {port_text!r} is not a number") from None
    if not 0 <= port <= 65535 or (mode == "out" and port == 0):
        raise ConfigError(f"link URL {url!r}: port {port} out of range")
    return UdpUrl(mode, host, port)


class UdpEndpoint:
    """A non-blocking UDP socket. ``close()`` is safe to call twice."""

    def __init__(self, url: str | UdpUrl) -> None:
        self.url = parse_url(url) if isinstance(url, str) else url
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, SOCKET_BUFFER_BYTES)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, SOCKET_BUFFER_BYTES)
        try:
            if self.url.mode == "in":
                self.sock.bind((self.url.host, self.url.port))
                self.peer: tuple[str, int] | None = None
            else:
                self.sock.bind(("0.0.0.0" if self.url.host not in ("127.0.0.1", "localhost") else "127.0.0.1", 0))
                self.peer = (socket.gethostbyname(self.url.host), self.url.port)
        except OSError as error:
            self.sock.close()
            raise ConfigError(f"cannot open {self.url}: {error.strerror or error}") from None
        self.sock.setblocking(False)
        self._closed = False

    @property
    def local_port(self) -> int:
        return cast(int, self.sock.getsockname()[1])

    def send(self, data: bytes, address: tuple[str, int] | None = None) -> bool:
        """Send one datagram to ``address`` or the peer; False if there is nobody to send to."""
        target = address or self.peer
        if target is None:
            return False
        try:
            self.sock.sendto(data, target)
        except (BlockingIOError, ConnectionRefusedError):
            return False  # the peer's socket is gone or full: UDP semantics, the link layer copes
        return True

    def recv_all(self) -> list[tuple[bytes, tuple[str, int]]]:
        """Every datagram waiting now (non-blocking)."""
        out: list[tuple[bytes, tuple[str, int]]] = []
        while True:
            try:
                data, address = self.sock.recvfrom(MAX_DATAGRAM_BYTES)
            except (BlockingIOError, InterruptedError):
                return out
            except ConnectionRefusedError:  # ICMP port unreachable from an earlier send
                continue
            out.append((data, address))

    def fileno(self) -> int:
        return self.sock.fileno()

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self.sock.close()

    def __enter__(self) -> "UdpEndpoint":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
