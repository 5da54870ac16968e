"""The agent's durable mission state: what survives a crash or a restart of the agent.

PX4 keeps its mission in storage (dataman) and a GCS re-reads it on connect; the agent
does the same with one small JSON file beside its log (``agent-ID.state.json`` by
default, ``--state``):

| field | meaning |
| --- | --- |
| ``scenario``, ``robot_id`` | whose state it is; a file for another robot or scenario is refused, not used |
| ``mission_id`` | the mission's id, as ``MISSION_CURRENT`` and ``MISSION_ACK`` carry it |
| ``items`` | the accepted mission items (world metres, as ``MissionItem``) |
| ``current`` | the item being worked on (the one ``MISSION_CURRENT`` names) |
| ``reached`` | items done |
| ``failed`` | items given up (a grab that found nothing, and the drop that went with it): never reported reached |
| ``carrying`` | whether the gripper held an item at the last save (checked against the robot's gripper ACK after a restart) |

Every save is atomic and durable: write a temporary file, ``fsync`` it, ``os.replace``
it over the old one, ``fsync`` the folder. A reader therefore sees the old state or the
new one, never half of one, whatever moment the process is killed at. Saves happen when
the mission changes (upload accepted, cleared, an item done or given up, the current
item set), before the change is announced on the fleet link, so the ground never hears of
progress that a restart would forget.

A file that cannot be read is moved aside (``.damaged-N``) and reported, never silently
overwritten: it is evidence, and losing it would lose the mission twice.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

from models.durable import move_aside, write_atomic
from agent.errors import AgentError
from models.mission_items import MissionItem

STATE_VERSION = 1


class MissionStoreError(AgentError):
    """A state file that exists but belongs to another robot or scenario."""


@dataclass
class SavedMission:
    scenario: str
    robot_id: int
    mission_id: int = 0
    items: list[MissionItem] = field(default_factory=list)
    current: int = 0
    reached: set[int] = field(default_factory=set)
    failed: set[int] = field(default_factory=set)
    carrying: bool = False
    sim_time_s: float = 0.0  # the robot's clock at the save

    def to_json(self) -> dict:
        return {"version": STATE_VERSION, "scenario": self.scenario, "robot_id": self.robot_id,
                "mission_id": self.mission_id, "items": [asdict(item) for item in self.items],
                "current": self.current, "reached": sorted(self.reached), "failed": sorted(self.failed),
                "carrying": self.carrying, "sim_time_s": round(self.sim_time_s, 3)}

    @classmethod
    def from_json(cls, data: dict) -> "SavedMission":
        if data.get("version") != STATE_VERSION:
            raise ValueError(f"version {data.get('version')!r}, expected {STATE_VERSION}")
        items = [MissionItem(**item) for item in data["items"]]
        current = int(data["current"])
        if not 0 <= current <= len(items):
            raise ValueError(f"current item {current} outside a mission of {len(items)}")
        return cls(str(data["scenario"]), int(data["robot_id"]), int(data["mission_id"]), items, current,
                   {int(i) for i in data["reached"]}, {int(i) for i in data.get("failed", [])},
                   bool(data.get("carrying", False)), float(data.get("sim_time_s", 0.0)))


def default_state_path(log_path: Path | None, robot_id: int) -> Path:
    """``agent-ID.state.json`` in the log's folder (``runs/`` without a log)."""
    folder = log_path.parent if log_path is not None else Path("runs")
    return folder / f"agent-{robot_id}.state.json"


class MissionStore:
    """Loads and saves one robot's ``SavedMission`` at ``path``."""

    def __init__(self, path: Path, scenario: str, robot_id: int) -> None:
        self.path = Path(path)
        self.scenario = scenario
        self.robot_id = robot_id
        self.saves = 0
        self.damaged: Path | None = None  # where an unreadable file was moved, if one was

    def load(self) -> SavedMission | None:
        """The saved state, or None when there is none (or it was unreadable and moved aside)."""
        if not self.path.exists():
            return None
        try:
            saved = SavedMission.from_json(json.loads(self.path.read_text(encoding="utf-8")))
        except (OSError, UnicodeDecodeError, ValueError, KeyError, TypeError) as error:
            self.damaged = move_aside(self.path)
            self.reason = f"{self.path}: unreadable state ({type(error).__name__}: {error}); moved to {self.damaged}"
            return None
        if saved.robot_id != self.robot_id or saved.scenario != self.scenario:
            raise MissionStoreError(
                f"{self.path}: the saved mission is robot {saved.robot_id}'s in scenario {saved.scenario!r}, not robot "
                f"{self.robot_id}'s in {self.scenario!r}; pass --state with another file (or delete this one)")
        return saved

    def save(self, state: SavedMission) -> None:
        """Write ``state`` atomically and durably (tmp, fsync, rename, fsync the folder)."""
        write_atomic(self.path, (json.dumps(state.to_json(), indent=1) + "\n").encode("utf-8"))
        self.saves += 1


def next_free_log(path: Path) -> Path:
    """``path`` if it does not exist, else ``NAME.restart-N.mcap`` next to it: a restart never overwrites a log."""
    if not path.exists():
        return path
    n = 1
    while True:
        candidate = path.with_name(f"{path.stem}.restart-{n}{path.suffix}")
        if not candidate.exists():
            return candidate
        n += 1
