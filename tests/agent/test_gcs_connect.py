"""A stock GCS connects: plain pymavlink ``mavutil``, talking to an agent process as QGroundControl,
MAVProxy or a MAVSDK script would talk to ArduPilot Rover.

The agent is a real ``python -m agent --bridge none`` process (it holds its start pose, no twin);
the ground is ``mavutil.mavlink_connection("udpin:127.0.0.1:0")`` in this process, system 255,
component 190, signing as ``mavutil`` signs. One agent serves the module; a test that changes
the vehicle (armed, mode, home, cruise speed, telemetry rates) puts it back before it ends.
The lossy-link test starts its own agent behind ``ground.station.netem.NetemProxy``.
"""

from __future__ import annotations

import contextlib
import importlib.metadata
import math
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Callable, Iterator

import pytest

# mavutil picks MAVLink 1 or 2 from the environment when it is first imported (a stock GCS script
# sets MAVLINK20 first). Set it for that import only; if another test module imported mavutil
# before us as MAVLink 1, load the MAVLink 2 dialect again, as mavutil's own auto-switch does.
_mavlink20_before = os.environ.get("MAVLINK20")
os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

if mavutil.mavlink.WIRE_PROTOCOL_VERSION != "2.0":
    mavutil.set_dialect(mavutil.current_dialect)
if _mavlink20_before is None:
    del os.environ["MAVLINK20"]

from ground.station.netem import Impairment, NetemProxy  # noqa: E402
from models.fleet import DEFAULT_STREAMS_HZ, AgentMode, RoverMode  # noqa: E402
from models.mavlink_io import ProtocolVersion  # noqa: E402
from models.scenario import load_scenario  # noqa: E402
from models.signing import SigningKey  # noqa: E402

mav = mavutil.mavlink
# pymavlink 2.4.50 has no PROTOCOL_VERSION in any dialect; mavutil's dialect ("all") is not the
# ``common`` one models.mavlink_io registers it into, so a GCS that wants it registers it itself.
mav.mavlink_map.setdefault(ProtocolVersion.id, ProtocolVersion)

ROOT = Path(__file__).resolve().parents[2]
ENV = dict(os.environ, PYTHONPATH=str(ROOT))
ROBOT = 1  # warehouse robot 1: starts at (0.45, 0.85) m facing east, home charger dock-west
AGENT = (ROBOT, mav.MAV_COMP_ID_AUTOPILOT1)
SCENARIO = load_scenario("warehouse")
ORIGIN = SCENARIO.origin
CHARGER = {c.id: c.pose for c in SCENARIO.chargers}
START = SCENARIO.robot(ROBOT).start
STARTUP_TIMEOUT_S = 15.0  # [s] a python -m agent start on a loaded machine
TIMEOUT_S = 3.0  # [s] for an answer from a running agent
PERIODIC_TIMEOUT_S = 3.5  # [s] for a 1 Hz stream
SENSORS = {  # SYS_STATUS bits this robot can back: its wheels, battery, positioning (as GPS), heading, IR ring
    "MOTOR_OUTPUTS": mav.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS, "BATTERY": mav.MAV_SYS_STATUS_SENSOR_BATTERY,
    "GPS": mav.MAV_SYS_STATUS_SENSOR_GPS, "AHRS": mav.MAV_SYS_STATUS_AHRS,
    "PROXIMITY": mav.MAV_SYS_STATUS_SENSOR_PROXIMITY,
}


def e7(pose) -> tuple[int, int]:
    """A world pose's (latitude, longitude) [1e-7 deg] through the scenario's origin."""
    return ORIGIN.to_global_e7(pose.x_m, pose.y_m)


