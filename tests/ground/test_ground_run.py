"""``python -m ground run`` attached to a fleet started by hand, as the README's "Run a fleet by hand" shows:
the twin and one agent per robot as separate processes, then the ground station as a subprocess. Its verdict
(exit 0, plan.json with every item behind the robots) must agree with the twin's ground truth."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import yaml

from models.scenario import SCENARIO_DIR
from models.signing import SigningKey

ROOT = Path(__file__).resolve().parents[2]
ENV = dict(os.environ, PYTHONPATH=str(ROOT))
TASKS = ("collect-box-2", "inspect-aisle", "inspect-shelf-c")  # short legs from the robots' starts


def _scenario(tmp_path: Path) -> Path:
    """The warehouse with robots 1 and 2, three short tasks, nobody walking about (no waits for people)."""
    document = yaml.safe_load((SCENARIO_DIR / "warehouse.yaml").read_text())
    document["robots"] = document["robots"][:2]
    document["tasks"] = [t for t in document["tasks"] if t["id"] in TASKS]
    document.pop("people", None)
    path = tmp_path / "warehouse-2.yaml"
    path.write_text(yaml.safe_dump(document, sort_keys=False))
    return path


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _tail(path: Path) -> str:
    return f"--- {path.name} ---\n" + (path.read_text()[-2000:] if path.exists() else "(no log)")


def test_ground_run_attached_to_a_fleet_started_by_hand_finishes_every_task_as_the_twin_counts(tmp_path):
    scenario = _scenario(tmp_path)
    key = tmp_path / "fleet.key"
    assert subprocess.run([sys.executable, "-m", "ground", "keygen", str(key)], cwd=ROOT, env=ENV,
                          capture_output=True, timeout=60).returncode == 0
    SigningKey.load(key)  # a real key file, mode 0600
    gcs_port = _free_udp_port()
    twin_out, ports = tmp_path / "twin", tmp_path / "ports.json"
    logs = {name: tmp_path / f"{name}.log" for name in ("twin", "agent-1", "agent-2", "ground")}
    # --wait-for-agents / --join-when-armed: the twin's clock stays at zero until the ground has armed every robot
    # (the README's advice for a fleet started by hand), so scheduling and uploads cost no simulated time.
    procs: dict[str, subprocess.Popen] = {}
    handles = []

    def start(name: str, command: list[str]) -> subprocess.Popen:
        handles.append(open(logs[name], "w"))
        procs[name] = subprocess.Popen(command, cwd=ROOT, env=ENV, stdout=handles[-1], stderr=subprocess.STDOUT)
        return procs[name]

    try:
        twin = start("twin", [sys.executable, "-m", "twin", "serve", "--scenario", str(scenario), "--robots", "2",
                              "--bridge-port", "0", "--ports-file", str(ports), "--out", str(twin_out), "--speed", "0",
                              "--wait-for-agents", "--wall-link-timeout-s", "10"])
        deadline = time.monotonic() + 60
        while not ports.exists():
            assert twin.poll() is None and time.monotonic() < deadline, _tail(logs["twin"])
            time.sleep(0.05)
        bridge = json.loads(ports.read_text())
        for rid in (1, 2):
            start(f"agent-{rid}", [sys.executable, "-m", "agent", "--id", str(rid), "--scenario", str(scenario),
                                   "--bridge", f"udpout:127.0.0.1:{bridge[str(rid)]}",
                                   "--gcs", f"udpout:127.0.0.1:{gcs_port}", "--key", str(key),
                                   "--log", str(tmp_path / f"agent-{rid}.mcap"), "--join-when-armed"])
        out = tmp_path / "ground"
        ground = start("ground", [sys.executable, "-m", "ground", "run", "--scenario", str(scenario),
                                  "--robot-ids", "1,2", "--key", str(key), "--host", "127.0.0.1", "--port", str(gcs_port),
                                  "--budget", "300", "--out", str(out), "--wall-wait-s", "60", "--wall-timeout-s", "150"])
        try:
            code = ground.wait(timeout=240)
        except subprocess.TimeoutExpired:
            ground.kill()
            raise AssertionError("ground run did not end\n" + "\n".join(_tail(p) for p in logs.values())) from None
        assert code == 0, "\n".join(_tail(p) for p in logs.values())
        for name in ("agent-1", "agent-2", "twin"):
            assert procs[name].poll() is None, f"{name} died\n{_tail(logs[name])}"

        plan = json.loads((out / "plan.json").read_text())
        assert sorted(plan["robots"]) == ["1", "2"]
        planned: dict[str, int] = {}  # task -> the robot the plan gave it to
        for rid, robot in plan["robots"].items():
            assert robot["items"] and robot["passed"] == len(robot["items"]), f"robot {rid}: {robot}"
            assert robot["mission_id"] is not None and robot["uploaded"] > 0
            for tag in robot["tags"]:
                if tag:
                    planned[tag] = int(rid)
        assert sorted(planned) == sorted(TASKS), "the plan must cover every task of the scenario once"
        assert "every mission finished" in logs["ground"].read_text()

        # the twin's ground truth, not what the ground or the agents believe
        for rid in (1, 2):
            procs[f"agent-{rid}"].send_signal(signal.SIGTERM)
        for rid in (1, 2):
            procs[f"agent-{rid}"].wait(timeout=30)
        twin.send_signal(signal.SIGINT)
        twin.wait(timeout=30)
        report = json.loads((twin_out / "report.json").read_text())
        assert report["tasks_total"] == report["tasks_completed"] == len(TASKS), report
        assert {task: done["robot_id"] for task, done in report["tasks_done"].items()} == planned
        assert report["battery_depletions"] == 0 and report["collisions_static"] == 0
        assert report["collisions_robot"] == 0 and report["sim_time_s"] > 0
    finally:
        for proc in procs.values():
            if proc.poll() is None:
                proc.kill()
                proc.wait(timeout=10)
        for handle in handles:
            handle.close()
