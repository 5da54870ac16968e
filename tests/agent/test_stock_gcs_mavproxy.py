"""Stock MAVProxy drives one agent on the warehouse, with the real twin, from its prompt.

Everything goes through MAVProxy's own commands, typed as a user types them
(``mavproxy_driver``): the prompt's mode name, ``param``, ``wp load`` of a QGC WPL 110 file
drawn in latitude and longitude, ``arm throttle``, ``mode AUTO`` / ``HOLD``, ``rtl``, ``link``.
What MAVProxy prints is asserted as a user reads it; what the robot did is judged from the
twin's ground truth (``truth.mcap``, ``events.jsonl`` and its report) once it has stopped.

One session is flown once per process (the ``flight`` fixture: MAVProxy, twin, agent), its
steps in order, each step's outcome kept; every test reports one step or one ground-truth
claim, so a test's result does not depend on which tests ran before it or on which xdist
worker it lands (a worker that gets any of them flies the session itself). A step whose
precondition failed is skipped with the reason. The twin runs at 5x real time, so that a
HOLD typed at the prompt lands on the leg it is meant for.
"""

from __future__ import annotations

import json
import math
import re
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path

import pytest

pytest.importorskip("MAVProxy")

from mavproxy_driver import Station, mavproxy_station, mavproxy_script  # noqa: E402

from harness import scenario_file  # noqa: E402

if mavproxy_script() is None:
    pytest.skip("MAVProxy is importable but mavproxy.py is not installed", allow_module_level=True)

ROBOT = 1
HOME_CHARGER = (0.12, 0.12)  # dock-west, robot 1's home charger [m]
WAYPOINTS = [(0.35, 0.40), (0.85, 0.30), (0.40, 0.25)]  # world x east, y north [m]: south of shelf-a
CRUISE_MPS = 0.05
PARAMS = ["SYSID_THISMAV", "FS_GCS_ENABLE", "FS_ACTION", "FS_TIMEOUT", "CRUISE_SPEED", "BATT_RESERVE", "BATT_CHRG_TGT",
          "AVOID_STOP_M", "AVOID_YIELD_M", "TELEM_POS_HZ", "TELEM_ATT_HZ", "TELEM_STAT_HZ", "TELEM_BATT_HZ"]
MISSION_STATE_COMPLETE = 5  # MISSION_STATE enum
BATTERY_CHARGING = 7  # MAV_BATTERY_CHARGE_STATE_CHARGING
REACHED_M = 0.03  # the twin must see the robot this close to every waypoint
TWIN_SPEED = 5.0
WP_LINE = re.compile(r"^(\d+) (\d+) (-?\d+\.\d+) (-?\d+\.\d+) (-?\d+\.\d+) p1=")
EARTH_RADIUS_M = 6_378_137.0


@dataclass
class Run:
    """What the mission tests saw at the prompt, for the ground-truth tests at the end."""

    uploaded: list[tuple[float, float]] = field(default_factory=list)  # waypoints as MAVProxy listed them back [m]
    auto_from_ms: int | None = None  # robot (simulation) time when AUTO was seen
    hold_window_ms: tuple[int, int] | None = None  # robot time while the prompt read HOLD
    completed_ms: int | None = None


class Geo:
    """World metres <-> latitude/longitude through the scenario's origin (``models.geo`` when it is
    there, else flat earth around the origin the agent's HOME_POSITION implies)."""

    def __init__(self, scenario: Path, station: Station) -> None:
        self.origin = None
        try:
            from models.scenario import load_scenario

            self.origin = load_scenario(scenario).origin
        except (ImportError, AttributeError):
            home = station.mavproxy.status("HOME_POSITION")  # latitude/longitude [degE7], x north / y east [m]
            lat = int(home["latitude"]) / 1e7 - math.degrees(float(home["x"]) / EARTH_RADIUS_M)
            lon = int(home["longitude"]) / 1e7 - math.degrees(
                float(home["y"]) / (EARTH_RADIUS_M * math.cos(math.radians(lat))))
            self.lat0, self.lon0 = lat, lon

    def to_global(self, x_m: float, y_m: float) -> tuple[float, float]:
        if self.origin is not None:
            return self.origin.to_global(x_m, y_m)
        return (self.lat0 + math.degrees(y_m / EARTH_RADIUS_M),
                self.lon0 + math.degrees(x_m / (EARTH_RADIUS_M * math.cos(math.radians(self.lat0)))))

    def to_local(self, lat_deg: float, lon_deg: float) -> tuple[float, float]:
        if self.origin is not None:
            return self.origin.to_local(lat_deg, lon_deg)
        return (math.radians(lon_deg - self.lon0) * EARTH_RADIUS_M * math.cos(math.radians(self.lat0)),
                math.radians(lat_deg - self.lat0) * EARTH_RADIUS_M)


