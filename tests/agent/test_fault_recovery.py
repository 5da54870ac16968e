"""Faults as a user's robots and networks meet them, with real processes: an agent killed and
started again, a ground station killed and started again, the twin killed and started
again, a grab that finds nothing. Verdicts come from the robots' own logs and state files
and from the twin, never from what the ground believed."""

from __future__ import annotations

import json
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path


from ground.station.supervisor import FleetSupervisor, PlanFile, RobotPlan
from ground.replay.read import read_recording
from models.fleet import WIRE_SEQ_OFFSET, AgentMode
from models.mission_items import MissionItem

from harness import ENV, ROOT, scenario_file

WAYPOINTS = [(0.9, 0.3), (1.6, 0.3), (2.25, 0.4), (2.8, 0.2), (2.25, 0.4), (1.6, 0.3)]


def _wait(condition, timeout_s: float, what: str, step=None) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if step is not None:
            step()
        if condition():
            return
        time.sleep(0.1)
    raise AssertionError(f"timed out after {timeout_s:g} s waiting for {what}")


def _reached(path: Path) -> list[int]:
    """Every MISSION_ITEM_REACHED the agent sent, as its log kept it (a crashed log is salvaged), numbered as
    the plan numbers them (on the wire item 0 is home)."""
    recording = read_recording(path)
    return [m.json()["seq"] - WIRE_SEQ_OFFSET for m in recording.messages if m.topic == "/mavlink/tx/MISSION_ITEM_REACHED"]


def _plan(tmp_path: Path, items: list[MissionItem]) -> PlanFile:
    plan = PlanFile(tmp_path / "plan.json", "warehouse", {1: RobotPlan(items, ["t"] * len(items))})
    plan.save()
    return plan


def test_an_agent_killed_mid_mission_resumes_after_a_restart_without_redoing_items(tmp_path, fleet_factory):
    fleet = fleet_factory(scenario_file(tmp_path, robot_count=1, people=[]), [1])
    items = [MissionItem.waypoint(x, y, 1.0) for x, y in WAYPOINTS]
    supervisor = FleetSupervisor(fleet.ground, _plan(tmp_path, items), reassign_after_s=1e9, say=lambda text: None)
    _wait(lambda: supervisor.progress(1)[0] >= 2, 120, "two items done", supervisor.step)
    fleet.kill_agent(1)
    saved = json.loads((tmp_path / "agent-1.state.json").read_text())
    assert saved["items"] and saved["mission_id"] == supervisor.plan.robots[1].mission_id
    done_before = set(saved["reached"])
    assert len(done_before) >= 2
    fleet.start_agent(1)  # the same command line: same --log, same state file
    _wait(supervisor.all_done, 150, "the mission to finish after the restart", supervisor.step)

    fleet.agents[1].send_signal(signal.SIGTERM)  # a clean stop finishes the log (its last chunk is written then)
    fleet.agents[1].wait(timeout=20)
    first, second = tmp_path / "agent-1.mcap", tmp_path / "agent-1.restart-1.mcap"
    assert first.exists() and second.exists(), "a restart must write a new log next to the crashed one"
    assert read_recording(first).messages, "the crashed log was overwritten or lost"
    after = _reached(second)
    assert not set(after) & done_before, f"items {sorted(set(after) & done_before)} done twice"
    assert set(after) | done_before == set(range(len(items)))
    uploads = [what for _, _, what in supervisor.actions if what.startswith("uploading")]
    assert len(uploads) == 1, f"the mission was uploaded again: {supervisor.actions}"
    assert any("restored mission" in text for text in fleet.texts(1))
    report = fleet.report()
    assert report["collisions_static"] == 0


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_a_killed_ground_station_reattaches_and_nothing_is_done_twice(tmp_path, fleet_factory):
    port = _free_udp_port()
    fleet = fleet_factory(scenario_file(tmp_path, robot_count=2, people=[]), [1, 2], gcs_port=port)
    out = tmp_path / "ground"
    command = [sys.executable, "-m", "ground", "run", "--scenario", str(fleet.scenario), "--key", str(fleet.key_path),
               "--host", "127.0.0.1", "--port", str(port), "--robot-ids", "1,2", "--budget", "300", "--out", str(out),
               "--wall-timeout-s", "400"]
    ground = subprocess.Popen(command, cwd=ROOT, env=ENV, stdout=open(tmp_path / "ground-1.log", "w"),
                              stderr=subprocess.STDOUT)
    try:
        def passed() -> int:
            try:
                return sum(r["passed"] for r in json.loads((out / "plan.json").read_text())["robots"].values())
            except (OSError, ValueError):
                return 0

        _wait(lambda: passed() >= 3, 180, "three items done")
        before = json.loads((out / "plan.json").read_text())
        ground.kill()
        ground.wait(timeout=10)
        time.sleep(1.0)
        ground = subprocess.Popen(command, cwd=ROOT, env=ENV, stdout=open(tmp_path / "ground-2.log", "w"),
                                  stderr=subprocess.STDOUT)
        assert ground.wait(timeout=400) == 0, (tmp_path / "ground-2.log").read_text()[-3000:]
    finally:
        if ground.poll() is None:
            ground.kill()
    log = (tmp_path / "ground-2.log").read_text()
    assert "re-attaching" in log and "uploading" not in log, log[-3000:]
    after = json.loads((out / "plan.json").read_text())
    for rid, robot in after["robots"].items():
        assert robot["mission_id"] == before["robots"][rid]["mission_id"], "a mission was uploaded again"
        assert robot["passed"] == len(robot["items"])
    for proc in fleet.agents.values():  # a clean stop: complete logs
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=20)
    for rid in (1, 2):
        reached = _reached(tmp_path / f"agent-{rid}.mcap")
        assert len(reached) == len(set(reached)), f"robot {rid} reached items twice: {reached}"
    report = fleet.report()
    assert sorted(report["tasks_done"]) == sorted(t for r in after["robots"].values() for t in set(r["tags"]) if t)


