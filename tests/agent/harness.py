"""Twin, agents and a small GCS as real processes on 127.0.0.1 with OS-chosen ports."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import yaml

from ground.station.fleet_link import FleetLink
from models.scenario import SCENARIO_DIR
from models.signing import SigningKey

ROOT = Path(__file__).resolve().parents[2]
ENV = dict(os.environ, PYTHONPATH=str(ROOT))


def scenario_file(tmp_path: Path, base: str = "warehouse", robot_count: int | None = None, **changes) -> Path:
    document = yaml.safe_load((SCENARIO_DIR / f"{base}.yaml").read_text())
    if robot_count is not None:
        document["robots"] = document["robots"][:robot_count]
    document.update(changes)
    document = {k: v for k, v in document.items() if v is not None}  # None drops a section
    path = tmp_path / f"{document['name']}-test.yaml"
    path.write_text(yaml.safe_dump(document, sort_keys=False))
    return path


class Fleet:
    def __init__(self, tmp_path: Path, scenario: Path, robot_ids: list[int], agent_args: dict | None = None,
                 speed: float = 0.0, gcs_port: int | None = None) -> None:
        """With ``gcs_port`` the agents talk to a ground station the test starts itself (``ground``
        is then None); otherwise to a ``FleetLink`` of the harness on an OS-chosen port."""
        self.tmp = tmp_path
        self.key_path = tmp_path / "fleet.key"
        SigningKey.generate().save(self.key_path)
        self.key = SigningKey.load(self.key_path)
        self.ground = FleetLink(self.key, host="127.0.0.1", port=0, lost_after_s=5.0) if gcs_port is None else None
        self.gcs_port = gcs_port if gcs_port is not None else self.ground.port
        self.out = tmp_path / "twin"
        ports = tmp_path / "ports.json"
        self.twin = subprocess.Popen(
            [sys.executable, "-m", "twin", "serve", "--scenario", str(scenario), "--bridge-port", "0", "--ports-file",
             str(ports), "--wait-for-agents", "--out", str(self.out), "--speed", str(speed), "--wall-link-timeout-s", "10"],
            cwd=ROOT, env=ENV, stdout=subprocess.DEVNULL, stderr=open(tmp_path / "twin.log", "w"))
        deadline = time.monotonic() + 60
        while not ports.exists() and time.monotonic() < deadline:
            if self.twin.poll() is not None:
                raise RuntimeError(f"the twin exited: {(tmp_path / 'twin.log').read_text()[-2000:]}")
            time.sleep(0.05)
        port_map = json.loads(ports.read_text())
        self.port_map = port_map
        self.scenario = scenario
        self.agents = {}
        self.commands: dict[int, list[str]] = {}
        for rid in robot_ids:
            extra = []
            for name, value in (agent_args or {}).get(rid, {}).items():
                extra += [f"--{name}", str(value)]
            self.commands[rid] = [
                sys.executable, "-m", "agent", "--id", str(rid), "--scenario", str(scenario),
                "--bridge", f"udpout:127.0.0.1:{port_map[str(rid)]}", "--gcs", f"udpout:127.0.0.1:{self.gcs_port}",
                "--key", str(self.key_path), "--log", str(tmp_path / f"agent-{rid}.mcap"),
                "--stats", str(tmp_path / f"agent-{rid}.json"), *extra]
            self.start_agent(rid)
        if self.ground is not None:
            self.ground.wait_for_robots(robot_ids, timeout_s=60)

    def start_agent(self, robot_id: int) -> None:
        """Start robot ``robot_id``'s agent (again: the same command, so the same log and state paths)."""
        self.agents[robot_id] = subprocess.Popen(self.commands[robot_id], cwd=ROOT, env=ENV, stdout=subprocess.DEVNULL,
                                                 stderr=open(self.tmp / f"agent-{robot_id}.log", "a"))

    def restart_twin(self, out_name: str = "twin-2") -> None:
        """``kill -9`` the twin and start a new one on the same bridge ports (one robot: base port = its port),
        writing its truth to ``out_name`` so the first one's is kept."""
        self.twin.kill()
        self.twin.wait(timeout=10)
        self.start_twin(out_name)

    def start_twin(self, out_name: str = "twin-2") -> None:
        (port,) = self.port_map.values()
        self.out = self.tmp / out_name
        self.twin = subprocess.Popen(
            [sys.executable, "-m", "twin", "serve", "--scenario", str(self.scenario), "--bridge-port", str(port),
             "--out", str(self.out), "--speed", "0", "--wall-link-timeout-s", "10"],
            cwd=ROOT, env=ENV, stdout=subprocess.DEVNULL, stderr=open(self.tmp / f"{out_name}.log", "w"))

    def kill_agent(self, robot_id: int) -> None:
        """``kill -9``: no clean-up, no flushed log."""
        self.agents[robot_id].kill()
        self.agents[robot_id].wait(timeout=10)

    def wait_done(self, robot_id: int, items: int, timeout_s: float = 120.0) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.ground.status(robot_id).mission_done(items):
                return True
            time.sleep(0.1)
        return False

    def texts(self, robot_id: int) -> list[str]:
        return [text for _, _, text in self.ground.status(robot_id).statustexts]

    def report(self) -> dict:
        """Stop the twin cleanly and read its ground-truth report."""
        self.twin.send_signal(signal.SIGINT)
        self.twin.wait(timeout=30)
        return json.loads((self.out / "report.json").read_text())

    def close(self) -> None:
        for proc in self.agents.values():
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
        for proc in self.agents.values():
            try:
                proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                proc.kill()
        if self.twin.poll() is None:
            self.twin.kill()
        if self.ground is not None:
            self.ground.close()

    def agent_log(self, robot_id: int) -> str:
        return (self.tmp / f"agent-{robot_id}.log").read_text()