STEPS: list[tuple[str, object, tuple[str, ...]]] = []  # (name, function(station, run), names it needs)


def step(*needs):
    """Register a step of the session, run in file order by ``flight``, after the steps it ``needs``."""
    def register(function):
        STEPS.append((function.__name__, function, tuple(n.__name__ for n in needs)))
        return function
    return register


@dataclass
class Outcome:
    result: str  # "passed", "failed" or "skipped"
    summary: str = ""  # one line: why it failed or was skipped
    detail: str = ""  # the traceback, with MAVProxy's output when the driver gave up


@dataclass
class Flight:
    station: Station
    run: Run
    outcomes: dict[str, Outcome] = field(default_factory=dict)
    truth: tuple | None = None  # (report, [(robot ms, x, y)], events) once the twin has stopped
    truth_error: str = ""

    def outcome(self, function) -> Outcome:
        return self.outcomes.get(function.__name__, Outcome("failed", "it did not run"))

    def check(self, function) -> None:
        """Pass, fail or skip as that step did."""
        outcome = self.outcome(function)
        if outcome.result == "skipped":
            pytest.skip(outcome.summary)
        if outcome.result == "failed":
            pytest.fail(outcome.detail or outcome.summary, pytrace=False)

    def need(self, *functions) -> tuple:
        """Skip unless those steps passed; the ground truth."""
        for function in functions:
            outcome = self.outcome(function)
            if outcome.result != "passed":
                pytest.skip(f"needs {function.__name__[1:]}, which {outcome.result}: {outcome.summary}")
        if self.truth is None:
            pytest.fail(f"no ground truth from the twin:\n{self.truth_error}", pytrace=False)
        return self.truth


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("mavproxy")
    scenario = scenario_file(tmp, robot_count=1, people=[], clutter=[], tasks=[])
    with mavproxy_station(tmp, scenario, ROBOT, speed=TWIN_SPEED) as station:
        flight = Flight(station, Run())
        for name, function, needs in STEPS:
            blocked = [n for n in needs if flight.outcomes[n].result != "passed"]
            if blocked:
                first = flight.outcomes[blocked[0]]
                why = f"needs {blocked[0][1:]}, which {first.result}" + (f" ({first.summary})" if first.summary else "")
                flight.outcomes[name] = Outcome("skipped", why)
                continue
            try:
                function(station, flight.run)
                flight.outcomes[name] = Outcome("passed")
            except Exception as error:  # kept, and reported by the step's test
                summary = (str(error).strip().splitlines() or [type(error).__name__])[0][:300]
                flight.outcomes[name] = Outcome("failed", summary, traceback.format_exc())
        try:
            flight.truth = _truth(station)
        except Exception:
            flight.truth_error = traceback.format_exc()
        yield flight


