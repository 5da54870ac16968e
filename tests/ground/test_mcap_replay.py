"""``python -m ground replay``: info counts, stream order over real UDP, salvage, plot and video.

Real files only: the twin's ground truth from ``python -m twin run`` and agent logs built
with the agent's own ``AgentLog`` from real pymavlink messages.
"""

from __future__ import annotations

import json
import math
import os
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
from PIL import Image

from agent.telemetry_log import AgentLog
from ground.__main__ import main as ground_main
from ground.replay.cli import info_dict
from ground.replay.read import read_recording
from ground.replay.stream import stream_telemetry
from models.mavlink_io import MavCodec, MissionCurrent, mavlink
from models.signing import SigningKey

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def truth(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("truth")
    subprocess.run([sys.executable, "-m", "twin", "run", "--scenario", "greenhouse", "--sim-duration-s", "20", "--out", str(out)],
                   cwd=ROOT, check=True, capture_output=True, env=dict(os.environ, PYTHONPATH=str(ROOT)), timeout=120)
    return out / "truth.mcap"


def _write_agent_log(path: Path, robot_id: int, offset_s: float, seconds: float = 2.0, log_before_pack: bool = False):
    """An agent log with real packed messages; returns (expected wire bytes of every tx in order, counts per topic).

    ``log_before_pack`` logs each message as the agent's vehicle does, before its codec stamps the
    header: the logged ``system_id`` is then 0 and the replay takes the robot from the file's header.
    """
    codec = MavCodec(robot_id, 1)
    wire: list[tuple[int, bytes]] = []  # (log time ns, packed bytes) of every tx message
    counts: dict[str, int] = {}
    log = AgentLog(path, robot_id, camera_every_s=0.5)
    jpeg = cv2.imencode(".jpg", np.full((39, 52, 3), 40 * robot_id, np.uint8))[1].tobytes()

    def tx(message) -> None:
        if log_before_pack:
            log.mavlink("tx", message)
        wire.append((log.now_ns, codec.pack(message)))
        if not log_before_pack:
            log.mavlink("tx", message)
        counts[f"/mavlink/tx/{message.get_type()}"] = counts.get(f"/mavlink/tx/{message.get_type()}", 0) + 1

    for k in range(int(seconds * 10)):
        t = offset_s + k * 0.1
        log.now_ns = int(round(t * 1e9))
        x, y = 0.1 + 0.02 * k, 0.1 + 0.01 * robot_id
        tx(mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GROUND_ROVER, mavlink.MAV_AUTOPILOT_GENERIC, 0, k, 4, 3))
        tx(mavlink.MAVLink_local_position_ned_message(int(t * 1000), y, x, 0.0, 0.0, 0.2, 0.0))
        tx(mavlink.MAVLink_attitude_message(int(t * 1000), 0.0, 0.0, 1.2, 0.0, 0.0, -0.1))
        tx(mavlink.MAVLink_sys_status_message(3, 3, 3, 0, 3900, -1, 90 - k, 0, 0, 0, 0, 0, 0))
        if k == 0:
            tx(mavlink.MAVLink_autopilot_version_message(4 | 8192 | 256, 0, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0,
                                                         robot_id))
        tx(mavlink.MAVLink_battery_status_message(0, 0, 0, 30, [3900] + [65535] * 9, -1, -1, -1, 90 - k, 0, 0,
                                                  [0] * 4, 0, 0))
        if k % 5 == 0:
            tx(mavlink.MAVLink_statustext_message(6, f"robot {robot_id} step {k}".encode().ljust(50, b"\0"), 0, 0))
            tx(MissionCurrent(k // 5, 0, 0, 0, 0, 0, 0, mission_id=1000 + k))
            rx = mavlink.MAVLink_command_long_message(robot_id, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
            rx.pack(mavlink.MAVLink(None, srcSystem=255, srcComponent=190))
            log.mavlink("rx", rx)
            counts["/mavlink/rx/COMMAND_LONG"] = counts.get("/mavlink/rx/COMMAND_LONG", 0) + 1
        log.pose(x, y, 0.3)
        log.plan([(x + 0.1, y)], [(x + 0.05, y + 0.03)])
        log.camera(jpeg, t)
        counts["/robot/pose"] = counts.get("/robot/pose", 0) + 1
        counts["/robot/plan"] = counts.get("/robot/plan", 0) + 1
    counts["/robot/camera"] = math.ceil(seconds / 0.5 - 1e-9)
    log.close()
    return wire, counts


@pytest.fixture(scope="module")
def agents(tmp_path_factory):
    out = tmp_path_factory.mktemp("agents")
    files = {rid: out / f"agent-{rid}.mcap" for rid in (3, 4)}
    written = {rid: _write_agent_log(path, rid, offset_s=0.05 * (rid - 3), log_before_pack=rid == 4)
               for rid, path in files.items()}
    return files, written


def _fields(message) -> dict:
    d = message.to_dict()
    d.pop("mavpackettype")
    return d


def _receive(sock: socket.socket, expected: int, key: SigningKey | None = None, timeout_s: float = 10.0):
    codec = MavCodec(255, 190, key=key)
    got = []
    deadline = time.monotonic() + timeout_s
    sock.settimeout(0.2)
    while len(got) < expected and time.monotonic() < deadline:
        try:
            data = sock.recv(65535)
        except socket.timeout:
            continue
        got.extend(codec.parse(data))
    return got, codec


@pytest.fixture()
def gcs():
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 * 1024 * 1024)
    sock.bind(("127.0.0.1", 0))
    yield sock
    sock.close()


def test_info_counts_what_was_written(agents, truth, capsys):
    files, written = agents
    info = info_dict(read_recording(files[3]))
    assert info["complete"] and info["damage"] is None
    assert {c["topic"]: c["messages"] for c in info["channels"]} == written[3][1]
    assert info["messages"] == sum(written[3][1].values())
    assert info["duration_s"] == pytest.approx(1.9)
    assert "mavlink.HEARTBEAT" in info["schemas"] and "foxglove.CompressedImage" in info["schemas"]
    assert info["chunks"] >= 1 and "zstd" in info["compression"]
    rate = next(c["rate_hz"] for c in info["channels"] if c["topic"] == "/mavlink/tx/HEARTBEAT")
    assert rate == pytest.approx(10.0)

    # the twin's file: the same counts as mcap's own indexed summary
    from mcap.reader import make_reader

    with open(truth, "rb") as f:
        summary = make_reader(f).get_summary()
    by_topic = {summary.channels[cid].topic: n for cid, n in summary.statistics.channel_message_counts.items()}
    assert ground_main(["replay", "info", "--json", "-", str(truth)]) == 0
    [info] = json.loads(capsys.readouterr().out)
    assert {c["topic"]: c["messages"] for c in info["channels"]} == by_topic
    assert info["chunks"] == summary.statistics.chunk_count
    assert info["metadata"]["scenario"]["name"] == "greenhouse"
    assert ground_main(["replay", "info", str(truth)]) == 0
    text = capsys.readouterr().out
    assert "intact" in text and "/truth/pose/robot/1" in text and "foxglove.PoseInFrame" in text


def test_stream_delivers_the_same_messages_in_order(agents, gcs):
    files, written = agents
    expected = sorted([w for rid in (3, 4) for w in written[rid][0]], key=lambda w: w[0])  # stable: file order on ties
    reference = MavCodec(255, 190)
    want = [m for _, data in expected for m in reference.parse(data)]
    assert len(want) == len(expected)
    port = gcs.getsockname()[1]
    recordings = [read_recording(files[3]), read_recording(files[4])]
    got: list = []
    receiver = threading.Thread(target=lambda: got.extend(_receive(gcs, len(want))[0]))
    receiver.start()
    result = stream_telemetry(recordings, f"udpout:127.0.0.1:{port}", math.inf, progress=False)
    receiver.join()
    assert result.sent == len(want) and result.by_system == {3: len(written[3][0]), 4: len(written[4][0])}
    assert [(m.get_type(), m.get_srcSystem(), m.get_srcComponent(), m.get_seq()) for m in got] == \
           [(m.get_type(), m.get_srcSystem(), m.get_srcComponent(), m.get_seq()) for m in want]
    assert [_fields(m) for m in got] == [_fields(m) for m in want]
    assert "COMMAND_LONG" not in {m.get_type() for m in got}  # received messages are not re-sent
    assert any(m.get_type() == "MISSION_CURRENT" and m.mission_id == 1000 for m in got)


def test_stream_signed_at_10x_through_the_cli(agents, gcs, tmp_path, capsys):
    files, written = agents
    key = SigningKey.generate()
    key.save(tmp_path / "fleet.key")
    n = len(written[3][0])
    got: list = []
    receiver = threading.Thread(target=lambda: got.extend(_receive(gcs, n, key=SigningKey.load(tmp_path / "fleet.key"))[0]))
    receiver.start()
    port = gcs.getsockname()[1]
    started = time.monotonic()
    code = ground_main(["replay", "stream", str(files[3]), "--to", f"udpout:127.0.0.1:{port}", "--rate", "10x",
                        "--key", str(tmp_path / "fleet.key"), "--quiet"])
    elapsed_s = time.monotonic() - started
    receiver.join()
    assert code == 0
    assert len(got) == n and all(m.get_signed() for m in got)
    assert elapsed_s >= 1.9 / 10  # paced: 1.9 s of log at 10x
    assert f"sent {n} MAVLink messages" in capsys.readouterr().out


def test_truncated_file_is_salvaged(truth, tmp_path, capsys):
    from mcap.exceptions import McapError
    from mcap.reader import make_reader

    full = read_recording(truth)
    data = truth.read_bytes()
    cut = tmp_path / "crashed.mcap"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    with open(cut, "rb") as f, pytest.raises(McapError):
        list(make_reader(f).iter_messages())  # the indexed reader refuses it
    rec = read_recording(cut)
    assert not rec.complete and rec.damage
    assert 0 < len(rec.messages) < len(full.messages)
    key = lambda m: (m.log_time_ns, m.topic, m.data)  # noqa: E731
    assert [key(m) for m in rec.messages] == [key(m) for m in full.messages[: len(rec.messages)]]
    assert ground_main(["replay", "info", str(cut)]) == 0
    captured = capsys.readouterr()
    assert f"{len(rec.messages)} messages recovered from {rec.chunk_count} chunks" in captured.out
    assert f"salvaged {len(rec.messages)} messages" in captured.err
    out = tmp_path / "crashed.png"
    assert ground_main(["replay", "plot", str(cut), "--out", str(out)]) == 0
    assert Image.open(out).format == "PNG"


def test_plot_merges_truth_and_agents(truth, agents, tmp_path):
    files, _ = agents
    out = tmp_path / "run.png"
    assert ground_main(["replay", "plot", str(truth), str(files[3]), str(files[4]), "--out", str(out)]) == 0
    image = Image.open(out)
    assert image.format == "PNG" and image.size[0] > 600 and image.size[1] > 400
    assert len(np.unique(np.asarray(image.convert("RGB")).reshape(-1, 3), axis=0)) > 20  # not a blank canvas


def test_video_gif_with_camera_and_mp4(truth, agents, tmp_path):
    files, _ = agents
    gif = tmp_path / "run.gif"
    assert ground_main(["replay", "video", str(files[3]), str(files[4]), "--scenario", "greenhouse", "--camera",
                        "--fps", "5", "--speed", "1", "--size-px", "240", "--out", str(gif), "--quiet"]) == 0
    image = Image.open(gif)
    assert image.format == "GIF" and image.n_frames == 1 + math.ceil(1.95 * 5) and image.size[1] == 240
    assert image.size[0] > image.size[1]  # the camera column beside the map
    mp4 = tmp_path / "run.mp4"
    assert ground_main(["replay", "video", str(truth), "--fps", "2", "--speed", "10", "--size-px", "200",
                        "--out", str(mp4), "--quiet"]) == 0
    capture = cv2.VideoCapture(str(mp4))
    assert capture.get(cv2.CAP_PROP_FRAME_COUNT) == 5
    capture.release()


def test_errors_name_the_file_and_exit_non_zero(truth, tmp_path, capsys):
    missing = tmp_path / "nope.mcap"
    assert ground_main(["replay", "info", str(missing)]) == 2
    assert str(missing) in capsys.readouterr().err
    text = tmp_path / "notes.mcap"
    text.write_text("hello")
    assert ground_main(["replay", "plot", str(text)]) == 2
    assert "not an MCAP file" in capsys.readouterr().err
    assert ground_main(["replay", "stream", str(truth), "--to", "udpout:127.0.0.1:9", "--rate", "max", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert str(truth) in err and "no logged MAVLink telemetry" in err and "UNSIGNED" in err
    assert ground_main(["replay", "stream", str(truth), "--rate", "fast"]) == 2
    assert "--rate" in capsys.readouterr().err


def _ws_frame(sock: socket.socket, buffer: bytearray) -> tuple[int, bytes]:
    """One websocket frame from the server (unmasked): (opcode, payload); ``buffer`` holds bytes read ahead."""
    def exact(n: int) -> bytes:
        while len(buffer) < n:
            chunk = sock.recv(65536)
            assert chunk, "server closed the websocket"
            buffer.extend(chunk)
        data = bytes(buffer[:n])
        del buffer[:n]
        return data

    head = exact(2)
    length = head[1] & 0x7F
    if length == 126:
        length = int.from_bytes(exact(2), "big")
    elif length == 127:
        length = int.from_bytes(exact(8), "big")
    return head[0] & 0x0F, exact(length)


def _ws_send_text(sock: socket.socket, text: str) -> None:
    payload, mask = text.encode(), os.urandom(4)
    header = bytes([0x81, 0x80 | 126]) + len(payload).to_bytes(2, "big") if len(payload) >= 126 else bytes([0x81, 0x80 | len(payload)])
    sock.sendall(header + mask + bytes(b ^ mask[i % 4] for i, b in enumerate(payload)))


def test_live_foxglove_view_on_localhost(agents):
    pytest.importorskip("foxglove", reason="optional: pip install foxglove-sdk")
    import base64

    from ground.replay.live import serve

    files, written = agents
    ready, stop = threading.Event(), threading.Event()
    port: list[int] = []
    server = threading.Thread(target=serve, args=([read_recording(files[3]), read_recording(files[4])],),
                              kwargs={"port": 0, "rate": "max", "wait_for_client": True, "stop": stop,
                                      "on_ready": lambda p: (port.append(p), ready.set())})
    server.start()
    try:
        assert ready.wait(10)
        sock = socket.create_connection(("127.0.0.1", port[0]), timeout=10)
        key = base64.b64encode(os.urandom(16)).decode()
        sock.sendall((f"GET / HTTP/1.1\r\nHost: 127.0.0.1:{port[0]}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
                      f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n"
                      "Sec-WebSocket-Protocol: foxglove.sdk.v1\r\n\r\n").encode())
        response = b""
        while b"\r\n\r\n" not in response:
            response += sock.recv(4096)
        assert b" 101 " in response.split(b"\r\n")[0]
        buffer = bytearray(response.split(b"\r\n\r\n", 1)[1])
        advertised = {}
        while "/agent-3/robot/pose" not in advertised or "/agent-4/robot/camera" not in advertised:
            opcode, payload = _ws_frame(sock, buffer)
            if opcode == 1:
                message = json.loads(payload)
                if message.get("op") == "advertise":
                    advertised.update({c["topic"]: c for c in message["channels"]})
        assert advertised["/agent-3/robot/pose"]["schemaName"] == "foxglove.PoseInFrame"
        assert advertised["/agent-4/robot/camera"]["schemaName"] == "foxglove.CompressedImage"
        assert advertised["/agent-3/mavlink/tx/HEARTBEAT"]["encoding"] == "json"
        pose = advertised["/agent-3/robot/pose"]["id"]
        _ws_send_text(sock, json.dumps({"op": "subscribe", "subscriptions": [{"id": 7, "channelId": pose}]}))
        poses = []
        while len(poses) < written[3][1]["/robot/pose"]:
            opcode, payload = _ws_frame(sock, buffer)
            if opcode == 2 and payload[0] == 1:  # MessageData: op, subscription id u32, log time u64, payload
                assert int.from_bytes(payload[1:5], "little") == 7
                poses.append(json.loads(payload[13:]))
        assert poses[0]["pose"]["position"]["x"] == pytest.approx(0.1)
        sock.close()
    finally:
        stop.set()
        server.join(10)
