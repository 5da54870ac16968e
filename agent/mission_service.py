"""The agent's MAVLink mission service (mission protocol, vehicle side).

Upload: ``MISSION_COUNT`` -> ``MISSION_REQUEST_INT(0..n-1)`` -> ``MISSION_ITEM_INT`` ->
``MISSION_ACK``. Each item is checked as it arrives (``models.mission_items.check_item``);
the first bad one ends the transfer with the matching ``MAV_MISSION_*`` error in the ACK
and a ``STATUSTEXT`` naming the item and why. An item other than the one requested is
dropped and the right one requested again. A request unanswered for 250 ms is repeated,
at most 5 times, then the transfer is cancelled. Only a fully accepted upload replaces the
current mission (which gets a new ``mission_id``); a failed one leaves it running. Count 0
clears. A transfer from another GCS while one is in progress is denied.

Download: ``MISSION_REQUEST_LIST`` -> ``MISSION_COUNT`` -> ``MISSION_REQUEST_INT`` (or the
legacy ``MISSION_REQUEST``, answered with ``MISSION_ITEM``) -> ``MISSION_ITEM_INT`` ...
-> the GCS's ``MISSION_ACK``. The service is independent of the planner: it holds the
items and the current index, and the navigation core reads them.

Numbering, as ArduPilot's (``models.fleet``): on the wire item 0 is home, so an upload of
n + 1 items carries the mission in items 1..n (item 0 is taken as sent, never checked or
run: GCSs fill it with their idea of home) and a download's item 0 is the robot's home.
Inside, ``items[k]`` is wire item k + 1; ``current``, ``reached`` and ``failed`` count from 0.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable

from models.fleet import WIRE_SEQ_OFFSET
from models.mavlink_io import MissionAck, MissionCount, mavlink
from models.mission_items import MissionItem, check_item
from models.scenario import Scenario

ITEM_TIMEOUT_S = 0.25
MAX_RETRIES = 5
MAX_ITEMS = 1000
MISSION_TYPE = mavlink.MAV_MISSION_TYPE_MISSION

Sender = Callable[[object], None]
Say = Callable[[int, str], None]


@dataclass
class _Upload:
    partner: tuple[int, int]
    count: int
    items: list[MissionItem] = field(default_factory=list)
    last_request_s: float = 0.0
    retries: int = 0
    received: int = 0  # items in so far, home included (the next seq to ask for)


class MissionService:
    def __init__(self, scenario: Scenario, robot_id: int, send: Sender, say: Say,
                 home: Callable[[], MissionItem] | None = None) -> None:
        self.scenario = scenario
        self.home = home or (lambda: MissionItem.waypoint(*scenario.robot(robot_id).start.xy))
        self.robot_id = robot_id
        self.send = send
        self.say = say
        self.items: list[MissionItem] = []
        self.mission_id = 0
        self.current = 0
        self.reached: set[int] = set()
        self.failed: set[int] = set()  # items given up: never reported reached
        self._upload: _Upload | None = None
        self._finished: tuple[tuple[int, int], int, int] | None = None  # (partner, last seq, result) of the last upload
        self.on_new_mission: Callable[[], None] | None = None
        self.on_change: Callable[[], None] | None = None  # persist: called before a change is announced

    # -- incoming ------------------------------------------------------------------------

    def handle(self, message, now_s: float | None = None) -> bool:
        """Handle a mission-protocol message addressed to us; True if it was one."""
        now = time.monotonic() if now_s is None else now_s
        kind = message.get_type()
        if getattr(message, "mission_type", MISSION_TYPE) != MISSION_TYPE and kind.startswith("MISSION_"):
            partner = (message.get_srcSystem(), message.get_srcComponent())
            self.send(MissionAck(partner[0], partner[1], mavlink.MAV_MISSION_UNSUPPORTED, message.mission_type, 0))
            return True
        handler = {
            "MISSION_COUNT": self._on_count,
            "MISSION_ITEM_INT": self._on_item,
            "MISSION_ITEM": self._on_item,
            "MISSION_REQUEST_LIST": self._on_request_list,
            "MISSION_REQUEST_INT": self._on_request,
            "MISSION_REQUEST": self._on_request,
            "MISSION_CLEAR_ALL": self._on_clear,
            "MISSION_SET_CURRENT": self._on_set_current,
            "MISSION_ACK": lambda m, t: None,  # the end of a download: nothing to do
        }.get(kind)
        if handler is None:
            return False
        handler(message, now)
        return True

    def _partner(self, message) -> tuple[int, int]:
        return (message.get_srcSystem(), message.get_srcComponent())

    def _ack(self, partner: tuple[int, int], result: int) -> None:
        self.send(MissionAck(partner[0], partner[1], result, MISSION_TYPE, self.mission_id))

    def _on_count(self, message, now: float) -> None:
        partner = self._partner(message)
        if self._upload is not None and self._upload.partner != partner:
            self._ack(partner, mavlink.MAV_MISSION_DENIED)
            self.say(mavlink.MAV_SEVERITY_WARNING, f"mission upload from {partner[0]} denied: busy with {self._upload.partner[0]}")
            return
        if message.count <= WIRE_SEQ_OFFSET:  # nothing, or home alone: clear
            self._upload = None
            self._replace([])
            self._ack(partner, mavlink.MAV_MISSION_ACCEPTED)
            return
        if message.count > MAX_ITEMS + WIRE_SEQ_OFFSET:
            self._ack(partner, mavlink.MAV_MISSION_NO_SPACE)
            self.say(mavlink.MAV_SEVERITY_ERROR, f"mission of {message.count} items refused: at most {MAX_ITEMS}")
            return
        self._upload = _Upload(partner, message.count)
        self._finished = None
        self._request(0, now)

    def _request(self, seq: int, now: float) -> None:
        upload = self._upload
        assert upload is not None
        upload.last_request_s = now
        self.send(mavlink.MAVLink_mission_request_int_message(upload.partner[0], upload.partner[1], seq, MISSION_TYPE))

    def _on_item(self, message, now: float) -> None:
        upload = self._upload
        if upload is None or self._partner(message) != upload.partner:
            done = self._finished
            if done and done[0] == self._partner(message) and message.seq == done[1]:
                self._ack(done[0], done[2])  # our ACK was lost and the GCS sent that item again
            return  # otherwise a stray item (another GCS, or a late duplicate): ignore
        expected = upload.received
        if message.seq != expected:
            # out of order or duplicate: drop it and ask for the one we need
            if message.seq > expected:
                self._request(expected, now)
            return
        if message.seq >= WIRE_SEQ_OFFSET:  # item 0 is home: taken, not used
            try:
                item = MissionItem.from_wire(message, self.scenario.origin)
                result, reason = check_item(item, self.scenario, self.robot_id)
            except ValueError as error:
                result, reason = mavlink.MAV_MISSION_UNSUPPORTED_FRAME, str(error)
            if result != mavlink.MAV_MISSION_ACCEPTED:
                self._upload = None
                self._finished = (upload.partner, message.seq, result)
                self.say(mavlink.MAV_SEVERITY_ERROR, f"mission item {message.seq} rejected: {reason}")
                self._ack(upload.partner, result)
                return
            upload.items.append(item)
        upload.received += 1
        upload.retries = 0
        if upload.received < upload.count:
            self._request(upload.received, now)
            return
        self._upload = None
        self._finished = (upload.partner, upload.count - 1, mavlink.MAV_MISSION_ACCEPTED)
        self._replace(upload.items)
        self._ack(upload.partner, mavlink.MAV_MISSION_ACCEPTED)
        self.say(mavlink.MAV_SEVERITY_INFO, f"mission {self.mission_id} accepted: {len(self.items)} items")

    def _replace(self, items: list[MissionItem]) -> None:
        self.items = list(items)
        self.mission_id = (self.mission_id + 1) & 0xFFFFFFFF or 1
        self.current = 0
        self.reached = set()
        self.failed = set()
        self._changed()
        if self.on_new_mission:
            self.on_new_mission()

    def _changed(self) -> None:
        if self.on_change is not None:
            self.on_change()

    def restore(self, items: list[MissionItem], mission_id: int, current: int, reached: set[int],
                failed: set[int]) -> None:
        """Take back a mission saved before a restart (``agent.mission_store``), announcing nothing."""
        self.items = list(items)
        self.mission_id = mission_id
        self.current = min(max(current, 0), len(self.items))
        self.reached = set(reached)
        self.failed = set(failed)

    def _on_request_list(self, message, now: float) -> None:
        partner = self._partner(message)
        count = len(self.items) + WIRE_SEQ_OFFSET if self.items else 0
        self.send(MissionCount(partner[0], partner[1], count, MISSION_TYPE, self.mission_id))

    def _on_request(self, message, now: float) -> None:
        partner = self._partner(message)
        seq = message.seq
        if not 0 <= seq < len(self.items) + WIRE_SEQ_OFFSET or not self.items:
            self._ack(partner, mavlink.MAV_MISSION_INVALID_SEQUENCE)
            return
        item = self.items[seq - WIRE_SEQ_OFFSET] if seq >= WIRE_SEQ_OFFSET else self.home()
        wire = item.to_wire(partner[0], partner[1], seq, MISSION_TYPE, self.scenario.origin)
        if message.get_type() == "MISSION_REQUEST":  # legacy: float coordinates (degrees, or metres NED)
            if item.is_global:
                x, y = wire.x / 1e7, wire.y / 1e7
            else:
                x, y = wire.x / 1e4, wire.y / 1e4
            wire = mavlink.MAVLink_mission_item_message(
                partner[0], partner[1], seq, item.frame, item.command, 0, item.autocontinue, item.param1,
                item.param2, item.param3, item.param4, x, y, item.alt_m, MISSION_TYPE)
        wire.current = int(seq == self.current + WIRE_SEQ_OFFSET)
        self.send(wire)

    def _on_clear(self, message, now: float) -> None:
        self._upload = None
        self._replace([])
        self._ack(self._partner(message), mavlink.MAV_MISSION_ACCEPTED)
        self.say(mavlink.MAV_SEVERITY_INFO, "mission cleared")

    def _on_set_current(self, message, now: float) -> None:
        if message.seq >= WIRE_SEQ_OFFSET:
            self.set_current(message.seq - WIRE_SEQ_OFFSET)

    # -- called by the vehicle and the navigation core ------------------------------------

    def set_current(self, seq: int) -> bool:
        if not 0 <= seq < max(len(self.items), 1) or not self.items:
            return False
        self.current = seq
        self._changed()
        self.send(self.current_message())
        return True

    def item_reached(self, seq: int) -> None:
        """Report item ``seq`` reached and move on to the next one (saved before it is announced)."""
        self.reached.add(seq)
        if seq == self.current and self.current < len(self.items):
            self.current += 1
        self._changed()
        self.send(mavlink.MAVLink_mission_item_reached_message(seq + WIRE_SEQ_OFFSET))
        self.send(self.current_message())

    def give_up(self, seqs: list[int]) -> None:
        """Mark items ``seqs`` (the current one first) failed and move past them: no ``MISSION_ITEM_REACHED``."""
        self.failed.update(seqs)
        self.current = min(max(seqs) + 1, len(self.items))
        self._changed()
        self.send(self.current_message())

    def current_message(self, paused: bool = False):
        """``MISSION_CURRENT``: seq in wire numbering (the last item once complete; 0 without a mission),
        total = the mission's items (home not counted, as the spec says), and its state."""
        from models.mavlink_io import MissionCurrent

        if not self.items:
            state = mavlink.MISSION_STATE_NO_MISSION
        elif self.current >= len(self.items):
            state = mavlink.MISSION_STATE_COMPLETE
        else:
            state = mavlink.MISSION_STATE_PAUSED if paused else mavlink.MISSION_STATE_ACTIVE
        seq = min(self.current, len(self.items) - 1) + WIRE_SEQ_OFFSET if self.items else 0
        return MissionCurrent(seq, len(self.items), state, 0, self.mission_id)

    def poll(self, now_s: float | None = None) -> None:
        """Drive the upload's timeouts and retries."""
        upload = self._upload
        if upload is None:
            return
        now = time.monotonic() if now_s is None else now_s
        if now - upload.last_request_s < ITEM_TIMEOUT_S:
            return
        if upload.retries >= MAX_RETRIES:
            self._upload = None
            self._finished = (upload.partner, upload.received - 1, mavlink.MAV_MISSION_OPERATION_CANCELLED)
            self._ack(upload.partner, mavlink.MAV_MISSION_OPERATION_CANCELLED)
            self.say(mavlink.MAV_SEVERITY_WARNING,
                     f"mission upload cancelled: item {upload.received} not received after {MAX_RETRIES} retries")
            return
        upload.retries += 1
        self._request(upload.received, now)

    @property
    def uploading(self) -> bool:
        return self._upload is not None
