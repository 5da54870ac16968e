"""The twin's command line as separate OS processes, and its MCAP ground truth."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

from mcap.reader import make_reader

ROOT = Path(__file__).resolve().parents[2]
ENV = dict(os.environ, PYTHONPATH=str(ROOT))


def _python(*args, **kwargs):
    return subprocess.run([sys.executable, *args], cwd=ROOT, env=ENV, capture_output=True, text=True, timeout=120, **kwargs)


def _topics(path: Path) -> dict[str, int]:
    counts: dict[str, int] = {}
    with open(path, "rb") as stream:
        reader = make_reader(stream)
        schemas = {s.name for s in reader.get_summary().schemas.values()}
        for schema, channel, message in reader.iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            assert schema.encoding == "jsonschema" and channel.message_encoding == "json"
            json.loads(message.data)
    assert {"foxglove.PoseInFrame", "foxglove.SceneUpdate", "foxglove.Log", "epuck.Battery"} <= schemas
    return counts


def test_scripted_run_prints_a_report_and_writes_ground_truth(tmp_path):
    out = tmp_path / "run"
    result = _python("-m", "twin", "run", "--scenario", "greenhouse", "--sim-duration-s", "6", "--out", str(out))
    assert result.returncode == 0, result.stderr
    assert "tasks" in result.stdout and "real-time factor" in result.stdout
    report = json.loads((out / "report.json").read_text())
    assert report["sim_time_s"] == 6.0 and report["path_length_m"] > 0.1
    counts = _topics(out / "truth.mcap")
    assert counts["/truth/pose/robot/1"] == 120  # 6 s at 20 Hz
    assert counts["/truth/battery/2"] == 120


def test_serve_with_a_driver_process_in_lockstep(tmp_path):
    ports = tmp_path / "ports.json"
    out = tmp_path / "serve"
    twin = subprocess.Popen(
        [sys.executable, "-m", "twin", "serve", "--scenario", "warehouse", "--robots", "1", "--bridge-port", "0",
         "--ports-file", str(ports), "--sim-duration-s", "3", "--wait-for-agents", "--out", str(out)],
        cwd=ROOT, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    try:
        deadline = time.monotonic() + 60
        while not ports.exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        port = json.loads(ports.read_text())["1"]
        drive = _python("-m", "twin", "drive", "--scenario", "warehouse", "--id", "1",
                        "--bridge", f"udpout:127.0.0.1:{port}", "--wall-max-idle-s", "3")
        assert drive.returncode == 0, drive.stderr
        assert "frames=60" in drive.stdout  # 3 s at 20 Hz, every tick answered
        _, err = twin.communicate(timeout=60)
    finally:
        twin.kill()
    assert twin.returncode == 0, err
    assert "robot 1 joined lockstep" in err
    report = json.loads((out / "report.json").read_text())
    assert report["sim_time_s"] == 3.0 and report["path_length_m"] > 0.05
    assert _topics(out / "truth.mcap")["/truth/pose/robot/1"] == 60


def test_bad_scenario_exits_non_zero_naming_the_field(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text((ROOT / "models/scenarios/greenhouse.yaml").read_text().replace("power_w: 2.5", "power_w: 2.5 Wh"))
    result = _python("-m", "twin", "scenario", str(bad))
    assert result.returncode == 2
    assert "bad.yaml: chargers[0].power_w" in result.stderr and "expected power" in result.stderr


def test_scenario_command_dumps_a_generated_scenario_that_reloads(tmp_path):
    dump = tmp_path / "r7.yaml"
    result = _python("-m", "twin", "scenario", "random:7", "--show", "--dump", str(dump))
    assert result.returncode == 0, result.stderr
    from models.scenario import load_scenario

    assert load_scenario(dump).robots == load_scenario("random:7").robots