class Gcs:
    """The ground station. Every message received is kept in ``log``, so an answer that came
    before the one waited for (a ``HOME_POSITION`` before its ``COMMAND_ACK``) is still found."""

    def __init__(self, key: SigningKey | None) -> None:
        self.conn = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=255, source_component=190)
        if key is not None:
            self.conn.setup_signing(key.secret, sign_outgoing=True)
        self.log: list = []
        self.agent: subprocess.Popen | None = None
        self.agent_log: Path | None = None
        self._next_beat_s = 0.0

    @property
    def port(self) -> int:
        return self.conn.port.getsockname()[1]

    def beat(self) -> None:
        """A GCS heartbeat at 1 Hz (before the agent has been heard, there is nobody to send it to)."""
        if time.monotonic() >= self._next_beat_s and self.conn.last_address is not None:
            self._next_beat_s = time.monotonic() + 1.0
            self.conn.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    def recv(self):
        """The next message from the agent, or None after a short wait."""
        self.beat()
        message = self.conn.recv_match(blocking=True, timeout=0.05)
        if message is not None and message.get_type() != "BAD_DATA":
            self.log.append(message)
            return message
        return None

    def mark(self) -> int:
        return len(self.log)

    def expect(self, kind: str | tuple[str, ...], what: str, where: Callable = lambda m: True,
               since: int | None = None, timeout_s: float = TIMEOUT_S):
        """The first ``kind`` message (from ``since`` in the log on, else from now on) that ``where`` accepts."""
        return self.find(kind, what, where, since, timeout_s)[1]

    def find(self, kind: str | tuple[str, ...], what: str, where: Callable = lambda m: True,
             since: int | None = None, timeout_s: float = TIMEOUT_S) -> tuple[int, object]:
        """As ``expect``, with the message's place in the log."""
        kinds = (kind,) if isinstance(kind, str) else kind
        index = self.mark() if since is None else since
        deadline = time.monotonic() + timeout_s
        while True:
            while index < len(self.log):
                message = self.log[index]
                if message.get_type() in kinds and where(message):
                    return index, message
                index += 1
            if time.monotonic() > deadline:
                break
            self.recv()
        last = next((m for m in reversed(self.log) if m.get_type() in kinds), None)
        raise AssertionError(f"no {'/'.join(kinds)} {what} within {timeout_s:g} s (the last one: {last})"
                             f"{self._agent_state()}")

    def expect_text(self, what: str, where: Callable[[str], bool], since: int, timeout_s: float = TIMEOUT_S) -> str:
        """A ``STATUSTEXT`` (its chunks joined, as MAVProxy and QGroundControl join them) that ``where`` accepts."""
        deadline = time.monotonic() + timeout_s
        while True:
            texts = statustexts(self.log[since:])
            found = next((text for text in texts if where(text)), None)
            if found is not None:
                return found
            if time.monotonic() > deadline:
                raise AssertionError(f"no STATUSTEXT {what} within {timeout_s:g} s; texts: {texts}"
                                     f"{self._agent_state()}")
            self.recv()

    def _agent_state(self) -> str:
        if self.agent is None or self.agent.poll() is None:
            return ""
        text = self.agent_log.read_text()[-1500:] if self.agent_log and self.agent_log.exists() else ""
        return f"; the agent exited with {self.agent.returncode}: {text}"

    def command_long(self, command: int, *params: float):
        """Send a ``COMMAND_LONG`` to the agent; its ``COMMAND_ACK``."""
        mark = self.mark()
        values = list(params) + [0.0] * (7 - len(params))
        self.conn.mav.command_long_send(ROBOT, AGENT[1], command, 0, *values)
        return self._ack(command, mark)

    def command_int(self, command: int, *params: float, x: int = 0, y: int = 0, z: float = 0.0,
                    frame: int = mav.MAV_FRAME_GLOBAL):
        """Send a ``COMMAND_INT`` (params 1-4, x, y [1e-7 deg in a global frame], z); its ``COMMAND_ACK``."""
        mark = self.mark()
        values = list(params) + [0.0] * (4 - len(params))
        self.conn.mav.command_int_send(ROBOT, AGENT[1], frame, command, 0, 0, *values, x, y, z)
        return self._ack(command, mark)

    def _ack(self, command: int, mark: int):
        ack = self.expect("COMMAND_ACK", f"for command {command}", lambda m: m.command == command, since=mark)
        assert (ack.target_system, ack.target_component) == (255, 190), f"ACK not addressed to us: {ack}"
        return ack

    def heartbeat(self, what: str, where: Callable, since: int | None = None):
        return self.expect("HEARTBEAT", what, lambda m: m.get_srcSystem() == ROBOT and where(m), since=since)

    def close(self) -> None:
        self.conn.close()


