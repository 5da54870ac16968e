"""Start a twin and its agents as OS processes on this machine, and stop them in order.

Used by the agent benchmark and the fleet demo: ``python -m twin serve`` with OS-chosen
bridge ports (read back from its ports file), one ``python -m agent`` per robot pointed at
its bridge port and at the ground's fleet-link port, logs to files in ``out_dir``.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from models.errors import EpuckFleetError

ROOT = Path(__file__).resolve().parents[1]


def _die_with_parent() -> None:
    """In the child: get SIGTERM if the supervisor dies, so no twin or agent is left orphaned (Linux)."""
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass  # not Linux: stop() still ends the children in the normal case


class ProcessError(EpuckFleetError):
    """A child process failed; the message names its log file."""


@dataclass
class FleetProcesses:
    scenario: str
    robot_ids: list[int]
    gcs_port: int
    key_path: Path | None
    out_dir: Path
    speed: float = 0.0
    agent_args: dict[int, list[str]] = field(default_factory=dict)
    twin_args: list[str] = field(default_factory=list)
    twin: subprocess.Popen | None = None
    agents: dict[int, subprocess.Popen] = field(default_factory=dict)
    _logs: list = field(default_factory=list)

    def _env(self) -> dict:
        return dict(os.environ, PYTHONPATH=str(ROOT))

    def _log(self, name: str):
        handle = open(self.out_dir / name, "w")
        self._logs.append(handle)
        return handle

    def start(self, timeout_s: float = 60.0) -> None:
        self.out_dir.mkdir(parents=True, exist_ok=True)
        ports = self.out_dir / "bridge-ports.json"
        ports.unlink(missing_ok=True)
        self.twin = subprocess.Popen(
            [sys.executable, "-m", "twin", "serve", "--scenario", self.scenario, "--bridge-port", "0",
             "--ports-file", str(ports), "--wait-for-agents", "--out", str(self.out_dir / "twin"),
             "--speed", str(self.speed), "--link-timeout-s", "10", *self.twin_args],
            cwd=ROOT, env=self._env(), stdout=subprocess.DEVNULL, stderr=self._log("twin.log"),
            preexec_fn=_die_with_parent)
        deadline = time.monotonic() + timeout_s
        while not ports.exists():
            if self.twin.poll() is not None or time.monotonic() > deadline:
                raise ProcessError(f"the twin did not start: see {self.out_dir / 'twin.log'}")
            time.sleep(0.05)
        port_map = json.loads(ports.read_text())
        for rid in self.robot_ids:
            command = [sys.executable, "-m", "agent", "--id", str(rid), "--scenario", self.scenario,
                       "--bridge", f"udpout:127.0.0.1:{port_map[str(rid)]}", "--gcs", f"udpout:127.0.0.1:{self.gcs_port}",
                       "--log", str(self.out_dir / f"agent-{rid}.mcap"), "--stats", str(self.out_dir / f"agent-{rid}.json")]
            command += ["--key", str(self.key_path)] if self.key_path else ["--insecure"]
            command += self.agent_args.get(rid, [])
            self.agents[rid] = subprocess.Popen(command, cwd=ROOT, env=self._env(), stdout=subprocess.DEVNULL,
                                                stderr=self._log(f"agent-{rid}.log"), preexec_fn=_die_with_parent)
        pids = {"twin": self.twin.pid, **{f"agent-{rid}": proc.pid for rid, proc in self.agents.items()}}
        (self.out_dir / "processes.json").write_text(json.dumps(pids, indent=2) + "\n")

    def check(self) -> None:
        """Raise if any child has died."""
        if self.twin is not None and self.twin.poll() is not None:
            raise ProcessError(f"the twin exited with {self.twin.returncode}: see {self.out_dir / 'twin.log'}")
        for rid, proc in self.agents.items():
            if proc.poll() is not None:
                raise ProcessError(f"agent {rid} exited with {proc.returncode}: see {self.out_dir / f'agent-{rid}.log'}")

    def stop(self) -> dict | None:
        """Stop the agents (SIGTERM: they finish their logs), then the twin; return the twin's report."""
        for proc in self.agents.values():
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
        for proc in self.agents.values():
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()
        report = None
        if self.twin is not None:
            if self.twin.poll() is None:
                self.twin.send_signal(signal.SIGINT)
                try:
                    self.twin.wait(timeout=30)
                except subprocess.TimeoutExpired:
                    self.twin.kill()
            path = self.out_dir / "twin" / "report.json"
            report = json.loads(path.read_text()) if path.exists() else None
        for handle in self._logs:
            handle.close()
        return report

    def agent_stats(self, robot_id: int) -> dict | None:
        path = self.out_dir / f"agent-{robot_id}.json"
        return json.loads(path.read_text()) if path.exists() else None
