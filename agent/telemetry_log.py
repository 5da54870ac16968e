"""The agent's MCAP log: every MAVLink message in and out, pose, plan, camera, state changes.

Channels (JSON with ``jsonschema``; log time = the robot's simulation time):

| topic | schema |
| --- | --- |
| ``/mavlink/rx/<NAME>``, ``/mavlink/tx/<NAME>`` | ``mavlink.<NAME>``: the decoded fields (no signature: it is never logged) |
| ``/robot/pose`` | ``foxglove.PoseInFrame`` |
| ``/robot/plan`` | ``foxglove.SceneUpdate``: the waypoints ahead and the detected obstacle points |
| ``/robot/camera`` | ``foxglove.CompressedImage`` (JPEG), at most ``camera_every_s`` |
| ``/robot/log`` | ``foxglove.Log``: state changes, detections, replans, stops, fallbacks |

Chunks are zstd and small (16 KiB, well under a second of data) so a crash loses little;
``close()`` finishes the file (the agent calls it on SIGINT and SIGTERM).
"""

from __future__ import annotations

import base64
import json
import math
import time
from pathlib import Path

from mcap.writer import CompressionType, Writer

from models import foxglove_schemas as fx
from models.frames import yaw_to_quaternion

CHUNK_SIZE = 16 * 1024
_JSON_TYPES = {"char": "string", "float": "number", "double": "number"}


def _mavlink_schema(message) -> dict:
    properties = {}
    for name, kind in zip(message.fieldnames, message.fieldtypes):
        base = kind.split("[")[0].replace("_t", "")
        json_type = _JSON_TYPES.get(base, "integer")
        length = message.array_lengths[message.fieldnames.index(name)] if hasattr(message, "array_lengths") else 0
        properties[name] = {"type": "array", "items": {"type": json_type}} if length and json_type != "string" else {"type": json_type}
    properties["system_id"] = {"type": "integer"}
    properties["component_id"] = {"type": "integer"}
    return {"title": f"mavlink.{message.get_type()}", "type": "object", "properties": properties}


def _jsonable(value):
    if isinstance(value, bytes):
        return value.decode("utf-8", "replace").rstrip("\0")
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    return value


class AgentLog:
    """``close()`` is safe to call twice."""

    def __init__(self, path: str | Path, robot_id: int, camera_every_s: float = 1.0) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._stream = open(self.path, "wb")
        self._writer = Writer(self._stream, chunk_size=CHUNK_SIZE, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library=f"epuck-fleet agent {robot_id}")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self.camera_every_s = camera_every_s
        self._last_camera_s = -math.inf
        self.now_ns = 0
        self.messages = 0
        self.seconds_spent = 0.0
        self._closed = False

    def _channel(self, topic: str, schema: dict) -> int:
        channel = self._channels.get(topic)
        if channel is None:
            name = schema["title"]
            if name not in self._schemas:
                self._schemas[name] = self._writer.register_schema(name=name, encoding="jsonschema",
                                                                   data=json.dumps(schema).encode())
            channel = self._channels[topic] = self._writer.register_channel(topic=topic, message_encoding="json",
                                                                            schema_id=self._schemas[name])
        return channel

    def _write(self, topic: str, schema: dict, message: dict) -> None:
        if self._closed:
            return
        started = time.perf_counter()
        self._writer.add_message(self._channel(topic, schema), log_time=self.now_ns, publish_time=self.now_ns,
                                 data=json.dumps(message, separators=(",", ":")).encode())
        self.messages += 1
        self.seconds_spent += time.perf_counter() - started

    def mavlink(self, direction: str, message) -> None:
        name = message.get_type()
        topic = f"/mavlink/{direction}/{name}"
        if topic not in self._channels:
            schema = _mavlink_schema(message)
        else:
            schema = {"title": f"mavlink.{name}"}
        fields = {f: _jsonable(getattr(message, f)) for f in message.fieldnames}
        fields["system_id"] = message.get_srcSystem()
        fields["component_id"] = message.get_srcComponent()
        self._write(topic, schema, fields)

    def pose(self, x_m: float, y_m: float, yaw_rad: float) -> None:
        w, qx, qy, qz = yaw_to_quaternion(yaw_rad)
        self._write("/robot/pose", fx.POSE_IN_FRAME, {
            "timestamp": fx.stamp(self.now_ns), "frame_id": "arena",
            "pose": {"position": {"x": x_m, "y": y_m, "z": 0.02}, "orientation": {"x": qx, "y": qy, "z": qz, "w": w}}})

    def plan(self, waypoints: list[tuple[float, float]], detections: list[tuple[float, float]]) -> None:
        def dot(x, y, color, size):
            return {"pose": {"position": {"x": x, "y": y, "z": 0.005}, "orientation": {"x": 0, "y": 0, "z": 0, "w": 1}},
                    "size": {"x": size, "y": size, "z": 0.01}, "color": dict(zip("rgba", color))}

        entity = {"timestamp": fx.stamp(self.now_ns), "frame_id": "arena", "id": "plan",
                  "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": False, "metadata": [],
                  "cubes": [dot(x, y, (0.9, 0.1, 0.1, 0.9), 0.02) for x, y in detections],
                  "cylinders": [dot(x, y, (0.1, 0.5, 0.9, 0.8), 0.015) for x, y in waypoints]}
        self._write("/robot/plan", fx.SCENE_UPDATE, {"deletions": [], "entities": [entity]})

    def camera(self, jpeg: bytes, sim_s: float) -> None:
        if sim_s - self._last_camera_s < self.camera_every_s:
            return
        self._last_camera_s = sim_s
        self._write("/robot/camera", fx.COMPRESSED_IMAGE, {"timestamp": fx.stamp(self.now_ns), "frame_id": "camera",
                                                           "data": base64.b64encode(jpeg).decode(), "format": "jpeg"})

    def log(self, level: int, text: str) -> None:
        self._write("/robot/log", fx.LOG, {"timestamp": fx.stamp(self.now_ns), "level": level, "message": text,
                                           "name": "agent"})

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            self._writer.finish()
        finally:
            self._stream.close()
