"""The agent's MAVLink vehicle endpoint on the fleet link.

A well-behaved MAVLink vehicle, so a stock GCS can talk to it: ``HEARTBEAT`` at 1 Hz
with the agent's state in ``custom_mode`` (``models.fleet.AgentMode``); telemetry streams
(``SYS_STATUS``, ``BATTERY_STATUS``, ``LOCAL_POSITION_NED``, ``ATTITUDE``,
``MISSION_CURRENT``) whose rates ``MAV_CMD_SET_MESSAGE_INTERVAL`` and the legacy
``REQUEST_DATA_STREAM`` change, one-shot by ``MAV_CMD_REQUEST_MESSAGE``; ``STATUSTEXT``
for state changes and warnings; the mission service; the command service; the link-loss
failsafe; neighbours' positions relayed by the ground.

Timing, as PX4's lockstep: telemetry streams run on the robot's clock (simulation time
from the bridge, ``time_boot_ms`` = sim ms), so a twin running 20x real time streams 20x
faster in wall time and neighbours stay fresh in simulated seconds; heartbeats (1 Hz) and
the link-loss failsafe run on the wall clock, because links fail in wall time (PX4 PR #12010).

Commands (``COMMAND_LONG`` -> ``COMMAND_ACK``): arm/disarm (disarm refused while moving
unless param2 = 21196, the spec's force value), ``MISSION_START`` (armed and a mission
needed), ``NAV_RETURN_TO_LAUNCH`` (armed), ``DO_SET_MODE`` (param2 = a commandable custom
mode), ``DO_SET_MISSION_CURRENT``, ``SET_MESSAGE_INTERVAL``, ``REQUEST_MESSAGE``; anything
else ``MAV_RESULT_UNSUPPORTED``. A retransmission (same command, ``confirmation`` > 0)
is answered with the first result and not executed twice.

Failsafe: once a ground heartbeat has been seen, ``timeout_s`` without one runs the
configured action (``hold``, ``return`` or ``continue``); it clears when heartbeats come
back. Both are reported by ``STATUSTEXT``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

from models.fleet import (AGENT_COMPONENT_ID, COMMANDABLE_MODES, DEFAULT_STREAMS_HZ, GCS_SYSTEM_ID, AgentMode,
                          base_mode, system_status)
from models.frames import world_to_ned, yaw_world_to_ned
from models.mavlink_io import MavCodec, UdpEndpoint, mavlink
from models.scenario import Scenario
from models.signing import SigningKey

from agent.mission_service import MissionService

FORCE_DISARM = 21196
STATUSTEXT_LEN = 50
REJECTION_REPORT_PERIOD_S = 5.0
RETRANSMIT_WINDOW_S = 5.0
FAILSAFE_ACTIONS = ("hold", "return", "continue")


@dataclass
class FailsafeConfig:
    enabled: bool = True
    timeout_s: float = 5.0  # [s] wall clock without a ground heartbeat
    action: str = "hold"


@dataclass
class VehicleState:
    """What the agent core knows; the endpoint only reads it (and sets mode/armed)."""

    time_boot_ms: int = 0  # simulation time
    x_m: float = 0.0
    y_m: float = 0.0
    yaw_rad: float = 0.0
    vx_mps: float = 0.0
    vy_mps: float = 0.0
    yaw_rate_radps: float = 0.0
    voltage_v: float = math.nan
    current_a: float = math.nan
    remaining_frac: float = math.nan
    energy_consumed_j: float = math.nan
    charge_state: int = mavlink.MAV_BATTERY_CHARGE_STATE_UNDEFINED
    mode: AgentMode = AgentMode.IDLE
    armed: bool = False


@dataclass
class Neighbour:
    system_id: int
    x_m: float
    y_m: float
    vx_mps: float
    vy_mps: float
    seen_s: float  # wall clock when it arrived
    time_boot_ms: int = 0  # the neighbour's own (simulation) time of the position
    battery_frac: float = math.nan  # from its relayed BATTERY_STATUS


@dataclass
class LinkCounters:
    received: int = 0
    ignored_not_for_us: int = 0
    commands: int = 0
    statustexts: int = 0
    sent: int = 0


class VehicleEndpoint:
    """One robot's MAVLink vehicle. Call ``poll()`` often; ``close()`` is safe to call twice."""

    def __init__(self, robot_id: int, scenario: Scenario, gcs_url: str, key: SigningKey | None,
                 failsafe: FailsafeConfig | None = None, streams_hz: dict[int, float] | None = None) -> None:
        if robot_id not in [r.id for r in scenario.robots]:
            from models.errors import ConfigError

            raise ConfigError(f"robot {robot_id} is not in scenario {scenario.name}")
        self.robot_id = robot_id
        self.scenario = scenario
        self.failsafe = failsafe or FailsafeConfig()
        if self.failsafe.action not in FAILSAFE_ACTIONS:
            from models.errors import ConfigError

            raise ConfigError(f"failsafe action {self.failsafe.action!r}: use one of {', '.join(FAILSAFE_ACTIONS)}")
        self.endpoint = UdpEndpoint(gcs_url)
        self.codec = MavCodec(robot_id, AGENT_COMPONENT_ID, key, link_id=robot_id)
        self.state = VehicleState()
        self.counters = LinkCounters()
        self.neighbours: dict[int, Neighbour] = {}
        self.mission = MissionService(scenario, robot_id, self._send, self.statustext)
        self.requests: list[tuple[str, float]] = []  # for the navigation core: ("mission_start"|"rtl"|..., param)
        self._interval_s = {msg_id: 1.0 / hz for msg_id, hz in (streams_hz or DEFAULT_STREAMS_HZ).items()}
        self._default_interval_s = dict(self._interval_s)
        self._due_s = {msg_id: 0.0 for msg_id in self._interval_s}
        self._next_heartbeat_s = 0.0
        self._gcs_heartbeat_s: float | None = None
        self._gcs_address: tuple[str, int] | None = None
        self.failsafe_active = False
        self._mode_before_failsafe: AgentMode | None = None
        self._last_command: dict[tuple[int, int, int], tuple[float, int]] = {}
        self._statustext_id = 0
        self._rejections_reported = 0
        self._next_rejection_report_s = 0.0
        self.arm_blocker: str | None = None  # why arming is refused (e.g. a model failed its card check)
        self._bridge_ok = True  # ticks arrive from the robot (the twin or its driver); SYS_STATUS health says so
        self._bridge_lost_wall_s = 0.0
        self.log_hook = None  # called as log_hook("tx" | "rx", message) for every MAVLink message
        self._closed = False

    # -- sending ----------------------------------------------------------------------

    def _send(self, message) -> None:
        self.counters.sent += 1
        data = self.codec.pack(message)  # packing sets the header (our system id), so log after it
        if self.log_hook is not None:
            self.log_hook("tx", message)
        self.endpoint.send(data, self._gcs_address)

    def statustext(self, severity: int, text: str) -> None:
        """Send a ``STATUSTEXT``; texts over 50 characters go in numbered chunks (MAVLink 2)."""
        self.counters.statustexts += 1
        data = text.encode("utf-8", "replace")
        if len(data) <= STATUSTEXT_LEN:
            self._send(mavlink.MAVLink_statustext_message(severity, data.ljust(STATUSTEXT_LEN, b"\0"), 0, 0))
            return
        self._statustext_id = self._statustext_id % 65535 + 1
        chunks = [data[i:i + STATUSTEXT_LEN] for i in range(0, len(data), STATUSTEXT_LEN)]
        for seq, chunk in enumerate(chunks):
            self._send(mavlink.MAVLink_statustext_message(severity, chunk.ljust(STATUSTEXT_LEN, b"\0"),
                                                          self._statustext_id, seq))
        if len(chunks[-1]) == STATUSTEXT_LEN:  # a full last chunk needs an empty terminator
            self._send(mavlink.MAVLink_statustext_message(severity, b"\0" * STATUSTEXT_LEN, self._statustext_id, len(chunks)))

    def set_mode(self, mode: AgentMode, why: str = "") -> None:
        """Change the reported state; every change is announced."""
        if mode != self.state.mode:
            old = self.state.mode
            self.state.mode = mode
            self.statustext(mavlink.MAV_SEVERITY_INFO, f"mode {old.label} -> {mode.label}{': ' + why if why else ''}")
            self._send_heartbeat()

    def _heartbeat(self):
        s = self.state
        return mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GROUND_ROVER, mavlink.MAV_AUTOPILOT_GENERIC,
                                                 base_mode(s.armed, s.mode), int(s.mode), system_status(s.mode), 3)

    def _send_heartbeat(self) -> None:
        self._send(self._heartbeat())

    def _telemetry(self, msg_id: int):
        s = self.state
        north, east, down = world_to_ned(s.x_m, s.y_m, 0.0)
        vn, ve, _ = world_to_ned(s.vx_mps, s.vy_mps, 0.0)
        boot_ms = s.time_boot_ms & 0xFFFFFFFF
        if msg_id == mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            return mavlink.MAVLink_local_position_ned_message(boot_ms, north, east, down, vn, ve, 0.0)
        if msg_id == mavlink.MAVLINK_MSG_ID_ATTITUDE:
            return mavlink.MAVLink_attitude_message(boot_ms, 0.0, 0.0, yaw_world_to_ned(s.yaw_rad), 0.0, 0.0, -s.yaw_rate_radps)
        if msg_id == mavlink.MAVLINK_MSG_ID_BATTERY_STATUS:
            volts = [65535] * 10 if math.isnan(s.voltage_v) else [int(s.voltage_v * 1000)] + [65535] * 9
            return mavlink.MAVLink_battery_status_message(
                0, mavlink.MAV_BATTERY_FUNCTION_ALL, mavlink.MAV_BATTERY_TYPE_LION, 32767, volts,
                -1 if math.isnan(s.current_a) else int(s.current_a * 100), -1,
                -1 if math.isnan(s.energy_consumed_j) else int(s.energy_consumed_j / 100),
                -1 if math.isnan(s.remaining_frac) else int(round(s.remaining_frac * 100)), 0, s.charge_state)
        if msg_id == mavlink.MAVLINK_MSG_ID_SYS_STATUS:
            sensors = mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | mavlink.MAV_SYS_STATUS_SENSOR_BATTERY
            healthy = sensors if self.bridge_ok else 0  # no bridge: neither the motors nor the battery are known
            stats = self.codec.signing_stats
            return mavlink.MAVLink_sys_status_message(
                sensors, sensors, healthy, 0, 65535 if math.isnan(s.voltage_v) else int(s.voltage_v * 1000),
                -1 if math.isnan(s.current_a) else int(s.current_a * 100),
                -1 if math.isnan(s.remaining_frac) else int(round(s.remaining_frac * 100)),
                0, min(65535, self.codec.bad_messages + stats.rejected), 0, 0, 0, 0)
        if msg_id == mavlink.MAVLINK_MSG_ID_MISSION_CURRENT:
            return self.mission.current_message()
        if msg_id == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
            return self._heartbeat()
        if msg_id == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            caps = (mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT | mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
                    | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT)
            return mavlink.MAVLink_autopilot_version_message(caps, 0, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, self.robot_id)
        return None

    @property
    def bridge_ok(self) -> bool:
        return self._bridge_ok

    @bridge_ok.setter
    def bridge_ok(self, ok: bool) -> None:
        """While the bridge is lost the robot's clock stands still, so telemetry runs on the wall clock
        from the moment of the loss (a GCS keeps seeing SYS_STATUS with the health bits cleared)."""
        if ok != self._bridge_ok:
            self._bridge_ok = ok
            self._bridge_lost_wall_s = time.monotonic()
            if not ok:
                self._send(self._telemetry(mavlink.MAVLINK_MSG_ID_SYS_STATUS))

    # -- receiving ----------------------------------------------------------------------

    def poll(self, timeout_s: float = 0.0) -> None:
        """Handle what arrived (waiting up to ``timeout_s``) and run the periodic work."""
        if timeout_s > 0:
            import select

            select.select([self.endpoint], [], [], timeout_s)
        now = time.monotonic()
        for data, address in self.endpoint.recv_all():
            for message in self.codec.parse(data):
                self.counters.received += 1
                if self.log_hook is not None:
                    self.log_hook("rx", message)
                self._handle(message, address, now)
        self._periodic(now)

    def feed(self, data: bytes, address: tuple[str, int] = ("127.0.0.1", 0)) -> None:
        """Feed raw bytes to the receive path (used by the fuzz test)."""
        now = time.monotonic()
        for message in self.codec.parse(data):
            self.counters.received += 1
            self._handle(message, address, now)

    def _for_us(self, message) -> bool:
        target = getattr(message, "target_system", None)
        return target is None or target in (0, self.robot_id)

    def _handle(self, message, address, now: float) -> None:
        kind = message.get_type()
        source = message.get_srcSystem()
        if kind == "HEARTBEAT":
            if source == GCS_SYSTEM_ID or message.type == mavlink.MAV_TYPE_GCS:
                self._gcs_heartbeat_s = now
                self._gcs_address = address if self.endpoint.url.mode == "in" else self._gcs_address
            return
        if kind == "LOCAL_POSITION_NED" and source != self.robot_id:
            x, y, _ = (message.y, message.x, 0.0)
            known = self.neighbours.get(source)
            self.neighbours[source] = Neighbour(source, x, y, message.vy, message.vx, now, message.time_boot_ms,
                                                known.battery_frac if known else math.nan)
            return
        if kind == "BATTERY_STATUS" and source != self.robot_id:  # relayed too: who needs a charger most
            known = self.neighbours.get(source)
            if known is not None and message.battery_remaining >= 0:
                known.battery_frac = message.battery_remaining / 100.0
            return
        if not self._for_us(message):
            self.counters.ignored_not_for_us += 1
            return
        if kind == "COMMAND_LONG":
            self.counters.commands += 1
            self._on_command(message, now)
        elif kind == "REQUEST_DATA_STREAM":
            self._on_request_data_stream(message)
        elif kind == "MISSION_SET_CURRENT" or kind.startswith("MISSION_"):
            self.mission.handle(message, now)

    def _ack(self, message, result: int, param2: int = 0) -> None:
        self._send(mavlink.MAVLink_command_ack_message(message.command, result, 0, param2,
                                                       message.get_srcSystem(), message.get_srcComponent()))

    def _on_command(self, message, now: float) -> None:
        key = (message.get_srcSystem(), message.get_srcComponent(), message.command)
        previous = self._last_command.get(key)
        if message.confirmation > 0 and previous and now - previous[0] < RETRANSMIT_WINDOW_S:
            self._ack(message, previous[1])  # a retransmission: same answer, not run twice
            return
        result = self._execute(message)
        self._last_command[key] = (now, result)
        self._ack(message, result)

    def _execute(self, m) -> int:
        c = m.command
        s = self.state
        if c == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            if m.param1 == 1:
                if self.arm_blocker:
                    self.statustext(mavlink.MAV_SEVERITY_CRITICAL, f"arm refused: {self.arm_blocker}")
                    return mavlink.MAV_RESULT_DENIED
                if s.mode == AgentMode.DEPLETED:
                    self.statustext(mavlink.MAV_SEVERITY_WARNING, "arm refused: battery depleted")
                    return mavlink.MAV_RESULT_DENIED
                if s.mode == AgentMode.BRIDGE_LOST:
                    self.statustext(mavlink.MAV_SEVERITY_WARNING, "arm refused: no bridge to the robot")
                    return mavlink.MAV_RESULT_TEMPORARILY_REJECTED
                if not s.armed:
                    s.armed = True
                    self.set_mode(AgentMode.READY, "armed")
                return mavlink.MAV_RESULT_ACCEPTED
            moving = s.mode not in (AgentMode.IDLE, AgentMode.READY, AgentMode.CHARGING, AgentMode.FAILSAFE_HOLD,
                                    AgentMode.BRIDGE_LOST)
            if moving and int(m.param2) != FORCE_DISARM:
                self.statustext(mavlink.MAV_SEVERITY_WARNING, f"disarm refused while {s.mode.label} (param2={FORCE_DISARM} forces)")
                return mavlink.MAV_RESULT_DENIED
            s.armed = False
            self.set_mode(AgentMode.IDLE, "disarmed")
            self.requests.append(("disarm", 0.0))
            return mavlink.MAV_RESULT_ACCEPTED
        if c == mavlink.MAV_CMD_MISSION_START:
            if not s.armed:
                return mavlink.MAV_RESULT_DENIED
            if not self.mission.items:
                self.statustext(mavlink.MAV_SEVERITY_WARNING, "mission start refused: no mission")
                return mavlink.MAV_RESULT_FAILED
            first = int(m.param1) if 0 < m.param1 < len(self.mission.items) else self.mission.current
            self.mission.set_current(first)
            self.requests.append(("mission_start", float(first)))
            self.set_mode(AgentMode.NAVIGATING, f"mission {self.mission.mission_id} from item {first}")
            return mavlink.MAV_RESULT_ACCEPTED
        if c == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            if not s.armed:
                return mavlink.MAV_RESULT_DENIED
            self.requests.append(("rtl", 0.0))
            self.set_mode(AgentMode.RETURNING, "return to the home charger")
            return mavlink.MAV_RESULT_ACCEPTED
        if c == mavlink.MAV_CMD_DO_SET_MODE:
            if not int(m.param1) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                return mavlink.MAV_RESULT_DENIED
            try:
                mode = AgentMode(int(m.param2))
            except ValueError:
                return mavlink.MAV_RESULT_DENIED
            if mode not in COMMANDABLE_MODES or (mode != AgentMode.IDLE and not s.armed):
                return mavlink.MAV_RESULT_DENIED
            self.requests.append(("set_mode", float(mode)))
            self.set_mode(mode, "commanded")
            return mavlink.MAV_RESULT_ACCEPTED
        if c == mavlink.MAV_CMD_DO_SET_MISSION_CURRENT:
            return mavlink.MAV_RESULT_ACCEPTED if self.mission.set_current(int(m.param1)) else mavlink.MAV_RESULT_DENIED
        if c == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            msg_id, interval_us = int(m.param1), m.param2
            if msg_id not in self._default_interval_s:
                return mavlink.MAV_RESULT_DENIED
            if interval_us == 0:
                self._interval_s[msg_id] = self._default_interval_s[msg_id]
            elif interval_us < 0:
                self._interval_s[msg_id] = math.inf
            else:
                self._interval_s[msg_id] = max(interval_us / 1e6, 0.001)
            self._due_s[msg_id] = 0.0
            return mavlink.MAV_RESULT_ACCEPTED
        if c == mavlink.MAV_CMD_REQUEST_MESSAGE:
            message = self._telemetry(int(m.param1))
            if message is None:
                return mavlink.MAV_RESULT_DENIED
            self._send(message)
            return mavlink.MAV_RESULT_ACCEPTED
        return mavlink.MAV_RESULT_UNSUPPORTED

    def _on_request_data_stream(self, m) -> None:
        """The legacy way generic GCS software asks for telemetry: all streams at one rate."""
        if m.req_stream_id not in (mavlink.MAV_DATA_STREAM_ALL, mavlink.MAV_DATA_STREAM_POSITION,
                                   mavlink.MAV_DATA_STREAM_EXTENDED_STATUS, mavlink.MAV_DATA_STREAM_EXTRA1):
            return
        for msg_id in self._interval_s:
            if m.start_stop == 0:
                self._interval_s[msg_id] = math.inf
            elif m.req_message_rate > 0:
                self._interval_s[msg_id] = 1.0 / m.req_message_rate

    # -- periodic -------------------------------------------------------------------------

    def _periodic(self, now: float) -> None:
        if now >= self._next_heartbeat_s:
            self._next_heartbeat_s = now + 1.0
            self._send_heartbeat()
        stream_clock = self.state.time_boot_ms / 1000.0  # telemetry runs on the robot's (simulation) clock
        if not self._bridge_ok:
            stream_clock += now - self._bridge_lost_wall_s
        for msg_id, interval in self._interval_s.items():
            if math.isfinite(interval) and (stream_clock >= self._due_s[msg_id] or stream_clock < self._due_s[msg_id] - 10 * interval):
                self._due_s[msg_id] = max(self._due_s[msg_id] + interval, stream_clock)
                message = self._telemetry(msg_id)
                if message is not None:
                    self._send(message)
        self.mission.poll(now)
        self._check_failsafe(now)
        self._report_rejections(now)

    def _check_failsafe(self, now: float) -> None:
        if not self.failsafe.enabled or self._gcs_heartbeat_s is None:
            return
        silent = now - self._gcs_heartbeat_s
        # The mode changes before the flag does: another thread that sees the flag sees the mode too.
        if not self.failsafe_active and silent >= self.failsafe.timeout_s:
            action = self.failsafe.action
            self.statustext(mavlink.MAV_SEVERITY_CRITICAL,
                            f"failsafe: no ground heartbeat for {silent:.1f} s, action {action}")
            self.requests.append(("failsafe", float(FAILSAFE_ACTIONS.index(action))))
            if action == "hold":
                self._mode_before_failsafe = self.state.mode
                self.set_mode(AgentMode.FAILSAFE_HOLD, "link lost")
            elif action == "return" and self.state.armed:
                self.set_mode(AgentMode.RETURNING, "link lost")
            self.failsafe_active = True
        elif self.failsafe_active and silent < self.failsafe.timeout_s:
            self.statustext(mavlink.MAV_SEVERITY_NOTICE, "failsafe cleared: ground heartbeat back")
            self.requests.append(("failsafe_cleared", 0.0))
            if self.state.mode == AgentMode.FAILSAFE_HOLD and self._mode_before_failsafe is not None:
                self.set_mode(self._mode_before_failsafe, "link back")
            self._mode_before_failsafe = None
            self.failsafe_active = False

    def _report_rejections(self, now: float) -> None:
        stats = self.codec.signing_stats
        if stats.rejected > self._rejections_reported and now >= self._next_rejection_report_s:
            self._next_rejection_report_s = now + REJECTION_REPORT_PERIOD_S
            self._rejections_reported = stats.rejected
            self.statustext(mavlink.MAV_SEVERITY_WARNING,
                            f"signing: {stats.rejected} packets rejected (unsigned {stats.unsigned_rejected}, bad "
                            f"signature {stats.bad_signature}, replayed {stats.replayed + stats.stale_stream})")

    @property
    def gcs_seen(self) -> bool:
        return self._gcs_heartbeat_s is not None

    def fileno(self) -> int:
        return self.endpoint.fileno()

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self.codec.close()
            self.endpoint.close()

    def __enter__(self) -> "VehicleEndpoint":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
