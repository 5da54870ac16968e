"""``python -m agent --probe`` as its own process against a twin serving the bridge."""

from __future__ import annotations

import os
import subprocess
import sys
import threading
from pathlib import Path

from models.scenario import load_scenario
from twin.bridge_server import BridgeConfig, LockstepBridge
from twin.world import World, WorldConfig

ROOT = Path(__file__).resolve().parents[2]


def test_probe_reads_the_bridge_and_keeps_lockstep_going():
    scenario = load_scenario("greenhouse")
    with World(scenario, WorldConfig()) as world, LockstepBridge(world, BridgeConfig(base_port=0), say=lambda t: None) as bridge:
        stop = threading.Event()

        def serve():
            while not stop.is_set():
                bridge.step()

        thread = threading.Thread(target=serve, daemon=True)
        thread.start()
        try:
            result = subprocess.run(
                [sys.executable, "-m", "agent", "--id", "2", "--scenario", "greenhouse", "--probe", "--ticks", "10",
                 "--bridge", f"udpout:127.0.0.1:{bridge.ports[2]}"],
                cwd=ROOT, env=dict(os.environ, PYTHONPATH=str(ROOT)), capture_output=True, text=True, timeout=60,
            )
        finally:
            stop.set()
            thread.join(timeout=10)
    assert result.returncode == 0, result.stderr
    lines = [line for line in result.stdout.splitlines() if line.startswith("t=")]
    assert len(lines) == 10
    assert "x= 0.540 y= 0.060" in lines[0]  # robot 2's start in greenhouse.yaml
    assert "battery  60%" in lines[0]


def test_unknown_robot_and_missing_key_are_clear_errors():
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    result = subprocess.run([sys.executable, "-m", "agent", "--id", "9", "--scenario", "greenhouse"],
                            cwd=ROOT, env=env, capture_output=True, text=True, timeout=60)
    assert result.returncode == 2 and "robot 9 is not in scenario greenhouse" in result.stderr
    result = subprocess.run([sys.executable, "-m", "agent", "--id", "1", "--scenario", "greenhouse"],
                            cwd=ROOT, env=env, capture_output=True, text=True, timeout=60)
    assert result.returncode == 2 and "--key FILE is required" in result.stderr and "--insecure" in result.stderr
