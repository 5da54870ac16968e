"""What ``replay plot`` and ``replay video`` draw, pulled out of recordings by topic and schema.

- trajectories: every ``foxglove.PoseInFrame`` channel. The twin's ``/truth/pose/<kind>/<id>``
  become ``robot 1``, ``person p1``...; an agent's ``/robot/pose`` becomes ``robot N (agent)``
  with N from the file's header (``epuck-fleet agent N``) or its telemetry's system id;
- state of charge: the twin's ``epuck.Battery`` ``soc_frac``, else an agent's logged
  ``BATTERY_STATUS.battery_remaining`` [%];
- detections: the obstacle points (cubes) of an agent's ``/robot/plan`` scene updates;
- events: the twin's ``epuck.Event`` records; camera: ``foxglove.CompressedImage`` frames.

Labels that two files would share get the file's stem appended, so files merge on time.
"""

from __future__ import annotations

import base64
import math
import re
from dataclasses import dataclass, field

import numpy as np

from ground.replay.read import Recording, ReplayError

_AGENT_LIBRARY = re.compile(r"agent (\d+)\s*$")


@dataclass
class Track:
    t_s: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    yaw_rad: np.ndarray
    kind: str  # "robot", "person", "clutter", "agent"


@dataclass
class Tracks:
    poses: dict[str, Track] = field(default_factory=dict)
    soc: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)  # label -> (t_s, soc_frac)
    detections: list[tuple[float, float, float, str]] = field(default_factory=list)  # (t_s, x_m, y_m, label)
    events: list[tuple[float, str, int, str]] = field(default_factory=list)  # (t_s, kind, robot_id, detail)
    camera: dict[str, list[tuple[float, bytes]]] = field(default_factory=dict)  # label -> [(t_s, jpeg)]
    static_scene: dict | None = None  # the twin's first /scene entity "static" (map fallback)
    start_s: float = 0.0
    end_s: float = 0.0


def yaw_of(q: dict) -> float:
    w, x, y, z = (float(q.get(k, 0.0)) for k in "wxyz")
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def _agent_id(rec: Recording) -> str:
    match = _AGENT_LIBRARY.search(rec.library)
    if match:
        return match.group(1)
    for m in rec.messages:
        if m.topic.startswith("/mavlink/tx/"):
            return str(m.json().get("system_id", rec.path.stem))
    return rec.path.stem


def _unique(label: str, taken: dict, rec: Recording) -> str:
    return label if label not in taken else f"{label} [{rec.path.stem}]"


def extract(recordings: list[Recording]) -> Tracks:
    tracks = Tracks()
    starts, ends = [], []
    for rec in recordings:
        if rec.start_ns is not None:
            starts.append(rec.start_ns * 1e-9)
            ends.append(rec.end_ns * 1e-9)
        agent = _agent_id(rec) if any(m.topic == "/robot/pose" for m in rec.messages) else None
        poses: dict[str, list[tuple[float, float, float, float]]] = {}
        kinds: dict[str, str] = {}
        soc: dict[str, list[tuple[float, float]]] = {}
        camera: dict[str, list[tuple[float, bytes]]] = {}
        for m in rec.messages:
            t = m.log_time_s
            if m.schema_name == "foxglove.PoseInFrame":
                if m.topic.startswith("/truth/pose/"):
                    kind, _, ident = m.topic[len("/truth/pose/"):].partition("/")
                    label = f"{kind} {ident}"
                elif m.topic == "/robot/pose" and agent is not None:
                    kind, label = "agent", f"robot {agent} (agent)"
                else:
                    kind, label = "other", m.topic
                pose = m.json().get("pose", {})
                p = pose.get("position", {})
                poses.setdefault(label, []).append((t, float(p.get("x", 0.0)), float(p.get("y", 0.0)),
                                                    yaw_of(pose.get("orientation", {}))))
                kinds[label] = kind
            elif m.schema_name == "epuck.Battery":
                d = m.json()
                soc.setdefault(f"robot {d.get('robot_id', m.topic.rsplit('/', 1)[-1])}", []).append((t, float(d["soc_frac"])))
            elif m.topic == "/mavlink/tx/BATTERY_STATUS" and agent is not None:
                remaining = m.json().get("battery_remaining", -1)
                if remaining is not None and remaining >= 0:
                    soc.setdefault(f"robot {agent} (agent)", []).append((t, remaining / 100.0))
            elif m.schema_name == "epuck.Event":
                d = m.json()
                tracks.events.append((float(d.get("time_s", t)), str(d.get("kind", "")), int(d.get("robot_id", 0) or 0),
                                      str(d.get("detail", ""))))
            elif m.schema_name == "foxglove.SceneUpdate":
                d = m.json()
                for entity in d.get("entities", []):
                    if entity.get("id") == "static" and tracks.static_scene is None:
                        tracks.static_scene = entity
                    elif entity.get("id") == "plan" and agent is not None:
                        for cube in entity.get("cubes", []):
                            p = cube.get("pose", {}).get("position", {})
                            tracks.detections.append((t, float(p.get("x", 0.0)), float(p.get("y", 0.0)),
                                                      f"robot {agent}"))
            elif m.schema_name == "foxglove.CompressedImage":
                d = m.json()
                try:
                    jpeg = base64.b64decode(d.get("data", ""), validate=True)
                except ValueError:
                    raise ReplayError(rec.path, f"{m.topic} at {t:.3f} s: image data is not base64") from None
                label = f"robot {agent} camera" if agent is not None else m.topic
                camera.setdefault(label, []).append((t, jpeg))
        for label, rows in poses.items():
            a = np.array(sorted(rows), dtype=float)
            tracks.poses[_unique(label, tracks.poses, rec)] = Track(a[:, 0], a[:, 1], a[:, 2], a[:, 3], kinds[label])
        for label, rows in soc.items():
            a = np.array(sorted(rows), dtype=float)
            tracks.soc[_unique(label, tracks.soc, rec)] = (a[:, 0], a[:, 1])
        for label, frames in camera.items():
            tracks.camera[_unique(label, tracks.camera, rec)] = sorted(frames, key=lambda f: f[0])
    tracks.events.sort(key=lambda e: e[0])
    tracks.detections.sort(key=lambda d: d[0])
    tracks.start_s = min(starts, default=0.0)
    tracks.end_s = max(ends, default=0.0)
    return tracks


def unique_detections(tracks: Tracks, cell_m: float = 0.01) -> list[tuple[float, float, float, str]]:
    """Each detected point once (first sighting), on a ``cell_m`` grid: plans repeat recent detections."""
    seen: set[tuple[str, int, int]] = set()
    out = []
    for t, x, y, label in tracks.detections:
        cell = (label, round(x / cell_m), round(y / cell_m))
        if cell not in seen:
            seen.add(cell)
            out.append((t, x, y, label))
    return out
