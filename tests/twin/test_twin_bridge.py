"""The lockstep MAVLink bridge over real UDP sockets on 127.0.0.1 with OS-chosen ports."""

from __future__ import annotations

import math
import threading
import time

import cv2
import numpy as np
import pytest

from models.bridge import BridgeClient
from models.constants import EPUCK
from models.mavlink_io import MavCodec, UdpEndpoint, mavlink
from twin.bridge_server import BridgeConfig, LockstepBridge
from twin.world import World, WorldConfig

TWO_ROBOTS = [
    {"id": 1, "start": {"x_m": 0.3, "y_m": 0.5}, "home_charger": "pad"},
    {"id": 2, "start": {"x_m": 0.3, "y_m": 0.2}, "home_charger": "pad"},
]


class TwinThread:
    """The twin's bridge loop in a background thread; the test plays the agents."""

    def __init__(self, scenario, bridge_config: BridgeConfig, world_config: WorldConfig | None = None):
        self.world = World(scenario, world_config or WorldConfig(seed=1))
        self.messages: list[str] = []
        self.bridge = LockstepBridge(self.world, bridge_config, say=self.messages.append)
        self._stop = threading.Event()
        self.error: BaseException | None = None
        self.thread = threading.Thread(target=self._loop, daemon=True)

    def _loop(self):
        try:
            while not self._stop.is_set():
                self.bridge.step()
        except BaseException as error:  # surfaced by close()
            self.error = error

    def url(self, robot_id: int) -> str:
        return f"udpout:127.0.0.1:{self.bridge.ports[robot_id]}"

    def __enter__(self):
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self.thread.join(timeout=10)
        self.bridge.close()
        self.world.close()
        if self.error:
            raise self.error


def _config(**changes) -> BridgeConfig:
    values = dict(base_port=0, link_timeout_s=3.0, resend_interval_s=0.1)
    values.update(changes)
    return BridgeConfig(**values)


def test_sensors_arrive_stamped_and_wheels_drive_the_robot(scenario_factory):
    with TwinThread(scenario_factory(), _config(wait_for_all=True)) as twin, BridgeClient(twin.url(1), 1) as client:
        first = client.recv_frame(5.0)
        assert first is not None and first.time_usec == 0
        truth = twin.world.robot_truth(1)
        assert first.x_m == pytest.approx(truth.x_m, abs=1e-4) and first.y_m == pytest.approx(truth.y_m, abs=1e-4)
        assert first.yaw_rad == pytest.approx(truth.yaw_rad, abs=1e-3)
        assert len(first.ir_m) == 8
        assert first.battery.remaining_frac == pytest.approx(0.5, abs=0.01)
        assert first.battery.voltage_v == pytest.approx(EPUCK.voltage_from_soc(0.5), abs=0.002)
        frames, image = [first], None
        client.send_wheels(first.time_usec, 5.0, 5.0)
        for _ in range(40):
            frame = client.recv_frame(5.0)
            assert frame is not None
            assert frame.time_usec == frames[-1].time_usec + 50_000  # one control period, no gaps
            frames.append(frame)
            if frame.jpeg is not None:
                image = frame
            client.send_wheels(frame.time_usec, 5.0, 5.0)
        assert frames[-1].x_m - first.x_m == pytest.approx(40 * 0.05 * 5.0 * EPUCK.wheel_radius_m, rel=0.1)
        assert frames[-1].forward_mps == pytest.approx(5.0 * EPUCK.wheel_radius_m, rel=0.05)
        assert image is not None and image.image_size == (EPUCK.camera_width_px, EPUCK.camera_height_px)
        decoded = cv2.imdecode(np.frombuffer(image.jpeg, np.uint8), cv2.IMREAD_COLOR)
        assert decoded.shape == (EPUCK.camera_height_px, EPUCK.camera_width_px, 3)


def test_gripper_command_is_acknowledged(scenario_factory):
    scenario = scenario_factory(
        drop_zones=[{"id": "bay", "x_m": 1.0, "y_m": 0.3, "size_x_m": 0.2, "size_y_m": 0.2}],
        clutter=[{"id": "box", "position_m": [0.35, 0.5], "drop_zone": "bay"}],
    )
    with TwinThread(scenario, _config(wait_for_all=True)) as twin, BridgeClient(twin.url(1), 1) as client:
        frame = client.recv_frame(5.0)
        client.gripper(True)
        client.send_wheels(frame.time_usec, 0.0, 0.0)
        acks = []
        for _ in range(3):
            frame = client.recv_frame(5.0)
            acks += frame.acks
            client.send_wheels(frame.time_usec, 0.0, 0.0)
        assert (mavlink.MAV_CMD_DO_GRIPPER, mavlink.MAV_RESULT_ACCEPTED) in acks
        assert twin.world.robots[1].holding == "box"