def statustexts(messages: list) -> list[str]:
    """The texts in ``messages``: a ``STATUSTEXT`` with id 0 is whole, others are chunks of the text with that id."""
    texts, chunks = [], {}
    for m in messages:
        if m.get_type() != "STATUSTEXT":
            continue
        if m.id == 0:
            texts.append(m.text)
        else:
            chunks.setdefault(m.id, {})[m.chunk_seq] = m.text
    texts += ["".join(parts[k] for k in sorted(parts)) for parts in chunks.values()]
    return texts


@contextlib.contextmanager
def agent_process(gcs: Gcs, tmp: Path, gcs_port: int, *args: str) -> Iterator[subprocess.Popen]:
    """``python -m agent --bridge none`` sending to ``gcs_port`` while the block runs (its first heartbeat
    waited for); its stderr goes to a log in ``tmp``, quoted if it dies."""
    gcs.agent_log = tmp / f"agent-{gcs_port}.log"
    with open(gcs.agent_log, "w") as log:
        gcs.agent = subprocess.Popen(
            [sys.executable, "-m", "agent", "--id", str(ROBOT), "--scenario", "warehouse", "--bridge", "none",
             "--gcs", f"udpout:127.0.0.1:{gcs_port}", "--failsafe", "off", "--log", "none", "--params", "none",
             "--state", "none", "--wall-duration-s", "120", *args],
            cwd=ROOT, env=ENV, stdout=subprocess.DEVNULL, stderr=log)
    try:
        gcs.expect("HEARTBEAT", "from the agent after its start", timeout_s=STARTUP_TIMEOUT_S)
        yield gcs.agent
    finally:
        gcs.agent.terminate()
        try:
            gcs.agent.wait(timeout=5)
        except subprocess.TimeoutExpired:
            gcs.agent.kill()
            gcs.agent.wait()


@pytest.fixture(scope="module")
def gcs(tmp_path_factory) -> Iterator[Gcs]:
    """A signing GCS and the one agent it talks to, for the whole module."""
    tmp = tmp_path_factory.mktemp("gcs-connect")
    SigningKey.generate().save(tmp / "fleet.key")
    key = SigningKey.load(tmp / "fleet.key")
    with contextlib.closing(Gcs(key)) as ground, \
            agent_process(ground, tmp, ground.port, "--key", str(tmp / "fleet.key")):
        yield ground


# -- sequence numbers -----------------------------------------------------------------------


def agent_packets(gcs: Gcs, duration_s: float, max_packets: int) -> list:
    """Every packet from the agent for ``duration_s`` or until ``max_packets``."""
    out = []
    deadline = time.monotonic() + duration_s
    while time.monotonic() < deadline and len(out) < max_packets:
        message = gcs.recv()
        if message is not None and (message.get_srcSystem(), message.get_srcComponent()) == AGENT:
            out.append(message)
    return out


def seq_loss(previous: int | None, seqs: list[int]) -> tuple[int, list[tuple[int, int]]]:
    """Packets lost as a GCS counts them from ``seq`` (each step of k mod 256 means k - 1 lost; a repeated
    seq reads as 255 lost), and the steps that were not +1."""
    lost, odd = 0, []
    for seq in seqs:
        if previous is not None:
            step = (seq - previous) % 256
            if step != 1:
                lost += (step - 1) % 256
                odd.append((previous, seq))
        previous = seq
    return lost, odd


def raise_rates(gcs: Gcs, rate_hz: int, times: int = 1) -> None:
    """Every stream at ``rate_hz`` (legacy ``REQUEST_DATA_STREAM``, as MAVProxy and Mission Planner ask)."""
    for _ in range(times):
        gcs.conn.mav.request_data_stream_send(ROBOT, AGENT[1], mav.MAV_DATA_STREAM_ALL, rate_hz, 1)
        agent_packets(gcs, 0.15, 10_000)


