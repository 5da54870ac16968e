"""Mission and command services over the fleet link: real UDP, real pymavlink, signed."""

from __future__ import annotations

import time

import numpy as np
import pytest

from ground.station.fleet_link import CommandFailed, MissionRejected
from ground.station.netem import Impairment, NetemProxy
from models.fleet import AgentMode, RoverMode
from models.mavlink_io import mavlink
from models.mission_items import MAV_CMD_DOCK_AND_CHARGE, MissionItem
from models.scenario import load_document


def _mission(n: int) -> list[MissionItem]:
    items = []
    for i in range(n):
        kind = i % 4
        if kind == 0:
            items.append(MissionItem.waypoint(round(0.3 + 0.05 * (i % 40), 2), 0.3, float(i % 7)))
        elif kind == 1:
            items.append(MissionItem.gripper(grab=True))
        elif kind == 2:
            items.append(MissionItem.waypoint(2.8, round(0.15 + 0.01 * (i % 20), 2), 1.5))
        else:
            items.append(MissionItem.dock_and_charge(i % 2, 80.0))
    return items


def _same(a: list[MissionItem], b: list[MissionItem]) -> bool:
    key = lambda m: (m.command, round(m.x_m, 4), round(m.y_m, 4), m.param1, m.param2, m.frame)  # noqa: E731
    return [key(x) for x in a] == [key(x) for x in b]


def test_upload_then_download_gives_the_same_items(fleet):
    ground, start = fleet
    agent = start(1)
    ground.wait_for_robots([1], 5)
    items = _mission(12)
    mission_id = ground.upload_mission(1, items)
    assert mission_id == agent.vehicle.mission.mission_id > 0
    assert _same(ground.download_mission(1), items)
    time.sleep(1.2)  # MISSION_CURRENT streams at 1 Hz and carries the mission id
    assert ground.status(1).mission_id == mission_id and ground.status(1).mission_total == 12


def test_a_mission_drawn_on_a_map_runs_through_the_scenario_origin(fleet):
    """Global-frame items (what QGroundControl's Plan view and MAVProxy's wp files carry) are converted
    through the scenario's geographic origin, checked against the arena, and downloaded as sent."""
    ground, start = fleet
    agent = start(1)
    ground.wait_for_robots([1], 5)
    origin = agent.vehicle.scenario.origin
    ground.origin = origin
    frames = (mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_INT)
    points = [(0.45, 0.3), (0.8, 0.3), (2.8, 0.2)]
    items = [MissionItem(mavlink.MAV_CMD_NAV_WAYPOINT, x, y, frame=frame) for (x, y), frame in zip(points, frames)]
    ground.upload_mission(1, items)
    for got, (x, y) in zip(agent.vehicle.mission.items, points):  # the agent plans in arena metres
        assert abs(got.x_m - x) < 0.012 and abs(got.y_m - y) < 0.012  # lat/lon on the wire: 1e-7 deg, ~1.1 cm
    back = ground.download_mission(1)
    assert [i.frame for i in back] == list(frames)
    assert [origin.to_global_e7(i.x_m, i.y_m) for i in back] == [origin.to_global_e7(x, y) for x, y in points]
    far = MissionItem(mavlink.MAV_CMD_NAV_WAYPOINT, 0.5, 50.0, frame=mavlink.MAV_FRAME_GLOBAL_INT)  # 50 m north
    with pytest.raises(MissionRejected) as info:
        ground.upload_mission(1, [items[0], far])
    assert info.value.item == 1 and "outside" in info.value.reason
    assert len(agent.vehicle.mission.items) == 3  # the rejected upload left the mission alone


def test_a_50_item_upload_survives_20_percent_loss_duplicates_and_reordering(fleet):
    ground, start = fleet
    impairment = Impairment(drop=0.2, duplicate=0.1, reorder=0.1)
    with NetemProxy(("127.0.0.1", ground.port), impairment, seed=7) as proxy:
        start(1, port=proxy.port)
        ground.wait_for_robots([1], 10)
        items = _mission(50)
        ground.upload_mission(1, items)
        assert _same(ground.download_mission(1), items)
        up, down = proxy.counters.upstream, proxy.counters.downstream
    assert up.dropped > 10 and down.dropped > 10 and up.duplicated > 0 and up.reordered > 0


