"""Signing, the link-loss failsafe and a fuzzed receive path, on the agent's vehicle endpoint."""

from __future__ import annotations

import random
import struct
import time

import pytest

from agent.vehicle import FailsafeConfig
from ground.station.fleet_link import ParamRefused
from models.fleet import AgentMode, GCS_COMPONENT_ID, GCS_SYSTEM_ID
from models.mavlink_io import MavCodec, UdpEndpoint, mavlink
from models.signing import SigningKey
from pymavlink.generator.mavcrc import x25crc


def _arm(armed: bool):
    return mavlink.MAVLink_command_long_message(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                                1.0 if armed else 0.0, 0, 0, 0, 0, 0, 0)


def _wait(predicate, timeout_s: float = 3.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.02)
    return predicate()


def _raw_sender(agent):
    """A socket talking to the agent directly, as an attacker on the network would."""
    endpoint = UdpEndpoint("udpin:127.0.0.1:0")
    probe = MavCodec(GCS_SYSTEM_ID, GCS_COMPONENT_ID)
    agent.vehicle.endpoint.send(b"", ("127.0.0.1", endpoint.local_port))  # learn where the agent is
    time.sleep(0.05)
    peer = ("127.0.0.1", agent.vehicle.endpoint.local_port)
    return endpoint, probe, peer


def _recrc(packet: bytearray, crc_extra: int) -> bytes:
    """Fix the CRC of a tampered MAVLink 2 packet (signature block left as it was)."""
    length = packet[1]
    header_and_payload = packet[1:10 + length]
    crc = x25crc(bytes(header_and_payload) + bytes([crc_extra])).crc
    packet[10 + length:12 + length] = struct.pack("<H", crc)
    return bytes(packet)


def test_unsigned_replayed_and_tampered_commands_are_ignored(fleet, key):
    ground, start = fleet
    agent = start(1)
    ground.wait_for_robots([1], 5)
    endpoint, unsigned, peer = _raw_sender(agent)
    signed = MavCodec(GCS_SYSTEM_ID, GCS_COMPONENT_ID, key, link_id=9)
    try:
        endpoint.send(unsigned.pack(_arm(True)), peer)
        time.sleep(0.3)
        assert not agent.vehicle.state.armed
        assert agent.vehicle.codec.signing_stats.unsigned_rejected >= 1

        arm_packet = signed.pack(_arm(True))
        endpoint.send(arm_packet, peer)
        assert _wait(lambda: agent.vehicle.state.armed)
        endpoint.send(signed.pack(_arm(False)), peer)
        assert _wait(lambda: not agent.vehicle.state.armed)
        endpoint.send(arm_packet, peer)  # replayed
        time.sleep(0.3)
        assert not agent.vehicle.state.armed
        assert agent.vehicle.codec.signing_stats.replayed >= 1

        tampered = bytearray(signed.pack(_arm(False)))
        tampered[10:14] = struct.pack("<f", 1.0)  # param1: disarm -> arm, CRC fixed, signature left alone
        endpoint.send(_recrc(tampered, mavlink.MAVLink_command_long_message.crc_extra), peer)
        time.sleep(0.3)
        assert not agent.vehicle.state.armed
        assert agent.vehicle.codec.signing_stats.bad_signature >= 1
        assert _wait(lambda: any("signing:" in text for _, _, text in ground.status(1).statustexts), 7.0)
    finally:
        endpoint.close()


def test_a_forged_far_future_timestamp_does_not_block_the_genuine_stream(fleet, key):
    ground, start = fleet
    agent = start(1)
    ground.wait_for_robots([1], 5)
    endpoint, _, peer = _raw_sender(agent)
    genuine = MavCodec(GCS_SYSTEM_ID, GCS_COMPONENT_ID, key, link_id=5)
    try:
        endpoint.send(genuine.pack(_arm(False)), peer)
        forged = bytearray(genuine.pack(_arm(True)))
        far_future = struct.pack("<Q", 2**47)[:6]
        forged[-12:-6] = far_future  # timestamp years ahead, signature now wrong
        endpoint.send(bytes(forged), peer)
        time.sleep(0.2)
        assert not agent.vehicle.state.armed
        endpoint.send(genuine.pack(_arm(True)), peer)  # the genuine stream goes on
        assert _wait(lambda: agent.vehicle.state.armed)
    finally:
        endpoint.close()