def test_the_twin_killed_and_restarted_is_reported_at_once_and_the_mission_goes_on(tmp_path, fleet_factory):
    fleet = fleet_factory(scenario_file(tmp_path, robot_count=1, people=[]), [1])
    items = [MissionItem.waypoint(x, y, 0.5) for x, y in WAYPOINTS[:4]]
    supervisor = FleetSupervisor(fleet.ground, _plan(tmp_path, items), reassign_after_s=1e9, say=lambda text: None)
    _wait(lambda: supervisor.progress(1)[0] >= 1, 120, "an item done", supervisor.step)
    status = fleet.ground.status(1)
    fleet.twin.kill()
    fleet.twin.wait(timeout=10)
    _wait(lambda: status.mode == AgentMode.BRIDGE_LOST, 10, "the heartbeat to say the bridge is lost")
    _wait(lambda: any("bridge lost" in t for t in fleet.texts(1)), 5, "a STATUSTEXT naming the loss")
    assert fleet.agents[1].poll() is None, "the agent must wait for the twin, not exit"
    assert status.mission_total == len(items), "the mission is kept"
    fleet.start_twin("twin-2")
    _wait(lambda: status.mode != AgentMode.BRIDGE_LOST, 60, "the agent to take up the bridge again")
    _wait(supervisor.all_done, 150, "the mission to finish on the new twin", supervisor.step)
    assert any("bridge back" in t for t in fleet.texts(1))


def test_an_agent_that_gives_up_on_its_bridge_exits_non_zero(tmp_path, fleet_factory):
    fleet = fleet_factory(scenario_file(tmp_path, robot_count=1, people=[]), [1],
                          agent_args={1: {"wall-bridge-timeout-s": 3}})
    fleet.twin.kill()
    assert fleet.agents[1].wait(timeout=60) == 4
    assert "no tick from" in fleet.agent_log(1)


def test_a_grab_that_finds_nothing_is_given_up_and_never_reported_reached(tmp_path, fleet_factory):
    fleet = fleet_factory(scenario_file(tmp_path, robot_count=1, people=[]), [1])
    items = [MissionItem.waypoint(1.6, 0.3), MissionItem.gripper(True), MissionItem.waypoint(2.8, 0.2),
             MissionItem.gripper(False), MissionItem.waypoint(2.25, 0.4, 0.5)]  # nothing to grab at (1.6, 0.3)
    fleet.ground.upload_mission(1, items)
    fleet.ground.arm(1)
    fleet.ground.start_mission(1)
    assert fleet.wait_done(1, len(items)), fleet.texts(1)
    _wait(lambda: any("giving up" in t for t in fleet.texts(1)), 5, "the give-up STATUSTEXT")
    text = next(t for t in fleet.texts(1) if "giving up" in t)
    assert "items 1, 2, 3" in text, text
    assert 1 not in fleet.ground.status(1).items_reached and 3 not in fleet.ground.status(1).items_reached
    assert {0, 4} <= fleet.ground.status(1).items_reached
    saved = json.loads((tmp_path / "agent-1.state.json").read_text())
    assert saved["failed"] == [1, 2, 3] and not saved["carrying"]


def test_a_robot_lost_for_good_has_its_tasks_done_by_the_other_and_is_stopped_when_it_comes_back(tmp_path, fleet_factory):
    fleet = fleet_factory(scenario_file(tmp_path, robot_count=2, people=[]), [1, 2])
    mine = [MissionItem.waypoint(0.9, 0.3, 0.5), MissionItem.waypoint(1.6, 0.3, 0.5)]
    theirs = [MissionItem.waypoint(2.25, 0.4, 0.5), MissionItem.waypoint(2.8, 0.2, 0.5), MissionItem.waypoint(2.25, 0.4, 0.5)]
    plan = PlanFile(tmp_path / "plan.json", "warehouse",
                    {1: RobotPlan(mine, ["a", "b"]), 2: RobotPlan(theirs, ["c", "d", "e"])})
    plan.save()
    supervisor = FleetSupervisor(fleet.ground, plan, reassign_after_s=2.0, say=lambda text: None)
    _wait(lambda: fleet.ground.status(2).mode == AgentMode.NAVIGATING, 60, "robot 2 under way", supervisor.step)
    fleet.kill_agent(2)
    _wait(lambda: plan.robots[2].lost_tasks_given, 60, "robot 2's tasks to move", supervisor.step)
    assert [task for _, to, task in supervisor.reassigned] and all(to == 1 for _, to, _ in supervisor.reassigned)
    moved = {task for _, _, task in supervisor.reassigned}
    assert moved and moved <= {"c", "d", "e"}
    fleet.start_agent(2)  # it comes back with its old mission restored: it must not do those tasks too
    _wait(lambda: any("clearing its mission" in what for _, rid, what in supervisor.actions if rid == 2), 90,
          "robot 2's mission to be cleared", supervisor.step)
    _wait(supervisor.all_done, 180, "robot 1 to finish its and robot 2's tasks", supervisor.step)
    assert plan.robots[1].tags[-len(moved):] and set(plan.robots[1].tags) >= moved
    restarted = tmp_path / "agent-2.restart-1.mcap"
    for proc in fleet.agents.values():
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=20)
    assert _reached(restarted) == [], "robot 2 worked on tasks that had gone to robot 1"