def test_a_failed_upload_leaves_the_old_mission(fleet):
    ground, start = fleet
    agent = start(1)
    ground.wait_for_robots([1], 5)
    good = _mission(6)
    first_id = ground.upload_mission(1, good)
    bad = _mission(6)
    bad[3] = MissionItem.waypoint(1.0, 0.65)  # inside shelf-a
    with pytest.raises(MissionRejected) as info:
        ground.upload_mission(1, bad)
    assert info.value.item == 3 and info.value.result == mavlink.MAV_MISSION_INVALID_PARAM5_X
    assert "shelf-a" in info.value.reason
    assert agent.vehicle.mission.mission_id == first_id
    assert _same(ground.download_mission(1), good)


POCKET = {  # a free pocket walled off inside the arena: reachable by nobody
    "name": "pocket",
    "arena": {"width_m": 1.5, "height_m": 1.0},
    "obstacles": [
        {"id": "n", "kind": "box", "x_m": 1.2, "y_m": 0.85, "size_x_m": 0.4, "size_y_m": 0.04},
        {"id": "s", "kind": "box", "x_m": 1.2, "y_m": 0.45, "size_x_m": 0.4, "size_y_m": 0.04},
        {"id": "w", "kind": "box", "x_m": 1.0, "y_m": 0.65, "size_x_m": 0.04, "size_y_m": 0.44},
        {"id": "e", "kind": "box", "x_m": 1.4, "y_m": 0.65, "size_x_m": 0.04, "size_y_m": 0.44},
    ],
    "chargers": [{"id": "pad", "pose": {"x_m": 0.2, "y_m": 0.2}, "power_w": 2.5}],
    "robots": [{"id": 1, "start": {"x_m": 0.4, "y_m": 0.4}, "home_charger": "pad"}],
}


@pytest.mark.parametrize(
    "item, result, words",
    [
        (MissionItem(mavlink.MAV_CMD_NAV_LAND, 0.5, 0.5), mavlink.MAV_MISSION_UNSUPPORTED, "not supported"),
        (MissionItem(mavlink.MAV_CMD_NAV_WAYPOINT, 0.5, 0.5, frame=mavlink.MAV_FRAME_BODY_NED), mavlink.MAV_MISSION_UNSUPPORTED_FRAME, "frame"),
        (MissionItem.waypoint(5.0, 0.5), mavlink.MAV_MISSION_INVALID_PARAM6_Y, "outside"),  # east: wire y
        (MissionItem.waypoint(0.5, -1.0), mavlink.MAV_MISSION_INVALID_PARAM5_X, "outside"),  # north: wire x
        (MissionItem.waypoint(1.0, 0.65), mavlink.MAV_MISSION_INVALID_PARAM5_X, "inside or against w"),
        (MissionItem.waypoint(1.2, 0.65), mavlink.MAV_MISSION_INVALID_PARAM5_X, "cannot be reached"),
        (MissionItem.waypoint(0.5, 0.5, -3.0), mavlink.MAV_MISSION_INVALID_PARAM1, "service time"),
        (MissionItem(mavlink.MAV_CMD_DO_GRIPPER, param1=1, param2=5), mavlink.MAV_MISSION_INVALID_PARAM2, "gripper action"),
        (MissionItem(MAV_CMD_DOCK_AND_CHARGE, param1=4, param2=80), mavlink.MAV_MISSION_INVALID_PARAM1, "charger index"),
        (MissionItem(MAV_CMD_DOCK_AND_CHARGE, param1=0, param2=150), mavlink.MAV_MISSION_INVALID_PARAM2, "target charge"),
    ],
)
def test_each_bad_item_gets_its_error_and_a_statustext(fleet, item, result, words):
    ground, start = fleet
    start(1, scenario=load_document(POCKET, "pocket"))
    ground.wait_for_robots([1], 5)
    with pytest.raises(MissionRejected) as info:
        ground.upload_mission(1, [MissionItem.waypoint(0.5, 0.5), item])
    assert info.value.result == result
    assert info.value.item == 1
    assert words in info.value.reason
    # the text numbers items as a GCS shows them (item 0 is home on the wire)
    assert any("mission item 2 rejected" in text for _, _, text in ground.status(1).statustexts)