def restore_rates(gcs: Gcs) -> None:
    """Back to the default rates: ``SET_MESSAGE_INTERVAL`` with interval 0 means the default."""
    for msg_id in DEFAULT_STREAMS_HZ:
        ack = gcs.command_long(mav.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 0)
        assert ack.result == mav.MAV_RESULT_ACCEPTED, f"SET_MESSAGE_INTERVAL({msg_id}, 0): {ack}"


def pymavlink_counters(gcs: Gcs) -> tuple[int, int, int | None]:
    return gcs.conn.mav_loss, gcs.conn.mav_count, gcs.conn.last_seq.get(AGENT)


def test_sequence_numbers_advance_by_one_on_a_clean_link(gcs):
    raise_rates(gcs, 50)
    try:
        loss_before, count_before, previous = pymavlink_counters(gcs)
        packets = agent_packets(gcs, 30.0, 800)  # 2 s at these rates; the deadline only stops a stuck agent
        loss_after, count_after, _ = pymavlink_counters(gcs)
    finally:
        restore_rates(gcs)
    seqs = [m.get_seq() for m in packets]
    assert len(packets) == 800, f"only {len(packets)} packets in 30 s after asking for 50 Hz streams"
    lost, odd = seq_loss(previous, seqs)
    assert lost / (lost + len(seqs)) <= 0.005, f"{lost} lost of {lost + len(seqs)} on loopback; steps {odd[:10]}"
    assert not [step for step in odd if step[0] == step[1]], f"seq stood still: {odd[:10]}"
    assert any(a == 255 and b == 0 for a, b in zip(seqs, seqs[1:])), f"no 255 -> 0 wrap in {len(seqs)} packets"
    assert (loss_after - loss_before, count_after - count_before) == (lost, len(seqs)), \
        "pymavlink's own mav_loss / mav_count disagree with the seq gaps"


def test_a_lossy_link_reads_as_its_loss_rate_from_the_sequence_gaps(tmp_path):
    drop = 0.2
    with contextlib.closing(Gcs(None)) as ground, \
            NetemProxy(("127.0.0.1", ground.port), Impairment(drop=drop), seed=11) as proxy, \
            agent_process(ground, tmp_path, proxy.port, "--insecure"):
        raise_rates(ground, 50, times=3)  # the request crosses the lossy link too
        loss_before, count_before, previous = pymavlink_counters(ground)
        link_before = (proxy.counters.upstream.received, proxy.counters.upstream.dropped)
        packets = agent_packets(ground, 30.0, 800)  # 2.5 s at these rates; the deadline only stops a stuck agent
        link_after = (proxy.counters.upstream.received, proxy.counters.upstream.dropped)
        loss_after, count_after, _ = pymavlink_counters(ground)
    assert len(packets) == 800, f"only {len(packets)} packets in 30 s after asking for 50 Hz streams"
    lost, odd = seq_loss(previous, [m.get_seq() for m in packets])
    loss = lost / (lost + len(packets))
    assert abs(loss - drop) <= 0.05, f"loss from seq gaps {loss:.1%} with {drop:.0%} dropped ({len(packets)} received)"
    assert not [step for step in odd if (step[1] - step[0]) % 256 > 20], f"implausible gaps: {odd[:10]}"
    assert (loss_after - loss_before, count_after - count_before) == (lost, len(packets)), \
        "pymavlink's own mav_loss / mav_count disagree with the seq gaps"
    sent, dropped = link_after[0] - link_before[0], link_after[1] - link_before[1]
    assert abs(loss - dropped / sent) <= 0.03, f"seq says {loss:.1%} lost, the proxy dropped {dropped}/{sent}"


# -- heartbeat and modes ----------------------------------------------------------------------


def test_heartbeat_is_ardupilot_rovers_with_the_agent_mode_before_it(gcs):
    index, hb = gcs.find("HEARTBEAT", "(periodic)", lambda m: m.get_srcSystem() == ROBOT, since=gcs.mark(),
                         timeout_s=PERIODIC_TIMEOUT_S)
    assert hb.type == mav.MAV_TYPE_GROUND_ROVER, hb
    assert hb.autopilot == mav.MAV_AUTOPILOT_ARDUPILOTMEGA, hb
    assert hb.custom_mode == RoverMode.MANUAL and hb.base_mode & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, hb
    assert not hb.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED, hb
    assert gcs.conn.flightmode == "MANUAL", gcs.conn.flightmode  # pymavlink's own Rover mode table
    before = gcs.log[index - 1]
    assert before.get_type() == "NAMED_VALUE_INT" and before.name == "AGENT_MODE", \
        f"the packet before the heartbeat is {before}"
    assert before.get_seq() == (hb.get_seq() - 1) % 256 and before.value == AgentMode.IDLE, before


