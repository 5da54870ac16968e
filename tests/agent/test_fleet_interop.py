"""Interoperability: a GCS written with plain pymavlink (no project code) flies an agent process."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_a_stock_pymavlink_gcs_uploads_arms_and_starts(tmp_path):
    key = tmp_path / "fleet.key"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    assert subprocess.run([sys.executable, "-m", "ground", "keygen", str(key)], cwd=ROOT, env=env,
                          capture_output=True, timeout=60).returncode == 0
    gcs = subprocess.Popen([sys.executable, str(Path(__file__).with_name("stock_gcs.py")), str(key)],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=dict(os.environ))
    agent = None
    try:
        port = int(gcs.stdout.readline())
        agent = subprocess.Popen(
            [sys.executable, "-m", "agent", "--id", "1", "--scenario", "warehouse", "--bridge", "none",
             "--gcs", f"udpout:127.0.0.1:{port}", "--key", str(key), "--wall-duration-s", "40"],
            cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        out, err = gcs.communicate(timeout=60)
    finally:
        gcs.kill()
        if agent is not None:
            agent.kill()
            agent_err = agent.communicate()[1]
    assert gcs.returncode == 0, f"{out}\n{err}\nagent: {agent_err}"
    assert "mission uploaded" in out and "armed and started" in out and out.strip().endswith("OK")
    assert "position 0.85 0.45" in out  # robot 1's start (0.45, 0.85) m in NED: north 0.85, east 0.45
    assert key.read_text().strip() not in agent_err
