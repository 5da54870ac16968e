"""Signing across restarts: no packet captured before a receiver restarts is accepted after it.

In-process codecs for the rules (persisted stream timestamps, the start-time floor), then
a real agent process killed with SIGKILL and started again, replayed to over real UDP.
"""

from __future__ import annotations

import os
import select
import subprocess
import sys
import time
from pathlib import Path

import pytest

import models.signing as signing
from models.fleet import GCS_COMPONENT_ID, GCS_SYSTEM_ID
from models.mavlink_io import MavCodec, UdpEndpoint, mavlink
from models.signing import START_CLOCK_SKEW_S, SigningError, SigningKey, StreamStore, streams_path_for

ROOT = Path(__file__).resolve().parents[2]
ENV = dict(os.environ, PYTHONPATH=str(ROOT))


@pytest.fixture
def key(tmp_path) -> SigningKey:
    path = tmp_path / "fleet.key"
    SigningKey.generate().save(path)
    return SigningKey.load(path)


def _arm(armed: bool, target: int = 1):
    return mavlink.MAVLink_command_long_message(target, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                                1.0 if armed else 0.0, 0, 0, 0, 0, 0, 0)


def _beat():
    return mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3)


def test_a_clean_restart_rejects_every_captured_packet_and_accepts_new_ones(key):
    sender = MavCodec(GCS_SYSTEM_ID, GCS_COMPONENT_ID, key, link_id=3)
    receiver = MavCodec(1, 1, key, link_id=1)
    captured = [sender.pack(_arm(i % 2 == 0)) for i in range(5)]
    assert all(len(receiver.parse(packet)) == 1 for packet in captured)
    receiver.close()
    receiver.close()  # safe twice

    restarted = MavCodec(1, 1, key, link_id=1)
    assert [m for packet in captured for m in restarted.parse(packet)] == []
    assert restarted.signing_stats.rejected == len(captured) and restarted.signing_stats.accepted == 0
    assert len(restarted.parse(sender.pack(_arm(True)))) == 1  # the genuine sender goes on
    assert len(restarted.parse(MavCodec(GCS_SYSTEM_ID, GCS_COMPONENT_ID, key, link_id=3).pack(_beat()))) == 1  # and restarts
    restarted.close()


def test_a_crash_before_the_timestamps_were_written_still_rejects_them(key, monkeypatch):
    monkeypatch.setattr(signing, "STREAMS_PERSIST_EVERY_S", 1e9)  # only the first acceptance reaches the file
    sender = MavCodec(GCS_SYSTEM_ID, GCS_COMPONENT_ID, key, link_id=3)
    receiver = MavCodec(1, 1, key, link_id=1)
    delivered = [sender.pack(_arm(True)) for _ in range(4)]
    assert all(len(receiver.parse(packet)) == 1 for packet in delivered)
    never_delivered = [MavCodec(GCS_SYSTEM_ID, GCS_COMPONENT_ID, key, link_id=7).pack(_arm(True))]  # a stream it never saw
    persisted = StreamStore(streams_path_for(key, 1, 1)).load()
    last = int.from_bytes(delivered[-1][-12:-6], "little")
    assert persisted and max(persisted.values()) < last  # the file missed the last three: a crash loses them
    del receiver  # crashed: no close()

    time.sleep(START_CLOCK_SKEW_S + 0.3)  # a process restart takes longer than the clock-skew allowance
    restarted = MavCodec(1, 1, key, link_id=1)
    assert [m for packet in delivered + never_delivered for m in restarted.parse(packet)] == []
    stats = restarted.signing_stats
    assert stats.accepted == 0 and stats.replayed == 1 and stats.before_start == 4
    assert len(restarted.parse(sender.pack(_arm(False)))) == 1


def test_receivers_sharing_a_key_file_keep_their_own_stream_files(key):
    sender = MavCodec(GCS_SYSTEM_ID, GCS_COMPONENT_ID, key)
    first, second = MavCodec(1, 1, key, link_id=1), MavCodec(2, 1, key, link_id=2)
    to_first, to_second = sender.pack(_arm(True, 1)), sender.pack(_arm(True, 2))
    assert len(first.parse(to_first)) == 1 and len(second.parse(to_second)) == 1
    first.close()
    second.close()
    paths = {streams_path_for(key, 1, 1), streams_path_for(key, 2, 1)}
    assert len(paths) == 2 and all(path.exists() and path.stat().st_mode & 0o777 == 0o600 for path in paths)
    again_first, again_second = MavCodec(1, 1, key, link_id=1), MavCodec(2, 1, key, link_id=2)
    assert again_first.parse(to_first) == [] and again_second.parse(to_second) == []


