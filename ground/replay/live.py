"""``replay live``: play recordings to Foxglove over its websocket protocol, on 127.0.0.1 only.

Optional: needs ``foxglove-sdk`` (``pip install foxglove-sdk`` or the ``foxglove`` extra),
imported here only. Every recorded channel is advertised with its own schema (name,
encoding and body as recorded: Foxglove knows ``foxglove.PoseInFrame``, ``SceneUpdate``,
``CompressedImage``, ``Log`` by name) and its messages are sent with their log times,
paced by ``--rate``. A topic that several files share (``/robot/pose`` of two agents)
gets the file's stem in front, so each robot keeps its own channel.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from typing import Callable

from ground.replay.read import Recording, ReplayError, merged_messages
from ground.replay.stream import parse_rate

log = logging.getLogger(__name__)

HOST = "127.0.0.1"  # never exposed beyond this machine
SUBSCRIBE_GRACE_S = 0.5


def _foxglove():
    try:
        import foxglove
    except ImportError:
        raise ReplayError("replay live", "needs the optional package foxglove-sdk: pip install 'foxglove-sdk>=0.30,<0.31'") \
            from None
    return foxglove


def live_topics(recordings: list[Recording]) -> dict[tuple[str, str], str]:
    """(file, recorded topic) -> the topic served; shared topics get ``/<file stem>`` in front."""
    owners: dict[str, set[str]] = {}
    for rec in recordings:
        for channel in rec.channels.values():
            owners.setdefault(channel.topic, set()).add(str(rec.path))
    return {(str(rec.path), c.topic): (c.topic if len(owners[c.topic]) == 1 else f"/{rec.path.stem}{c.topic}")
            for rec in recordings for c in rec.channels.values()}


def serve(recordings: list[Recording], port: int = 8765, rate: str = "1x", wait_for_client: bool = False,
          loop: bool = False, exit_at_end: bool = False, on_ready: Callable[[int], None] | None = None,
          stop: threading.Event | None = None) -> int:
    """Play the recordings to Foxglove (again and again with ``loop``), then keep serving until ``stop`` is set
    or Ctrl-C (or return at once with ``exit_at_end``); returns 0."""
    foxglove = _foxglove()
    speed = parse_rate(rate)
    context = foxglove.Context()
    served = live_topics(recordings)
    channels = {}
    for rec in recordings:
        for c in rec.channels.values():
            schema = foxglove.Schema(name=c.schema_name, encoding=c.schema_encoding, data=c.schema_data) \
                if c.schema_name else None
            channels[(str(rec.path), c.topic)] = foxglove.Channel(served[(str(rec.path), c.topic)], schema=schema,
                                                                  message_encoding=c.message_encoding, context=context)
    subscribed = threading.Event()

    class Listener(foxglove.ServerListener):
        def on_subscribe(self, client, channel) -> None:  # noqa: D102 - the SDK's callback
            subscribed.set()

    try:
        server = foxglove.start_server(name="epuck-fleet replay", host=HOST, port=port, context=context,
                                       server_listener=Listener())
    except Exception as error:  # the SDK raises its own (Rust-side) error types; say which port and why
        raise ReplayError(f"ws://{HOST}:{port}", f"cannot start the Foxglove server: {error}") from None
    stop = stop or threading.Event()
    messages = merged_messages(recordings)
    print(f"Foxglove websocket server on ws://{HOST}:{server.port}: {len(channels)} channels, {len(messages)} messages "
          f"at {rate}; open Foxglove -> Open connection -> Foxglove WebSocket -> ws://{HOST}:{server.port}")
    try:
        if on_ready:
            on_ready(server.port)
        if wait_for_client:
            log.info("waiting for a client to subscribe (Ctrl-C to stop)")
            while not subscribed.wait(0.1):
                if stop.is_set():
                    return 0
            stop.wait(SUBSCRIBE_GRACE_S)  # a viewer subscribes to its panels' topics one after another
        while messages and not stop.is_set():
            t0_ns = messages[0].log_time_ns
            started = time.monotonic()
            for m in messages:
                if stop.is_set():
                    break
                if math.isfinite(speed):
                    wait_s = (m.log_time_ns - t0_ns) * 1e-9 / speed - (time.monotonic() - started)
                    if wait_s > 0 and stop.wait(wait_s):
                        break
                channels[(m.source, m.topic)].log(m.data, log_time=m.log_time_ns)
            if not loop:
                break
        log.info("played %d messages%s", len(messages), "" if exit_at_end else "; serving the last state until Ctrl-C")
        while not exit_at_end and not stop.wait(0.2):
            pass
    finally:
        server.stop()
    return 0