def test_set_mode_message_is_answered_with_a_command_ack_for_command_11(gcs):
    mark = gcs.mark()
    try:
        gcs.conn.mav.set_mode_send(ROBOT, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, RoverMode.HOLD)
        ack = gcs.expect("COMMAND_ACK", "for SET_MODE (11)", lambda m: m.command == mav.MAVLINK_MSG_ID_SET_MODE,
                         since=mark)
        assert ack.result == mav.MAV_RESULT_ACCEPTED, ack
        gcs.heartbeat("in HOLD", lambda m: m.custom_mode == RoverMode.HOLD, since=mark)
        assert gcs.conn.flightmode == "HOLD", gcs.conn.flightmode
    finally:
        mark = gcs.mark()
        gcs.conn.mav.set_mode_send(ROBOT, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, RoverMode.MANUAL)
        gcs.heartbeat("back in MANUAL", lambda m: m.custom_mode == RoverMode.MANUAL, since=mark)


# -- COMMAND_INT ------------------------------------------------------------------------------


def home_position(gcs: Gcs, what: str, since: int, charger: str):
    """The ``HOME_POSITION`` since ``since``, checked to be ``charger`` on the map and in local NED."""
    home = gcs.expect("HOME_POSITION", what, since=since)
    pose = CHARGER[charger]
    lat, lon = e7(pose)
    assert abs(home.latitude - lat) <= 2 and abs(home.longitude - lon) <= 2, \
        f"HOME_POSITION ({home.latitude}, {home.longitude}) is not {charger} ({lat}, {lon})"
    assert (home.x, home.y, home.z) == pytest.approx((pose.y_m, pose.x_m, 0.0), abs=1e-3), f"{charger} in NED: {home}"
    return home