def test_lockstep_waits_for_every_joined_robot(scenario_factory):
    scenario = scenario_factory(robots=TWO_ROBOTS)
    with TwinThread(scenario, _config(wait_for_all=True)) as twin, \
            BridgeClient(twin.url(1), 1) as a, BridgeClient(twin.url(2), 2) as b:
        for _ in range(5):
            for client in (a, b):
                frame = client.recv_frame(5.0)
                client.send_wheels(frame.time_usec, 1.0, 1.0)
        frame_a = a.recv_frame(5.0)
        a.send_wheels(frame_a.time_usec, 1.0, 1.0)
        held_tick = twin.world.tick
        assert a.recv_frame(0.6) is None  # b withholds its answer: no new tick for a
        assert twin.world.tick == held_tick
        frame_b = b.recv_frame(5.0)
        assert frame_b.time_usec == frame_a.time_usec
        b.send_wheels(frame_b.time_usec, 1.0, 1.0)
        after = a.recv_frame(5.0)
        assert after is not None and after.time_usec == frame_a.time_usec + 50_000
        assert a.stats.resends >= 1  # the twin re-sent the held tick and a answered again


def test_a_silent_robot_is_dropped_and_the_others_go_on(scenario_factory):
    scenario = scenario_factory(robots=TWO_ROBOTS)
    with TwinThread(scenario, _config(wait_for_all=True, link_timeout_s=0.4)) as twin, \
            BridgeClient(twin.url(1), 1) as a, BridgeClient(twin.url(2), 2) as b:
        for _ in range(3):
            for client in (a, b):
                frame = client.recv_frame(5.0)
                client.send_wheels(frame.time_usec, 4.0, 4.0)
        silent_from = time.monotonic()
        start_tick = twin.world.tick
        while twin.world.tick < start_tick + 20:  # only a answers now
            frame = a.recv_frame(5.0)
            assert frame is not None, "the twin stalled on the silent robot"
            a.send_wheels(frame.time_usec, 4.0, 4.0)
        assert time.monotonic() - silent_from >= 0.4
        assert any(e.kind == "disconnect" and e.robot_id == 2 for e in twin.world.events)
        assert any("robot 2 disconnected" in m for m in twin.messages)
        assert twin.world.robot_truth(2).vx_mps == pytest.approx(0.0, abs=0.01)  # its motors stopped
        assert twin.world.robot_truth(1).vx_mps > 0.05
        frame = b.recv_frame(5.0)  # b comes back
        b.send_wheels(frame.time_usec, 0.0, 0.0)
        for _ in range(5):
            frame = a.recv_frame(5.0)
            a.send_wheels(frame.time_usec, 4.0, 4.0)
        assert any(e.kind == "reconnect" and e.robot_id == 2 for e in twin.world.events)


def test_messages_from_the_wrong_system_are_ignored(scenario_factory):
    with TwinThread(scenario_factory(), _config()) as twin:
        codec = MavCodec(7, 1)  # system 7 talking to robot 1's port
        with UdpEndpoint(twin.url(1)) as endpoint:
            endpoint.send(codec.pack(mavlink.MAVLink_hil_actuator_controls_message(0, [1.0] * 16, 0, 0)))
            deadline = time.monotonic() + 3.0
            while not twin.messages and time.monotonic() < deadline:
                time.sleep(0.05)
        assert any("system 7" in m and "--id 1" in m for m in twin.messages)
        assert not twin.bridge.links[1].joined


def _bridged_run(scenario, ticks: int) -> list[tuple]:
    from twin.scripted import ScriptedDriver, assign_round_robin

    driver = ScriptedDriver(scenario, 1, assign_round_robin(scenario)[1])
    with TwinThread(scenario, _config(wait_for_all=True), WorldConfig(seed=4)) as twin, \
            BridgeClient(twin.url(1), 1) as client:
        for _ in range(ticks):
            frame = client.recv_frame(5.0)
            out = driver.command(frame.x_m, frame.y_m, frame.yaw_rad, frame.time_usec / 1e6)
            client.send_wheels(frame.time_usec, out.left_radps, out.right_radps)
        while twin.world.tick < ticks:
            time.sleep(0.01)
        truth = twin.world.robot_truth(1)
        return [(twin.world.tick, truth.x_m, truth.y_m, truth.yaw_rad, truth.energy_used_j)]


def test_bridged_runs_with_the_same_seed_are_identical():
    from models.scenario import load_scenario

    scenario = load_scenario("warehouse").with_robots(1)
    first = _bridged_run(scenario, 60)
    second = _bridged_run(scenario, 60)
    assert first == second
    assert math.isfinite(first[0][1])