def test_commands_arm_start_and_answer_with_the_right_results(fleet):
    ground, start = fleet
    agent = start(1)
    ground.wait_for_robots([1], 5)
    with pytest.raises(CommandFailed) as info:
        ground.start_mission(1)  # not armed
    assert info.value.result == mavlink.MAV_RESULT_DENIED
    ground.arm(1)
    with pytest.raises(CommandFailed) as info:
        ground.start_mission(1)  # no mission
    assert info.value.result == mavlink.MAV_RESULT_FAILED
    ground.upload_mission(1, _mission(4))
    ground.start_mission(1)
    assert agent.vehicle.state.mode == AgentMode.NAVIGATING and agent.vehicle.state.armed
    with pytest.raises(CommandFailed) as info:
        ground.arm(1, False)  # disarm while navigating needs force
    assert info.value.result == mavlink.MAV_RESULT_DENIED
    ground.command(1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196)
    assert not agent.vehicle.state.armed and agent.vehicle.state.mode == AgentMode.IDLE
    with pytest.raises(CommandFailed) as info:
        ground.command(1, mavlink.MAV_CMD_NAV_TAKEOFF)
    assert info.value.result == mavlink.MAV_RESULT_UNSUPPORTED
    ground.arm(1)
    ground.set_mode(1, RoverMode.RTL)  # ArduPilot Rover's mode numbers (models.fleet)
    assert agent.vehicle.state.mode == AgentMode.RETURNING
    for unsupported in (RoverMode.DOCK, 15, 99):  # DOCK is the agent's to choose; GUIDED and nonsense are refused
        with pytest.raises(CommandFailed) as info:
            ground.command(1, mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, int(unsupported))
        assert info.value.result == mavlink.MAV_RESULT_DENIED
    time.sleep(1.1)
    status = ground.status(1)
    assert status.mode == AgentMode.RETURNING and status.rover_mode == RoverMode.RTL and status.armed  # heartbeat
    ground.set_mode(1, RoverMode.HOLD)
    assert agent.vehicle.state.mode == AgentMode.PAUSED
    ground.set_mode(1, RoverMode.AUTO)  # resumes the mission at its current item
    assert agent.vehicle.state.mode == AgentMode.NAVIGATING
    ground.command(1, mavlink.MAV_CMD_DO_PAUSE_CONTINUE, 0)
    assert agent.vehicle.state.mode == AgentMode.PAUSED
    ground.set_mode(1, RoverMode.MANUAL)
    assert agent.vehicle.state.mode == AgentMode.READY and agent.vehicle.state.armed


def test_a_retransmitted_command_runs_once(fleet):
    ground, start = fleet
    agent = start(1)
    ground.wait_for_robots([1], 5)
    ground.arm(1)
    ground.upload_mission(1, _mission(4))
    for confirmation in (0, 1, 2):  # the same MISSION_START sent three times, as a GCS retrying would
        ground._send_to(1, mavlink.MAVLink_command_long_message(1, 1, mavlink.MAV_CMD_MISSION_START, confirmation, 0, 0, 0, 0, 0, 0, 0))
        time.sleep(0.1)
    acks = []
    while not ground.status(1).inbox.empty():
        message = ground.status(1).inbox.get()
        if message.get_type() == "COMMAND_ACK":
            acks.append(message.result)
    assert acks == [mavlink.MAV_RESULT_ACCEPTED] * 3
    assert [r for r in agent.vehicle.requests if r[0] == "mission_start"] == [("mission_start", 0.0)]


