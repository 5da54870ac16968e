"""Every bad port, URL and file on a command line ends in one error line and exit 2, never a traceback."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from models.signing import SigningKey

ROOT = Path(__file__).resolve().parents[1]
ENV = dict(os.environ, PYTHONPATH=str(ROOT))
AGENT = ["agent", "--id", "1", "--scenario", "warehouse", "--bridge", "none", "--log", "none"]

# (command after `python -m`, text the error line must contain); {dir} is a folder of prepared files
BAD = {
    "twin-bridge-port": (["twin", "serve", "--bridge-port", "70000"], "--bridge-port"),
    "twin-host": (["twin", "serve", "--host", "nohost.invalid"], "--host"),
    "twin-latin1-scenario": (["twin", "scenario", "{dir}/latin1.yaml"], "latin1.yaml"),
    "twin-deep-scenario": (["twin", "scenario", "{dir}/deep.yaml"], "deep.yaml"),
    "twin-empty-scenario": (["twin", "scenario", "{dir}/empty.yaml"], "empty.yaml"),
    "twin-list-scenario": (["twin", "scenario", "{dir}/list.yaml"], "list.yaml"),
    "netem-listen": (["ground", "netem", "--listen", "99999", "--to", "127.0.0.1:14550"], "--listen"),
    "netem-to-no-port": (["ground", "netem", "--listen", "0", "--to", "127.0.0.1"], "--to"),
    "netem-to-bad-port": (["ground", "netem", "--listen", "0", "--to", "127.0.0.1:0"], "--to"),
    "netem-to-no-host": (["ground", "netem", "--listen", "0", "--to", "nohost:1"], "nohost"),
    "agent-id-0": (["agent", "--id", "0", "--scenario", "warehouse", "--insecure"], "--id"),
    "agent-gcs-scheme": ([*AGENT, "--gcs", "tcp:127.0.0.1:14550", "--insecure"], "--gcs"),
    "agent-gcs-port": ([*AGENT, "--gcs", "udpout:127.0.0.1:70000", "--insecure"], "--gcs"),
    "agent-gcs-host": ([*AGENT, "--gcs", "udpout:nohost.invalid:14550", "--insecure"], "--gcs"),
    "agent-bridge": (["agent", "--id", "1", "--scenario", "warehouse", "--bridge", "udpout:127.0.0.1", "--insecure"],
                     "--bridge"),
    "agent-fraction": ([*AGENT, "--reserve-frac", "1.5", "--insecure"], "--reserve-frac"),
    "agent-missing-key": ([*AGENT, "--key", "{dir}/missing.key"], "--key"),
    "agent-open-key": ([*AGENT, "--key", "{dir}/open.key"], "chmod 600"),
    "agent-latin1-scenario": (["agent", "--id", "1", "--scenario", "{dir}/latin1.yaml", "--insecure"], "latin1.yaml"),
    "replay-stream-to": (["ground", "replay", "stream", "{dir}/none.mcap", "--to", "udp://127.0.0.1:99999"], "--to"),
    "replay-stream-open-key": (["ground", "replay", "stream", "{dir}/none.mcap", "--key", "{dir}/open.key"],
                               "chmod 600"),
    "keygen-into-folder": (["ground", "keygen", "{dir}"], "folder"),
    "run-port": (["ground", "run", "--scenario", "warehouse", "--insecure", "--port", "99999"], "--port"),
    "run-open-key": (["ground", "run", "--scenario", "warehouse", "--key", "{dir}/open.key", "--out", "{dir}/run"],
                     "chmod 600"),
    "run-missing-key": (["ground", "run", "--scenario", "warehouse", "--key", "{dir}/missing.key"], "missing.key"),
    "run-netem": (["ground", "run", "--scenario", "warehouse", "--insecure", "--netem", "drop=2"], "--netem"),
    "run-bad-plan": (["ground", "run", "--scenario", "warehouse", "--insecure", "--out", "{dir}/badplan"], "plan.json"),
    "demo-netem": (["ground", "demo", "--netem", "loss=0.1"], "--netem"),
    "demo-scenario": (["ground", "demo", "--scenario", "{dir}/latin1.yaml", "--out", "{dir}/demo"], "latin1.yaml"),
}


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("cli")
    (folder / "latin1.yaml").write_bytes("name: caf\u00e9\n".encode("latin-1"))
    (folder / "deep.yaml").write_text("[" * 5000 + "]" * 5000 + "\n")
    (folder / "empty.yaml").write_text("# nothing here\n")
    (folder / "list.yaml").write_text("- 1\n- 2\n")
    SigningKey.generate().save(folder / "open.key")
    (folder / "open.key").chmod(0o644)
    (folder / "badplan").mkdir()
    (folder / "badplan" / "plan.json").write_text("{not json")
    return folder


def _run(argv: list[str], timeout_s: float = 60.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", *argv], cwd=ROOT, env=ENV, capture_output=True, text=True,
                          timeout=timeout_s)


@pytest.mark.parametrize("case", sorted(BAD))
def test_a_bad_argument_gives_one_error_line_and_exit_2(case, files):
    argv, named = BAD[case]
    result = _run([arg.replace("{dir}", str(files)) for arg in argv])
    assert "Traceback" not in result.stderr, result.stderr
    assert result.returncode == 2, result.stderr
    errors = [line for line in result.stderr.splitlines() if "error:" in line]
    assert len(errors) == 1 and named in errors[0], result.stderr
    assert result.stderr.rstrip().endswith(errors[0]), result.stderr  # nothing after the error line


def test_the_open_key_is_accepted_with_the_override(files):
    result = _run([*AGENT, "--key", str(files / "open.key"), "--allow-open-key", "--gcs", "udpout:127.0.0.1:9",
                   "--wall-duration-s", "0.5"])
    assert result.returncode == 0, result.stderr


def test_netem_resolves_its_target_and_runs(files):
    proxy = subprocess.Popen([sys.executable, "-m", "ground", "netem", "--listen", "0", "--to", "localhost:9"],
                             cwd=ROOT, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        first = proxy.stdout.readline()
    finally:
        proxy.kill()
        proxy.communicate(timeout=30)
    assert first.startswith("netem: 127.0.0.1:") and "-> 127.0.0.1:9 " in first, first
