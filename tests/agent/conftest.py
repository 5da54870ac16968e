"""An agent's vehicle endpoint in a background thread, and a ground station to talk to it."""

from __future__ import annotations

import sys
import threading
import time

import pytest

from agent.vehicle import FailsafeConfig, VehicleEndpoint
from ground.station.fleet_link import FleetLink
from models.scenario import load_scenario
from models.signing import SigningKey

sys.path.insert(0, str(__import__("pathlib").Path(__file__).resolve().parent))  # tests here import harness.py


class AgentThread:
    def __init__(self, robot_id: int, gcs_port: int, key, failsafe: FailsafeConfig | None = None, scenario=None):
        self.vehicle = VehicleEndpoint(robot_id, scenario or load_scenario("warehouse"), f"udpout:127.0.0.1:{gcs_port}",
                                       key, failsafe or FailsafeConfig(enabled=False))
        start = self.vehicle.scenario.robot(robot_id).start
        self.vehicle.state.x_m, self.vehicle.state.y_m = start.x_m, start.y_m
        self._stop = threading.Event()
        self.running = threading.Event()
        self.running.set()
        self.error: BaseException | None = None
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self._thread.start()

    def _loop(self):
        started = time.monotonic()
        try:
            while not self._stop.is_set():
                if self.running.is_set():
                    # no twin here: the robot's clock is the wall clock (as `--bridge none` does)
                    self.vehicle.state.time_boot_ms = int((time.monotonic() - started) * 1000)
                    self.vehicle.poll(0.005)
                else:
                    time.sleep(0.01)
        except BaseException as error:
            self.error = error

    def close(self):
        self._stop.set()
        self._thread.join(timeout=5)
        self.vehicle.close()
        if self.error:
            raise self.error


@pytest.fixture
def key(tmp_path):
    secret = SigningKey.generate()
    path = tmp_path / "fleet.key"
    secret.save(path)
    return SigningKey.load(path)


@pytest.fixture
def fleet(key):
    """(ground, start_agent) with the ground on an OS-chosen port."""
    agents: list[AgentThread] = []
    events: list[tuple[int, str]] = []
    with FleetLink(key, host="127.0.0.1", port=0, lost_after_s=0.8, on_event=lambda r, t: events.append((r, t))) as ground:
        ground.events = events

        def start(robot_id: int = 1, port: int | None = None, **kwargs) -> AgentThread:
            agent = AgentThread(robot_id, port or ground.port, kwargs.pop("key", key), **kwargs)
            agents.append(agent)
            return agent

        yield ground, start
        for agent in agents:
            agent.close()


@pytest.fixture
def fleet_factory(tmp_path):
    """Twin, agents and a GCS as processes (``harness.Fleet``), closed after the test."""
    from harness import Fleet

    fleets = []

    def make(*args, **kwargs):
        fleet = Fleet(tmp_path, *args, **kwargs)
        fleets.append(fleet)
        return fleet

    yield make
    for fleet in fleets:
        fleet.close()