def test_a_key_file_open_to_others_is_refused_unless_allowed(tmp_path):
    path = tmp_path / "open.key"
    SigningKey.generate().save(path)
    path.chmod(0o644)
    with pytest.raises(SigningError) as info:
        SigningKey.load(path)
    message = str(info.value)
    assert f"chmod 600 {path}" in message and "0644" in message and "\n" not in message
    assert SigningKey.load(path, allow_open_permissions=True).source == str(path)
    path.chmod(0o600)
    assert SigningKey.load(path).source == str(path)


class _Gcs:
    """A signed GCS socket on an OS-chosen port, as the ground would be."""

    def __init__(self, key: SigningKey) -> None:
        self.endpoint = UdpEndpoint("udpin:127.0.0.1:0")
        self.codec = MavCodec(GCS_SYSTEM_ID, GCS_COMPONENT_ID, key, link_id=9)

    def wait(self, predicate, timeout_s: float = 30.0):
        """The first (message, address) from robot 1 that satisfies ``predicate``, or None."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            select.select([self.endpoint], [], [], 0.1)
            for data, address in self.endpoint.recv_all():
                for message in self.codec.parse(data):
                    if message.get_srcSystem() == 1 and predicate(message):
                        return message, address
        return None

    def collect(self, enough, timeout_s: float = 30.0) -> list:
        """Messages from robot 1 until ``enough(messages)`` holds (or the timeout)."""
        messages: list = []
        self.wait(lambda m: messages.append(m) or enough(messages), timeout_s)
        return messages

    def drain(self) -> None:
        self.endpoint.recv_all()

    def close(self) -> None:
        self.codec.close()
        self.endpoint.close()


def _armed(message) -> bool:
    return message.get_type() == "HEARTBEAT" and bool(message.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)


def _arm_accepted(message) -> bool:
    return (message.get_type() == "COMMAND_ACK" and message.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM
            and message.result == mavlink.MAV_RESULT_ACCEPTED)


def test_an_arm_command_replayed_after_the_agent_is_killed_and_restarted_is_not_executed(key, tmp_path):
    gcs = _Gcs(key)
    command = [sys.executable, "-m", "agent", "--id", "1", "--scenario", "warehouse", "--bridge", "none",
               "--gcs", f"udpout:127.0.0.1:{gcs.endpoint.local_port}", "--key", key.source, "--log", "none",
               "--failsafe", "off"]
    agents = []

    def start() -> tuple[str, int]:
        agents.append(subprocess.Popen(command, cwd=ROOT, env=ENV, stdout=subprocess.DEVNULL,
                                       stderr=open(tmp_path / f"agent-{len(agents)}.log", "w")))
        heard = gcs.wait(lambda m: m.get_type() == "HEARTBEAT", 60.0)
        assert heard is not None, (tmp_path / f"agent-{len(agents) - 1}.log").read_text()
        assert not _armed(heard[0])
        return heard[1]

    try:
        agent = start()
        captured = gcs.codec.pack(_arm(True))
        gcs.endpoint.send(captured, agent)
        assert gcs.wait(_arm_accepted) is not None
        assert gcs.wait(_armed) is not None

        agents[-1].kill()  # SIGKILL: no close, nothing flushed on the way out
        agents[-1].wait(timeout=30)
        gcs.drain()
        agent = start()
        gcs.endpoint.send(captured, agent)
        # the agent beats once a second: three more beats after the replay, all disarmed, and no ACCEPTED ack
        seen = gcs.collect(lambda ms: sum(m.get_type() == "HEARTBEAT" for m in ms) >= 3 or _arm_accepted(ms[-1]))
        assert sum(m.get_type() == "HEARTBEAT" for m in seen) >= 3
        assert not any(_arm_accepted(m) or _armed(m) for m in seen)

        gcs.endpoint.send(gcs.codec.pack(_arm(True)), agent)  # the genuine GCS still commands the restarted agent
        assert gcs.wait(_arm_accepted) is not None
    finally:
        for proc in agents:
            if proc.poll() is None:
                proc.kill()
            proc.wait(timeout=30)
        gcs.close()