def test_signing_on_both_sides_and_a_wrong_key_is_rejected(fleet):
    ground, start = fleet
    start(3, key=SigningKey.generate())  # a robot with another key
    time.sleep(1.5)
    assert 3 not in ground.robots
    assert ground.codec.signing_stats.bad_signature >= 1


def test_the_key_never_appears_in_text(fleet, key, tmp_path, capsys):
    ground, start = fleet
    agent = start(1)
    ground.wait_for_robots([1], 5)
    secret_hex = key.secret.hex()
    texts = [repr(key), str(key), str(agent.vehicle.codec.signing_stats)]
    texts += [text for _, _, text in ground.status(1).statustexts]
    texts += [text for _, text in ground.events]
    from models.signing import SigningError

    bad = tmp_path / "bad.key"
    bad.write_text(secret_hex[:-2] + "zz\n")
    with pytest.raises(SigningError) as info:
        SigningKey.load(bad)
    texts.append(str(info.value))
    assert all(secret_hex not in text and secret_hex[:16] not in text for text in texts)
    assert (tmp_path / "fleet.key").stat().st_mode & 0o777 == 0o600


def test_the_signing_timestamp_survives_a_restart(key):
    from models.signing import now_units

    first = MavCodec(1, 1, key)
    packet = first.pack(_arm(True))
    stamp = int.from_bytes(packet[-12:-6], "little")
    first._mav.signing.timestamp = now_units() + 10_000_000  # pretend we signed far ahead of the clock
    first.pack(_arm(True))
    first.close()
    second = MavCodec(1, 1, key)
    later = int.from_bytes(second.pack(_arm(True))[-12:-6], "little")
    assert later > now_units() + 9_000_000 > stamp


def test_failsafe_fires_at_the_timeout_not_at_half_and_clears(fleet):
    ground, start = fleet
    agent = start(1, failsafe=FailsafeConfig(enabled=True, timeout_s=1.0, action="hold"))
    ground.wait_for_robots([1], 5)
    assert _wait(lambda: agent.vehicle.gcs_seen)
    ground.arm(1)
    ground.pause_heartbeats(True)
    time.sleep(0.5)  # the ground's last beat was up to 1 s earlier: time the silence from the agent's own record
    silent_since = agent.vehicle._gcs_heartbeat_s
    deadline = silent_since + 0.9  # never before the timeout (1 s); a loaded machine can only make it later
    while time.monotonic() < deadline:
        assert not agent.vehicle.failsafe_active
        time.sleep(0.02)
    assert _wait(lambda: agent.vehicle.failsafe_active, 10.0)  # generous: CI machines are shared
    assert time.monotonic() - silent_since >= 1.0
    assert agent.vehicle.state.mode == AgentMode.FAILSAFE_HOLD
    assert _wait(lambda: any(t.startswith("failsafe: no ground heartbeat") for _, _, t in ground.status(1).statustexts))
    said = next(t for _, _, t in ground.status(1).statustexts if t.startswith("failsafe: no ground heartbeat"))
    silent_s = float(said.split(" for ", 1)[1].split(" s", 1)[0])  # the silence the agent measured when it acted
    assert 1.0 <= silent_s < 6.0, said  # at its timeout, not half of it; the upper bound only catches a stuck check
    ground.pause_heartbeats(False)
    assert _wait(lambda: not agent.vehicle.failsafe_active, 3.0)
    assert agent.vehicle.state.mode == AgentMode.READY
    texts = [text for _, _, text in ground.status(1).statustexts]
    assert any(t.startswith("failsafe: no ground heartbeat") for t in texts)
    assert _wait(lambda: any(t.startswith("failsafe cleared") for _, _, t in ground.status(1).statustexts))