def test_message_intervals_and_one_shot_requests(fleet):
    ground, start = fleet
    agent = start(1)
    ground.wait_for_robots([1], 5)
    received = []
    ground.on_event = lambda r, t: None
    ground.set_message_interval(1, mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 20.0)
    sent = []  # the robot clock (s) of every position sent from now on
    agent.vehicle.log_hook = lambda direction, message: sent.append(agent.vehicle.state.time_boot_ms / 1000.0) \
        if direction == "tx" and message.get_type() == "LOCAL_POSITION_NED" else None
    before = ground.status(1).messages
    deadline = time.monotonic() + 10.0  # about 1 s at 20 Hz; the deadline is generous for a loaded machine
    while len(sent) < 21 and time.monotonic() < deadline:
        time.sleep(0.05)
    assert len(sent) >= 21 and ground.status(1).messages - before > 20
    # at the asked 20 Hz, not the default 4 Hz: the median gap holds under load, when single ticks come late
    assert float(np.median(np.diff(sent))) < 0.15, np.diff(sent)
    ground.command(1, mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    with pytest.raises(CommandFailed):
        ground.command(1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_RAW_IMU, 1e5)
    assert received == []


def test_the_ground_relays_positions_keeping_the_source_system(fleet):
    ground, start = fleet
    one, two = start(1), start(2)
    ground.wait_for_robots([1, 2], 5)
    deadline = time.monotonic() + 5
    while (2 not in one.vehicle.neighbours or 1 not in two.vehicle.neighbours) and time.monotonic() < deadline:
        time.sleep(0.05)
    neighbour = one.vehicle.neighbours[2]
    start2 = two.vehicle.scenario.robot(2).start
    assert neighbour.system_id == 2
    assert neighbour.x_m == pytest.approx(start2.x_m, abs=1e-3) and neighbour.y_m == pytest.approx(start2.y_m, abs=1e-3)
    assert ground.stats.relayed > 0


def test_the_ground_marks_a_silent_robot_lost_and_finds_it_again(fleet):
    ground, start = fleet
    agent = start(1)
    ground.wait_for_robots([1], 5)
    agent.running.clear()
    deadline = time.monotonic() + 5
    while not ground.status(1).lost and time.monotonic() < deadline:
        time.sleep(0.05)
    assert ground.status(1).lost
    agent.running.set()
    deadline = time.monotonic() + 5
    while ground.status(1).lost and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not ground.status(1).lost
    assert ground.stats.lost_events == 1 and ground.stats.found_events == 1
    assert any("lost" in text for _, text in ground.events) and any("found" in text for _, text in ground.events)


def test_a_message_sent_only_when_asked_can_be_streamed_at_a_requested_interval(fleet):
    """SET_MESSAGE_INTERVAL works for any message the vehicle can produce (a GCS library asks for HOME_POSITION
    that way), not only the default streams; one it cannot produce is refused."""
    ground, start = fleet
    agent = start(1)
    ground.wait_for_robots([1], 5)
    sent = []
    agent.vehicle.log_hook = lambda direction, message: sent.append((time.monotonic(), message.get_type()))
    assert not any(kind == "HOME_POSITION" for _, kind in sent)
    ground.set_message_interval(1, mavlink.MAVLINK_MSG_ID_HOME_POSITION, 10.0)
    deadline = time.monotonic() + 10.0  # at 10 Hz six take 0.5 s; the deadline is generous for a loaded machine
    while sum(1 for _, kind in sent if kind == "HOME_POSITION") < 6 and time.monotonic() < deadline:
        time.sleep(0.05)
    homes = [t for t, kind in sent if kind == "HOME_POSITION"]
    assert len(homes) >= 6, f"{len(homes)} HOME_POSITION in 10 s at 10 Hz"
    assert homes[5] - homes[0] >= 5 * 0.1 * 0.8, "faster than the interval asked for"  # a late tick never speeds it up
    ground.set_message_interval(1, mavlink.MAVLINK_MSG_ID_HOME_POSITION, 0)  # off again
    time.sleep(0.3)
    count = sum(1 for _, kind in sent if kind == "HOME_POSITION")
    time.sleep(0.7)
    assert sum(1 for _, kind in sent if kind == "HOME_POSITION") == count
    with pytest.raises(CommandFailed):
        ground.set_message_interval(1, mavlink.MAVLINK_MSG_ID_HIL_SENSOR, 1.0)


def test_the_legacy_float_download_gives_a_global_item_in_degrees(fleet):
    """MISSION_REQUEST (not _INT) is answered with a float MISSION_ITEM: degrees for a global item, metres NED
    for a local one; item 0 is home."""
    ground, start = fleet
    agent = start(1)
    ground.wait_for_robots([1], 5)
    origin = agent.vehicle.scenario.origin
    ground.origin = origin
    ground.upload_mission(1, [MissionItem(mavlink.MAV_CMD_NAV_WAYPOINT, 0.8, 0.3, frame=mavlink.MAV_FRAME_GLOBAL),
                              MissionItem.waypoint(0.45, 0.3)])
    answers = {}
    for seq in (0, 1, 2):
        ground._drain_inbox(1)
        ground._send_to(1, mavlink.MAVLink_mission_request_message(1, 1, seq, 0))
        answers[seq] = ground._receive(1, {"MISSION_ITEM"}, 2.0)
        assert answers[seq] is not None and answers[seq].seq == seq
    def as_float32(e7: tuple[int, int]) -> tuple[float, float]:  # what a float MISSION_ITEM can carry (~1 m here)
        return tuple(float(np.float32(v / 1e7)) for v in e7)

    assert answers[1].frame == mavlink.MAV_FRAME_GLOBAL
    assert (answers[1].x, answers[1].y) == as_float32(origin.to_global_e7(0.8, 0.3))
    assert answers[2].frame == mavlink.MAV_FRAME_LOCAL_NED and (answers[2].x, answers[2].y) == pytest.approx((0.3, 0.45))
    assert (answers[0].x, answers[0].y) == as_float32(origin.to_global_e7(*agent.vehicle.home_xy))
