"""Re-send an agent's logged MAVLink telemetry over UDP, so a GCS can watch a past run.

The agent logs every MAVLink message it sent as JSON on ``/mavlink/tx/<NAME>`` (schema
``mavlink.<NAME>``; fields = pymavlink field names plus ``system_id``/``component_id``).
Each one is rebuilt as the pymavlink message of that name and packed again by a
``MavCodec`` for its original (system, component), so the GCS sees each robot under its
own system id with its own sequence numbers; optionally signed with a key file.
Messages from several files are merged on log time; ``rate`` scales log time to wall
time (``max``: no waiting).
"""

from __future__ import annotations

import logging
import math
import re
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Callable

from models.fleet import AGENT_COMPONENT_ID
from models.mavlink_io import MavCodec, UdpEndpoint, mavlink, parse_url
from ground.replay.read import LoggedMessage, Recording, ReplayError, merged_messages

log = logging.getLogger(__name__)

if TYPE_CHECKING:
    from models.signing import SigningKey

TX_PREFIX = "/mavlink/tx/"
_AGENT_LIBRARY = re.compile(r"agent (\d+)\s*$")
# name -> class, after models.mavlink_io registered its extension fields (mission ids)
_CLASSES: dict[str, type] = {cls.msgname: cls for cls in mavlink.mavlink_map.values()}


def parse_rate(text: str) -> float:
    """``1x``, ``10x``, ``2.5`` or ``max`` -> speed-up factor (``math.inf`` for max)."""
    value = text.strip().lower()
    if value in ("max", "inf", "fastest"):
        return math.inf
    try:
        rate = float(value[:-1] if value.endswith("x") else value)
    except ValueError:
        raise ReplayError("--rate", f"{text!r} is not a rate: use 1x, 10x, a number or max") from None
    if not rate > 0 or not math.isfinite(rate):
        raise ReplayError("--rate", f"{text!r}: the rate must be a positive number")
    return rate


def file_sender(rec: Recording) -> tuple[int, int] | None:
    """(system, component) of the agent that wrote ``rec``, from its header ``epuck-fleet agent N``."""
    match = _AGENT_LIBRARY.search(rec.library)
    return (int(match.group(1)), AGENT_COMPONENT_ID) if match else None


def rebuild(message: LoggedMessage, sender: tuple[int, int] | None = None) -> tuple[mavlink.MAVLink_message, int, int]:
    """The pymavlink message a ``/mavlink/tx/<NAME>`` record was logged from, and its (system, component).

    A logged ``system_id`` of 0 (no sender has it: the agent's log hook can run before its codec
    stamps the header) is replaced by ``sender``, the file's own robot.
    """
    name = message.topic[len(TX_PREFIX):] if message.topic.startswith(TX_PREFIX) else message.schema_name.removeprefix("mavlink.")
    cls = _CLASSES.get(name)
    if cls is None:
        raise ReplayError(message.source, f"{message.topic}: no MAVLink message named {name!r} in the common dialect")
    fields = message.json()
    if not isinstance(fields, dict):
        raise ReplayError(message.source, f"{message.topic} at {message.log_time_s:.3f} s: expected a JSON object")
    try:
        system_id = int(fields["system_id"])
        component_id = int(fields["component_id"])
    except (KeyError, TypeError, ValueError):
        raise ReplayError(message.source, f"{message.topic} at {message.log_time_s:.3f} s: no system_id/component_id") from None
    if system_id == 0:
        if sender is None:
            raise ReplayError(message.source, f"{message.topic} at {message.log_time_s:.3f} s: logged system id 0 and "
                                              "the file does not say which robot wrote it")
        system_id, component_id = sender
    kwargs = {}
    for fname, ftype, length in zip(cls.fieldnames, cls.fieldtypes, cls.array_lengths):
        value = fields.get(fname, 0)
        if ftype == "char":
            value = (value or "").encode("utf-8") if isinstance(value, str) else bytes(value or b"")
        elif value is None:  # non-finite floats are logged as null
            value = [math.nan] * length if length else math.nan
        elif length and isinstance(value, str):  # a uint8_t[] the sender filled with bytes is logged as text
            value = list(value.encode("utf-8").ljust(length, b"\0")[:length])
        elif length and isinstance(value, list):
            value = [math.nan if v is None else v for v in value]
        kwargs[fname] = value
    try:
        built = cls(**kwargs)
    except (TypeError, ValueError) as error:
        raise ReplayError(message.source, f"{message.topic} at {message.log_time_s:.3f} s: cannot rebuild: {error}") from None
    return built, system_id, component_id


@dataclass
class StreamResult:
    sent: int = 0
    by_system: dict[int, int] = field(default_factory=dict)
    log_span_s: float = 0.0
    wall_s: float = 0.0
    signed: bool = False


def stream_telemetry(recordings: list[Recording], to_url: str, rate: float, key: "SigningKey | None" = None,
                     progress: bool = True, sleep: Callable[[float], None] = time.sleep) -> StreamResult:
    """Send every logged ``tx`` message to ``to_url`` (``udpout:HOST:PORT``) in log-time order."""
    url = parse_url(to_url)
    if url.mode != "out":
        raise ReplayError(to_url, "stream sends to a listening GCS: use --to udpout:HOST:PORT (or udp://HOST:PORT)")
    messages = merged_messages(recordings, TX_PREFIX)
    if not messages:
        names = ", ".join(str(r.path) for r in recordings)
        raise ReplayError(names, f"no logged MAVLink telemetry (no {TX_PREFIX}* topics): stream needs an agent's MCAP log")
    senders = {str(r.path): file_sender(r) for r in recordings}
    packets = [rebuild(m, senders[m.source]) for m in messages]  # fail before sending anything
    codecs: dict[tuple[int, int], MavCodec] = {}
    result = StreamResult(signed=key is not None)
    t0_ns = messages[0].log_time_ns
    result.log_span_s = (messages[-1].log_time_ns - t0_ns) * 1e-9
    from tqdm import tqdm

    with UdpEndpoint(url) as endpoint:
        bar = tqdm(total=len(packets), unit="msg", desc=f"stream to {url.host}:{url.port}", disable=not progress,
                   file=sys.stderr)
        started = time.monotonic()
        try:
            for logged, (message, system_id, component_id) in zip(messages, packets):
                if math.isfinite(rate):
                    wait_s = (logged.log_time_ns - t0_ns) * 1e-9 / rate - (time.monotonic() - started)
                    if wait_s > 0:
                        sleep(wait_s)
                codec = codecs.get((system_id, component_id))
                if codec is None:
                    # link id = system id, as the agents sign (models.signing keeps one timestamp per link)
                    codec = codecs[(system_id, component_id)] = MavCodec(system_id, component_id, key=key,
                                                                         link_id=system_id)
                endpoint.send(codec.pack(message))
                result.sent += 1
                result.by_system[system_id] = result.by_system.get(system_id, 0) + 1
                bar.update()
        finally:
            bar.close()
            for codec in codecs.values():
                codec.close()
        result.wall_s = time.monotonic() - started
    return result


def load_key(path: str | Path | None, allow_open: bool = False) -> "SigningKey | None":
    """The key to sign with (one open to group or others only with ``allow_open``), or None with a warning."""
    if not path:
        log.warning("no --key: the telemetry is re-sent UNSIGNED; a GCS that requires signing will drop it")
        return None
    from models.signing import SigningKey

    return SigningKey.load(Path(path), allow_open_permissions=allow_open)