def _truth(station):
    """Stop the twin and read its ground truth: (report, [(robot ms, x, y)] of the robot, events)."""
    from mcap.reader import make_reader

    report = station.fleet.report()
    poses = []
    with open(station.fleet.out / "truth.mcap", "rb") as stream:
        for _, _, message in make_reader(stream).iter_messages(topics=[f"/truth/pose/robot/{ROBOT}"]):
            p = json.loads(message.data)["pose"]["position"]
            poses.append((message.log_time // 1_000_000, p["x"], p["y"]))
    events = [json.loads(line) for line in (station.fleet.out / "events.jsonl").read_text().splitlines() if line]
    return report, poses, events


def _robot_ms(station) -> int:
    return int(station.mavproxy.status("LOCAL_POSITION_NED")["time_boot_ms"])


def _position(station) -> tuple[int, float, float]:
    """(robot time [ms], world x, world y [m]) of the last LOCAL_POSITION_NED MAVProxy has."""
    p = station.mavproxy.status("LOCAL_POSITION_NED")
    return int(p["time_boot_ms"]), float(p["y"]), float(p["x"])  # NED: x north, y east


def _position_after(station, robot_ms: int) -> tuple[int, float, float] | None:
    position = _position(station)
    return position if position[0] >= robot_ms else None


def _distance_from(station, x_m: float, y_m: float) -> float:
    _, x, y = _position(station)
    return math.hypot(x - x_m, y - y_m)


def _fetch(mp, name: str) -> float:
    """``param fetch NAME``: the value the robot answers with (not MAVProxy's cached one)."""
    return float(mp.command(f"param fetch {name}", rf"^{name} = (\S+)", 10).group(1))


def _mission_current(station) -> dict[str, str]:
    return station.mavproxy.status("MISSION_CURRENT")


def _wait(condition, timeout_s: float, what: str, station, every_s: float = 0.2):
    deadline = time.monotonic() + timeout_s
    while True:
        value = condition()
        if value:
            return value
        if time.monotonic() >= deadline:
            raise AssertionError(f"timed out after {timeout_s:g} s waiting for {what}\n{station.mavproxy.tail()}")
        time.sleep(every_s)


# -- connecting ------------------------------------------------------------------------------------


@step()
def _connect(station, run):
    mp = station.mavproxy
    heartbeat = mp.status("HEARTBEAT")
    assert int(heartbeat["type"]) == 10, heartbeat  # MAV_TYPE_GROUND_ROVER
    assert int(heartbeat["autopilot"]) == 3, heartbeat  # MAV_AUTOPILOT_ARDUPILOTMEGA: MAVProxy's Rover table
    assert int(heartbeat["base_mode"]) & 128 == 0, heartbeat  # disarmed
    assert mp.mode() == "MANUAL", mp.tail()


def test_mavproxy_connects_and_its_prompt_reads_manual_while_disarmed(flight):
    flight.check(_connect)


# -- parameters ------------------------------------------------------------------------------------


@step()
def _param_fetch(station, run):
    mp = station.mavproxy
    count = int(mp.command("param fetch", r"Received (\d+) parameters", 30).group(1))
    assert count >= len(PARAMS)
    for name in PARAMS:
        mp.command(f"param show {name}", rf"^{name}\s+-?\d", 5)
    speed = float(mp.command("param show CRUISE_SPEED", r"^CRUISE_SPEED\s+(\S+)", 5).group(1))
    assert 0.02 <= speed <= 0.128


def test_param_fetch_gets_every_parameter_and_param_show_shows_cruise_speed(flight):
    flight.check(_param_fetch)


@step(_param_fetch)
def _param_set_out_of_range(station, run):
    mp = station.mavproxy
    before = _fetch(mp, "CRUISE_SPEED")
    # MAVProxy sends PARAM_SET three times a second apart, then gives up on the value it got back.
    mp.command("param set CRUISE_SPEED 0.5", r"Failed to set CRUISE_SPEED to 0\.5", 15)
    after = _fetch(mp, "CRUISE_SPEED")
    assert after == pytest.approx(before, abs=1e-6)


def test_an_out_of_range_param_set_is_refused_and_the_value_kept(flight):
    flight.check(_param_set_out_of_range)


@step(_param_fetch)
def _param_set_cruise_speed(station, run):
    mp = station.mavproxy
    mp.send(f"param set CRUISE_SPEED {CRUISE_MPS}")  # prints nothing when accepted
    # MAVProxy queues the PARAM_SET for its idle loop, so a read typed at once may overtake it
    _wait(lambda: abs(_fetch(mp, "CRUISE_SPEED") - CRUISE_MPS) < 1e-6, 10, "CRUISE_SPEED read back as set", station,
          every_s=0.5)
    shown = float(mp.command("param show CRUISE_SPEED", r"^CRUISE_SPEED\s+(\S+)", 5).group(1))
    assert shown == pytest.approx(CRUISE_MPS, abs=1e-6)  # the robot's drive is judged by the twin at the end


def test_param_set_cruise_speed_is_read_back_from_the_robot(flight):
    flight.check(_param_set_cruise_speed)


# -- a mission drawn in latitude and longitude ----------------------------------------------------------


def _write_wpl(path: Path, geo: Geo) -> list[tuple[float, float]]:
    """A QGC WPL 110 file: item 0 home (ArduPilot's convention), then the waypoints in
    MAV_FRAME_GLOBAL_RELATIVE_ALT (3); the (lat, lon) written."""
    home = geo.to_global(*HOME_CHARGER)
    rows = [(0, 1, 0, 16, *home)]  # seq, current, frame GLOBAL, NAV_WAYPOINT, lat, lon
    points = [geo.to_global(x, y) for x, y in WAYPOINTS]
    rows += [(i + 1, 0, 3, 16, lat, lon) for i, (lat, lon) in enumerate(points)]
    lines = ["QGC WPL 110"] + ["\t".join([str(seq), str(cur), str(frame), str(cmd), "0", "0", "0", "0",
                                          f"{lat:.8f}", f"{lon:.8f}", "0", "1"])
                               for seq, cur, frame, cmd, lat, lon in rows]
    path.write_text("\n".join(lines) + "\n")
    return points


def _near_e7(line: re.Match, lat_deg: float, lon_deg: float) -> bool:
    """A ``wp list`` line's lat/lon within 2.5e-7 deg (MAVProxy truncates them to 1e-7 deg going up: ~1 cm)."""
    return abs(float(line.group(3)) - lat_deg) < 2.5e-7 and abs(float(line.group(4)) - lon_deg) < 2.5e-7


@step()
def _wp_load_and_list(station, run):
    mp = station.mavproxy
    geo = Geo(station.scenario, station)
    path = station.scenario.with_name("warehouse.waypoints")
    points = _write_wpl(path, geo)
    since = mp.send(f"wp load {path}")
    mp.expect(rf"Loaded {len(points) + 1} waypoints from", 10, since)
    ack = mp.expect(r"Got MISSION_ACK: TYPE_MISSION: (\w+)", 15, since).group(1)
    assert ack == "ACCEPTED", mp.tail()

    since = mp.send("wp list")
    mp.expect(rf"Requesting {len(points) + 1} waypoints", 10, since)
    _wait(lambda: len(mp.matches(WP_LINE.pattern, since)) >= len(points) + 1, 15, "wp list's lines", station)
    home, *items = mp.matches(WP_LINE.pattern, since)[: len(points) + 1]
    # item 0 of a download is the robot's home, its charger (ArduPilot: HOME_POSITION)
    home_lat, home_lon = geo.to_global(*HOME_CHARGER)
    assert _near_e7(home, home_lat, home_lon), home.group(0)
    for (lat, lon), item in zip(points, items):
        command, frame = int(item.group(1)), int(item.group(2))
        assert (command, frame) == (16, 3), item.group(0)  # the frame it was drawn in comes back
        assert _near_e7(item, lat, lon), item.group(0)
    run.uploaded = [geo.to_local(float(m.group(3)), float(m.group(4))) for m in items]
    for (x, y), (wx, wy) in zip(run.uploaded, WAYPOINTS):
        assert math.hypot(x - wx, y - wy) < 0.02, (x, y, wx, wy)


def test_wp_load_of_a_global_mission_is_accepted_and_wp_list_shows_it_back(flight):
    flight.check(_wp_load_and_list)


# -- flying it -------------------------------------------------------------------------------------------


@step(_wp_load_and_list)
def _arm_and_auto(station, run):
    mp = station.mavproxy
    since = mp.send("arm throttle")
    mp.expect(r"Got COMMAND_ACK: COMPONENT_ARM_DISARM: ACCEPTED", 10, since)
    mp.expect(r"^ARMED", 10, since)
    assert mp.mode() == "MANUAL"  # armed, doing nothing
    mp.command("mode AUTO", r"Got COMMAND_ACK: DO_SET_MODE: ACCEPTED", 10)
    mp.wait_mode("AUTO", 10)
    run.auto_from_ms = _robot_ms(station)
    # MISSION_CURRENT counts the mission from 1 (item 0 is home): it moves on to item 2 once item 1 is reached
    _wait(lambda: int(_mission_current(station)["seq"]) >= 2, 60, "MISSION_CURRENT.seq 2 (item 1 reached)", station)


def test_arm_throttle_and_mode_auto_start_the_mission(flight):
    flight.check(_arm_and_auto)


@step(_arm_and_auto)
def _hold_and_resume(station, run):
    mp = station.mavproxy
    mp.command("mode HOLD", r"Got COMMAND_ACK: DO_SET_MODE: ACCEPTED", 10)
    mp.wait_mode("HOLD", 10)
    shown_ms = _robot_ms(station)
    # a pose sampled as the mode changed may predate the stop: judge from half a second on
    t0, x0, y0 = _wait(lambda: _position_after(station, shown_ms + 500), 30, "0.5 s in HOLD", station, every_s=0.05)
    current = _mission_current(station)
    seq0 = int(current["seq"])
    assert int(current.get("mission_state", 0)) != MISSION_STATE_COMPLETE, \
        f"the mission ended before HOLD took effect (the twin ran too fast for this test): {current}"
    track = [(t0, x0, y0)]

    def two_seconds_later():
        track.append(_position(station))
        return track[-1] if track[-1][0] - t0 >= 2000 else None

    t1, x1, y1 = _wait(two_seconds_later, 30, "2 s of robot time in HOLD", station, every_s=0.05)
    drift = max(math.hypot(x - x0, y - y0) for _, x, y in track)
    assert drift < 0.005, f"moved {drift:.4f} m in HOLD: " + ", ".join(f"{t} ms ({x:.4f}, {y:.4f})"
                                                                      for t, x, y in track)
    assert int(_mission_current(station)["seq"]) == seq0, "the mission went on in HOLD"
    assert mp.mode() == "HOLD"
    run.hold_window_ms = (t0, t1)

    mp.command("mode AUTO", r"Got COMMAND_ACK: DO_SET_MODE: ACCEPTED", 10)
    mp.wait_mode("AUTO", 10)
    _wait(lambda: _distance_from(station, x1, y1) > 0.02, 30, "the robot to move again after mode AUTO", station)

    def complete():
        current = _mission_current(station)
        return current if int(current.get("mission_state", 0)) == MISSION_STATE_COMPLETE else None

    done = _wait(complete, 120, "MISSION_CURRENT.mission_state COMPLETE", station)
    assert int(done["seq"]) == len(WAYPOINTS) and int(done["total"]) == len(WAYPOINTS), done
    run.completed_ms = _robot_ms(station)
    assert mp.mode() == "MANUAL"  # armed and running nothing


def test_mode_hold_stops_the_robot_and_mode_auto_resumes_to_the_end(flight):
    flight.check(_hold_and_resume)


@step(_arm_and_auto)
def _rtl(station, run):
    mp = station.mavproxy
    # charge to full once docked, so that DOCK lasts long enough to be seen (the robot is at ~90 %)
    mp.send("param set BATT_CHRG_TGT 100")
    _wait(lambda: _fetch(mp, "BATT_CHRG_TGT") == 100.0, 10, "BATT_CHRG_TGT read back as 100", station, every_s=0.5)
    mp.command("rtl", r"Got COMMAND_ACK: DO_SET_MODE: ACCEPTED", 10)  # MAVProxy's rtl is DO_SET_MODE RTL (11)
    mp.wait_mode("RTL", 10)
    mp.wait_mode("DOCK", 90, every_s=0.5)


def test_rtl_returns_to_the_home_charger_and_docks(flight):
    flight.check(_rtl)


@step()
def _link(station, run):
    found = station.mavproxy.command("link", r"link 1 (\w+) \((\d+) packets, .*?(\d+) lost, ([\d.]+)% loss(.*)\)",
                                     10)
    status, packets, lost, loss_pct, rest = found.groups()
    assert status == "OK" and int(packets) > 50, found.group(0)
    assert float(loss_pct) < 0.5, found.group(0)  # loopback: ~0; a sequence counter not per link shows as loss
    signing = re.search(r"unsigned (\d+) reject (\d+)", rest)
    assert signing is None or signing.group(2) == "0", found.group(0)


def test_link_reports_no_packet_loss(flight):
    flight.check(_link)


@step(_rtl)
def _disarm(station, run):
    mp = station.mavproxy
    # DOCK covers docking (moving: disarm is refused) and charging; BATTERY_STATUS says which. The
    # battery may say CHARGING a moment before the robot has finished docking: type it again then.
    _wait(lambda: int(mp.status("BATTERY_STATUS")["charge_state"]) == BATTERY_CHARGING, 60,
          "BATTERY_STATUS.charge_state CHARGING", station, every_s=0.5)

    def disarmed():
        return mp.command("disarm", r"Got COMMAND_ACK: COMPONENT_ARM_DISARM: (\w+)", 10).group(1) == "ACCEPTED"

    since = mp.mark()
    _wait(disarmed, 20, "disarm ACCEPTED while charging", station, every_s=1.0)
    mp.expect(r"^DISARMED", 10, since)
    mp.wait_mode("MANUAL", 10)


def test_disarm_leaves_the_robot_idle_in_manual(flight):
    flight.check(_disarm)


# -- what the twin saw -------------------------------------------------------------------------------


def test_truth_the_mission_reached_every_waypoint_in_order(flight):
    report, poses, _ = flight.need(_hold_and_resume)
    t = flight.run.auto_from_ms
    for i, (wx, wy) in enumerate(flight.run.uploaded, 1):
        near = [(ms, math.hypot(x - wx, y - wy)) for ms, x, y in poses if ms >= t]
        closest = min((d for _, d in near), default=math.inf)
        assert closest <= REACHED_M, f"waypoint {i} ({wx:.3f}, {wy:.3f}): closest {closest:.3f} m after the one before"
        t = next(ms for ms, d in near if d <= REACHED_M)
    assert report["collisions_static"] == 0, report


def test_truth_the_robot_drove_at_the_cruise_speed_it_was_given(flight):
    _, poses, _ = flight.need(_param_set_cruise_speed, _hold_and_resume)
    window = [(ms, x, y) for ms, x, y in poses if flight.run.auto_from_ms <= ms <= flight.run.completed_ms]
    speeds = []  # over 1 s of robot time
    for i, (ms, x, y) in enumerate(window):
        later = next(((m2, x2, y2) for m2, x2, y2 in window[i:] if m2 - ms >= 1000), None)
        if later is not None:
            speeds.append(math.hypot(later[1] - x, later[2] - y) / ((later[0] - ms) / 1000))
    assert speeds, "no poses in the mission window"
    assert max(speeds) <= CRUISE_MPS * 1.2, f"fastest 1 s: {max(speeds):.3f} m/s with CRUISE_SPEED {CRUISE_MPS}"
    assert sorted(speeds)[int(0.8 * len(speeds))] >= CRUISE_MPS * 0.5, "it hardly moved"


def test_truth_the_robot_stood_still_in_hold(flight):
    _, poses, _ = flight.need(_hold_and_resume)
    t0, t1 = flight.run.hold_window_ms
    held = [(x, y) for ms, x, y in poses if t0 <= ms <= t1]
    assert len(held) > 10, f"{len(held)} poses in the hold window {t0}..{t1} ms"
    drift = max(math.hypot(x - held[0][0], y - held[0][1]) for x, y in held)
    assert drift < 0.005, f"moved {drift:.4f} m while in HOLD"


def test_truth_rtl_ended_on_the_home_charger_charging(flight):
    report, _, events = flight.need(_rtl)
    robot = report["robots"][str(ROBOT)]
    assert math.hypot(robot["x_m"] - HOME_CHARGER[0], robot["y_m"] - HOME_CHARGER[1]) < 0.04, robot
    assert any(e["kind"] == "charge_start" and e["robot_id"] == ROBOT and e["other"] == "dock-west"
               for e in events), events[-10:]