def test_a_disabled_failsafe_does_nothing(fleet):
    ground, start = fleet
    agent = start(1, failsafe=FailsafeConfig(enabled=False, timeout_s=0.5))
    ground.wait_for_robots([1], 5)
    ground.arm(1)
    ground.pause_heartbeats(True)
    time.sleep(2.0)
    assert not agent.vehicle.failsafe_active and agent.vehicle.state.mode == AgentMode.READY
    assert not any("failsafe" in t for _, _, t in ground.status(1).statustexts)


def test_the_failsafe_parameters_change_it_at_run_time(fleet):
    """FS_GCS_ENABLE / FS_TIMEOUT / FS_ACTION set over the parameter protocol take effect at once, as a GCS's
    parameter page would set them; a value out of range is refused with the reason."""
    ground, start = fleet
    agent = start(1, failsafe=FailsafeConfig(enabled=False))
    ground.wait_for_robots([1], 5)
    ground.arm(1)
    assert ground.set_param(1, "FS_TIMEOUT", 1.0) == 1.0
    assert ground.set_param(1, "FS_ACTION", 2) == 2.0  # hold
    with pytest.raises(ParamRefused) as refused:
        ground.set_param(1, "FS_TIMEOUT", 600.0)
    assert refused.value.kept == 1.0 and "FS_TIMEOUT" in refused.value.reason and "60" in refused.value.reason
    ground.pause_heartbeats(True)
    time.sleep(2.0)
    assert not agent.vehicle.failsafe_active  # still off
    paused_at = agent.vehicle._gcs_heartbeat_s
    ground.pause_heartbeats(False)
    assert _wait(lambda: agent.vehicle._gcs_heartbeat_s != paused_at, 10.0)  # the ground's beats are back
    assert ground.set_param(1, "FS_GCS_ENABLE", 1) == 1.0
    assert ground.get_param(1, "FS_GCS_ENABLE") == 1.0
    ground.pause_heartbeats(True)
    assert _wait(lambda: agent.vehicle.failsafe_active, 3.0)
    assert agent.vehicle.state.mode == AgentMode.FAILSAFE_HOLD
    ground.pause_heartbeats(False)
    assert _wait(lambda: not agent.vehicle.failsafe_active, 3.0)


def test_100k_random_and_mutated_frames_raise_nothing(fleet, key):
    ground, start = fleet
    agent = start(1)
    agent.running.clear()
    time.sleep(0.05)
    rng = random.Random(1234)
    genuine = MavCodec(GCS_SYSTEM_ID, GCS_COMPONENT_ID, key)
    templates = [genuine.pack(m) for m in (
        _arm(True), mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3),
        mavlink.MAVLink_mission_count_message(1, 1, 3, 0),
        mavlink.MAVLink_mission_item_int_message(1, 1, 0, 1, 16, 0, 1, 0, 0, 0, 0, 3000, 3000, 0, 0),
        mavlink.MAVLink_statustext_message(4, b"x" * 50, 0, 0),
    )]
    vehicle = agent.vehicle
    for template in templates:  # each genuine packet once: accepted; from now on every copy is stale or forged
        vehicle.feed(template)
    accepted = vehicle.codec.signing_stats.accepted
    before_bad = vehicle.codec.bad_messages + vehicle.codec.signing_stats.rejected
    for i in range(100_000):
        if i % 2:
            frame = bytes(rng.getrandbits(8) for _ in range(rng.randint(1, 80)))
            if i % 4 == 1:
                frame = b"\xfd" + frame  # looks like a MAVLink 2 start
        else:
            frame = bytearray(rng.choice(templates))
            for _ in range(rng.randint(1, 4)):
                frame[rng.randrange(len(frame))] = rng.getrandbits(8)
            frame = bytes(frame)
        vehicle.feed(frame)
    counted = vehicle.codec.bad_messages + vehicle.codec.signing_stats.rejected - before_bad
    assert counted > 40_000
    assert vehicle.codec.signing_stats.accepted == accepted  # no mutated or random frame got through