def test_command_int_does_what_command_long_does(gcs):
    cruise = None
    try:
        mark = gcs.mark()
        ack = gcs.command_int(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert ack.result == mav.MAV_RESULT_ACCEPTED, ack
        gcs.heartbeat("armed", lambda m: m.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED, since=mark)
        assert gcs.conn.motors_armed()

        mark = gcs.mark()
        ack = gcs.command_int(mav.MAV_CMD_DO_SET_MODE, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, RoverMode.HOLD)
        assert ack.result == mav.MAV_RESULT_ACCEPTED, ack
        gcs.heartbeat("in HOLD", lambda m: m.custom_mode == RoverMode.HOLD, since=mark)
        assert gcs.conn.flightmode == "HOLD", gcs.conn.flightmode

        ack = gcs.command_int(mav.MAV_CMD_NAV_TAKEOFF)
        assert ack.result == mav.MAV_RESULT_UNSUPPORTED, ack

        gcs.conn.param_fetch_one("CRUISE_SPEED")
        cruise = gcs.expect("PARAM_VALUE", "CRUISE_SPEED", lambda m: m.param_id == "CRUISE_SPEED").param_value
        mark = gcs.mark()
        ack = gcs.command_int(mav.MAV_CMD_DO_CHANGE_SPEED, 1, 0.06, -1)  # ground speed 0.06 m/s, throttle unchanged
        assert ack.result == mav.MAV_RESULT_ACCEPTED, ack
        gcs.conn.param_fetch_one("CRUISE_SPEED")
        value = gcs.expect("PARAM_VALUE", "CRUISE_SPEED", lambda m: m.param_id == "CRUISE_SPEED", since=mark)
        assert value.param_value == pytest.approx(0.06), value

        lat, lon = e7(CHARGER["dock-east"])  # robot 1's home is dock-west: move it to the other charger
        mark = gcs.mark()
        ack = gcs.command_int(mav.MAV_CMD_DO_SET_HOME, 0, frame=mav.MAV_FRAME_GLOBAL_INT, x=lat, y=lon)
        assert ack.result == mav.MAV_RESULT_ACCEPTED, ack
        home_position(gcs, "after DO_SET_HOME (COMMAND_INT) to dock-east", mark, "dock-east")

        mark = gcs.mark()  # param1 = 1: here; the charger nearest the robot's start is dock-west
        ack = gcs.command_long(mav.MAV_CMD_DO_SET_HOME, 1)
        assert ack.result == mav.MAV_RESULT_ACCEPTED, ack
        home_position(gcs, "after DO_SET_HOME (COMMAND_LONG, current position)", mark, "dock-west")
    finally:
        if cruise is not None:
            gcs.command_long(mav.MAV_CMD_DO_CHANGE_SPEED, 1, cruise, -1)
        gcs.command_long(mav.MAV_CMD_DO_SET_MODE, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, RoverMode.MANUAL)
        gcs.command_long(mav.MAV_CMD_COMPONENT_ARM_DISARM, 0)
        mark = gcs.mark()
        gcs.command_long(mav.MAV_CMD_DO_SET_HOME, 1)
        gcs.expect("HOME_POSITION", "after the reset of home", since=mark)  # it follows the ACK: none left in flight


# -- home, position, status -------------------------------------------------------------------


def test_home_position_is_the_home_charger_on_the_map(gcs):
    mark = gcs.mark()
    ack = gcs.command_long(mav.MAV_CMD_GET_HOME_POSITION)
    assert ack.result == mav.MAV_RESULT_ACCEPTED, ack
    home = home_position(gcs, "after MAV_CMD_GET_HOME_POSITION", mark, "dock-west")
    assert home.altitude == int(ORIGIN.alt_m * 1000), home

    mark = gcs.mark()
    ack = gcs.command_long(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_HOME_POSITION)
    assert ack.result == mav.MAV_RESULT_ACCEPTED, ack
    home_position(gcs, "after REQUEST_MESSAGE(242)", mark, "dock-west")

    lat, lon = e7(CHARGER["dock-east"])  # the SET_HOME_POSITION message, 30 e7 (~30 cm) off dock-east
    try:
        mark = gcs.mark()
        gcs.conn.mav.set_home_position_send(ROBOT, lat - 30, lon - 30, 0, 0, 0, 0, [1, 0, 0, 0], 0, 0, 0)
        home_position(gcs, "after SET_HOME_POSITION near dock-east", mark, "dock-east")
        lat, lon = e7(CHARGER["dock-west"])
        mark = gcs.mark()
        gcs.conn.mav.set_home_position_send(ROBOT, lat, lon, 0, 0, 0, 0, [1, 0, 0, 0], 0, 0, 0)
        home_position(gcs, "after SET_HOME_POSITION at dock-west", mark, "dock-west")
    finally:
        mark = gcs.mark()
        gcs.command_long(mav.MAV_CMD_DO_SET_HOME, 1)  # home = the charger nearest the robot: dock-west
        gcs.expect("HOME_POSITION", "after the reset of home", since=mark)  # it follows the ACK: none left in flight


def test_global_position_and_gps_are_the_start_pose_on_the_map(gcs):
    mark = gcs.mark()
    position = gcs.expect("GLOBAL_POSITION_INT", "(4 Hz)", since=mark)
    gps = gcs.expect("GPS_RAW_INT", "(1 Hz)", since=mark, timeout_s=PERIODIC_TIMEOUT_S)
    for message in (position, gps):
        x, y = ORIGIN.to_local_e7(message.lat, message.lon)
        assert math.dist((x, y), START.xy) <= 0.02, f"{message.get_type()} at ({x:.3f}, {y:.3f}) m, start {START.xy}"
    assert position.hdg == 9000, f"facing east is heading 90 deg: {position}"
    assert position.alt == int(ORIGIN.alt_m * 1000) and position.relative_alt == 0, position
    assert gps.fix_type >= mav.GPS_FIX_TYPE_3D_FIX, gps
    state = gcs.expect("EXTENDED_SYS_STATE", "(1 Hz)", since=mark, timeout_s=PERIODIC_TIMEOUT_S)
    assert state.landed_state == mav.MAV_LANDED_STATE_ON_GROUND, state


def test_sys_status_claims_only_the_sensors_the_robot_has(gcs):
    status = gcs.expect("SYS_STATUS", "(1 Hz)", timeout_s=PERIODIC_TIMEOUT_S)
    present = status.onboard_control_sensors_present
    assert status.onboard_control_sensors_enabled == present, status
    names = {name for name, bit in SENSORS.items() if present & bit}
    assert names == set(SENSORS), f"present: {sorted(names)}"
    assert present == sum(SENSORS.values()), f"bits the robot cannot back: {present & ~sum(SENSORS.values()):#x}"
    assert not present & mav.MAV_SYS_STATUS_GEOFENCE, status
    # healthy only where present, except the geofence bit: ArduPilot sets it while no fence is breached (there is
    # none here), and MAVProxy's fence module announces "fence breach" when it is clear
    assert status.onboard_control_sensors_health & mav.MAV_SYS_STATUS_GEOFENCE, status
    extra = status.onboard_control_sensors_health & ~present & ~mav.MAV_SYS_STATUS_GEOFENCE
    assert not extra, f"healthy but not present: {extra:#x}"


def test_sys_status_without_a_bridge_reports_no_sensor_healthy(gcs):
    status = gcs.expect("SYS_STATUS", "(1 Hz)", timeout_s=PERIODIC_TIMEOUT_S)
    healthy = {name for name, bit in SENSORS.items() if status.onboard_control_sensors_health & bit}
    assert not healthy, f"healthy with no bridge: {sorted(healthy)} (battery unknown: {status.battery_remaining})"


# -- link services --------------------------------------------------------------------------


def test_timesync_and_ping_are_answered(gcs):
    mark = gcs.mark()
    ts1 = time.monotonic_ns()
    gcs.conn.mav.timesync_send(0, ts1)
    reply = gcs.expect("TIMESYNC", "answering ours", lambda m: m.ts1 == ts1, since=mark)
    assert reply.tc1 > 0, reply

    gcs.conn.mav.ping_send(123_456_789, 42, 0, 0)
    pong = gcs.expect("PING", "answering ours", lambda m: m.seq == 42, since=mark)
    assert pong.time_usec == 123_456_789, pong
    assert (pong.target_system, pong.target_component) == (255, 190), f"not addressed to us: {pong}"


def test_protocol_version_and_autopilot_version(gcs):
    for ask in (lambda: gcs.command_long(mav.MAV_CMD_REQUEST_PROTOCOL_VERSION, 1),
                lambda: gcs.command_long(mav.MAV_CMD_REQUEST_MESSAGE, ProtocolVersion.id)):
        mark = gcs.mark()
        assert ask().result == mav.MAV_RESULT_ACCEPTED
        version = gcs.expect("PROTOCOL_VERSION", "(id 300)", since=mark)
        assert (version.version, version.min_version, version.max_version) == (200, 100, 200), version

    caps = (mav.MAV_PROTOCOL_CAPABILITY_MISSION_INT | mav.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
            | mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | mav.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
            | mav.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT | mav.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
            | mav.MAV_PROTOCOL_CAPABILITY_GRIPPER)
    major, minor, patch = (int(p) for p in importlib.metadata.version("epuck-fleet").split(".")[:3])
    for ask in (lambda: gcs.command_long(mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1),
                lambda: gcs.command_long(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION)):
        mark = gcs.mark()
        assert ask().result == mav.MAV_RESULT_ACCEPTED
        version = gcs.expect("AUTOPILOT_VERSION", "", since=mark)
        assert version.capabilities == caps, f"capabilities {version.capabilities:#x}, expected {caps:#x}"
        sw = version.flight_sw_version
        assert sw != 0 and (sw >> 24, sw >> 16 & 255, sw >> 8 & 255, sw & 255) == (major, minor, patch, 255), \
            f"flight_sw_version {sw:#x} is not {major}.{minor}.{patch} official"


# -- a mission drawn on a map -----------------------------------------------------------------


def upload(gcs: Gcs, items: list[tuple[int, int]], frame: int = mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT):
    """ArduPilot's way: count n + 1, item 0 home (whatever the GCS thinks it is), then the waypoints; the ACK."""
    index = gcs.mark()
    gcs.conn.mav.mission_count_send(ROBOT, AGENT[1], len(items) + 1, mav.MAV_MISSION_TYPE_MISSION)
    while True:
        index, message = gcs.find(("MISSION_REQUEST_INT", "MISSION_ACK"), "during the upload", since=index)
        index += 1
        if message.get_type() == "MISSION_ACK":
            return message
        if message.seq == 0:
            gcs.conn.mav.mission_item_int_send(ROBOT, AGENT[1], 0, mav.MAV_FRAME_GLOBAL, mav.MAV_CMD_NAV_WAYPOINT,
                                               0, 1, 0, 0, 0, 0, 0, 0, 0, mav.MAV_MISSION_TYPE_MISSION)
        else:
            lat, lon = items[message.seq - 1]
            gcs.conn.mav.mission_item_int_send(ROBOT, AGENT[1], message.seq, frame, mav.MAV_CMD_NAV_WAYPOINT,
                                               0, 1, 0, 0, 0, 0, lat, lon, 0, mav.MAV_MISSION_TYPE_MISSION)


def test_a_mission_drawn_on_the_map(gcs):
    points = [(0.45, 0.3), (0.8, 0.3)]  # world [m], free in the warehouse
    assert all(SCENARIO.grid.is_free_xy(*p) for p in points)
    wanted = [ORIGIN.to_global_e7(*p) for p in points]
    ack = upload(gcs, wanted)
    assert ack.type == mav.MAV_MISSION_ACCEPTED, ack

    mark = gcs.mark()
    gcs.conn.mav.mission_request_list_send(ROBOT, AGENT[1], mav.MAV_MISSION_TYPE_MISSION)
    count = gcs.expect("MISSION_COUNT", "after MISSION_REQUEST_LIST", since=mark)
    assert count.count == len(points) + 1, count
    items = []
    for seq in range(count.count):
        gcs.conn.mav.mission_request_int_send(ROBOT, AGENT[1], seq, mav.MAV_MISSION_TYPE_MISSION)
        items.append(gcs.expect("MISSION_ITEM_INT", f"{seq}", lambda m, s=seq: m.seq == s, since=mark))
    gcs.conn.mav.mission_ack_send(ROBOT, AGENT[1], mav.MAV_MISSION_ACCEPTED, mav.MAV_MISSION_TYPE_MISSION)
    home = items.pop(0)
    assert home.frame == mav.MAV_FRAME_GLOBAL and (home.x, home.y) == e7(CHARGER["dock-west"]), f"item 0: {home}"
    for item, (lat, lon) in zip(items, wanted):
        assert item.frame == mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, item
        assert abs(item.x - lat) <= 1 and abs(item.y - lon) <= 1, f"{item} is not at ({lat}, {lon})"

    mark = gcs.mark()
    north_50m = ORIGIN.to_global_e7(0.45, 50.0)  # far out of the 3 x 2 m arena
    ack = upload(gcs, [wanted[0], north_50m])
    assert ack.type in (mav.MAV_MISSION_INVALID_PARAM5_X, mav.MAV_MISSION_INVALID_PARAM6_Y), ack
    gcs.expect_text("naming item 2 and why", lambda t: "item 2" in t and "outside" in t, since=mark)
    mark = gcs.mark()
    shelf = next(o for o in SCENARIO.obstacles if o.id == "shelf-a")
    ack = upload(gcs, [ORIGIN.to_global_e7(shelf.x_m, shelf.y_m)])
    assert ack.type == mav.MAV_MISSION_INVALID_PARAM5_X, ack
    gcs.expect_text("naming item 1 and shelf-a", lambda t: "item 1" in t and "shelf-a" in t, since=mark)

    current = gcs.expect("MISSION_CURRENT", "(1 Hz)", since=mark, timeout_s=PERIODIC_TIMEOUT_S)
    assert (current.seq, current.total) == (1, len(points)), \
        f"the accepted mission stays (a rejected upload leaves it); seq counts from 1, total without home: {current}"
