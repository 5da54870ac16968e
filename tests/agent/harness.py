"""Twin, agents and a small GCS as real processes on 127.0.0.1 with OS-chosen ports."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time
from pathlib import Path

import yaml

from ground.station.fleet_link import FleetLink
from ground.station.procs import FleetProcesses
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


class Fleet(FleetProcesses):
    """The demo's process starter (``ground.station.procs.FleetProcesses``: the same twin and agent
    commands, logs in ``tmp_path``) with a signing key of its own and, unless ``gcs_port`` is given,
    a ``FleetLink`` on an OS-chosen port as the ground (``ground``; None when the test starts a
    ground station itself and passes its port)."""

    def __init__(self, tmp_path: Path, scenario: Path, robot_ids: list[int], agent_args: dict | None = None,
                 speed: float = 0.0, gcs_port: int | None = None) -> None:
        key_path = tmp_path / "fleet.key"
        SigningKey.generate().save(key_path)
        self.key = SigningKey.load(key_path)
        self.ground = FleetLink(self.key, host="127.0.0.1", port=0, lost_after_s=5.0) if gcs_port is None else None
        flags = {rid: [part for name, value in args.items() for part in (f"--{name}", str(value))]
                 for rid, args in (agent_args or {}).items()}
        super().__init__(scenario=str(scenario), robot_ids=list(robot_ids),
                         gcs_port=gcs_port if gcs_port is not None else self.ground.port, key_path=key_path,
                         out_dir=tmp_path, speed=speed, agent_args=flags)
        self.start()
        if self.ground is not None:
            self.ground.wait_for_robots(robot_ids, timeout_s=60)

    @property
    def out(self) -> Path:
        """The running twin's output folder (truth.mcap, events.jsonl, report.json)."""
        return self.out_dir / self.twin_out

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
        self.kill_twin()
        if self.ground is not None:
            self.ground.close()
        for handle in self._logs:
            handle.close()

    def agent_log(self, robot_id: int) -> str:
        return (self.out_dir / f"agent-{robot_id}.log").read_text()
