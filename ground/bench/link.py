"""``python -m ground bench link``: the fleet link under load, clean and lossy.

- **telemetry**: 32 agent processes (``python -m agent --bridge none``, signed) stream all
  eight telemetry messages at 10 Hz each to one ground for 60 s (``--quick``: 5 s);
  loss from MAVLink sequence gaps at the ground (``telemetry_loss_32x10hz``), and the
  ground process's CPU per robot (it relays positions to the other 31 as well).
- **upload**: 100-item mission uploads to one agent, clean and through the netem proxy at
  20 % loss each way; p50 / p99 latency (the p99 figures are the max, and say so in the
  JSON's notes, while there are fewer than 100 uploads: 30 clean and 5 lossy, 5 and 1 in
  ``--quick``).
- **sequence numbers**: one agent streaming at 20 Hz through the proxy, clean and at 20 %
  drop: the loss the ground reads from MAVLink sequence gaps, counted as pymavlink and
  MAVProxy count it (a repeated number is a lap of 255 lost),
  against the true loss the proxy counted (what the agent sent and what reached the ground);
  ``seq_loss_error`` is the difference on the clean link (goal 0; it was 0.996 while every
  packet carried seq 0), ``seq_loss_error_loss20`` at 20 % drop.
- **stock GCS**: MAVProxy (a dev extra) operates one agent on the warehouse twin as a user
  would: ``gcs_ops_ok`` of ``gcs_ops_total`` operations worked (``ground.station.stock_gcs``).
"""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from ground.bench.result import BenchResult, percentile_or_max
from ground.station.fleet_link import FleetLink
from ground.station.netem import Impairment, NetemProxy
from models.fleet import DEFAULT_STREAMS_HZ
from models.mission_items import MissionItem
from models.signing import SigningKey

ROOT = Path(__file__).resolve().parents[2]


def _fleet_scenario(path: Path, robots: int) -> Path:
    """An open 4 x 4 m arena with ``robots`` e-pucks on a grid (validated by the loader)."""
    import yaml

    from models.scenario import load_scenario

    document = {
        "name": f"link-bench-{robots}",
        "arena": {"width_m": 4.0, "height_m": 4.0},
        "chargers": [{"id": "pad", "pose": {"x_m": 0.2, "y_m": 0.2}, "power_w": 2.5}],
        "robots": [{"id": i + 1, "start": {"x_m": 0.5 + 0.4 * (i % 8), "y_m": 0.6 + 0.4 * (i // 8)}, "home_charger": "pad"}
                   for i in range(robots)],
    }
    path.write_text(yaml.safe_dump(document))
    load_scenario(path)
    return path


def _agents(count: int, port: int, key_path: Path, hz: float | None, duration_s: float) -> list[subprocess.Popen]:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    scenario = _fleet_scenario(key_path.with_name(f"fleet{count}.yaml"), max(count, 1))
    command = [sys.executable, "-m", "agent", "--scenario", str(scenario), "--bridge", "none", "--gcs",
               f"udpout:127.0.0.1:{port}", "--key", str(key_path), "--failsafe", "off", "--wall-duration-s", str(duration_s)]
    if hz:
        command += ["--telemetry-hz", str(hz)]
    return [subprocess.Popen(command + ["--id", str(i + 1)], env=env, stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL) for i in range(count)]


def _stop(processes: list[subprocess.Popen]) -> None:
    for proc in processes:
        proc.terminate()
    for proc in processes:
        proc.wait(timeout=20)


def _stock_gcs(quick: bool) -> dict[str, float]:
    """MAVProxy's operations against one agent (``ground.station.stock_gcs``); none when MAVProxy is not installed."""
    from ground.station import stock_gcs

    if stock_gcs.mavproxy_script() is None:
        print("stock GCS: MAVProxy is not installed (pip install '.[dev]'): gcs_ops not measured", flush=True)
        return {}
    results = stock_gcs.run_operations()
    for name, (ok, detail) in results.items():
        print(f"stock GCS: {'ok  ' if ok else 'FAIL'} {name}{': ' + detail if detail else ''}", flush=True)
    ok = sum(1 for good, _ in results.values() if good)
    print(f"stock GCS: {ok} of {len(results)} MAVProxy operations worked", flush=True)
    return {"gcs_ops_ok": ok, "gcs_ops_total": len(results)}


def _mission(n: int) -> list[MissionItem]:
    return [MissionItem.waypoint(0.3 + 0.01 * (i % 100), 0.3, float(i % 3)) for i in range(n)]


def _seq_loss(key: SigningKey, key_path: Path, drops: tuple[float, ...], seconds: float) -> list[tuple[float, float, int]]:
    """For one agent streaming through the proxy at each drop rate in turn: (loss the ground reads from
    sequence gaps, true loss counted at the proxy, packets the agent sent)."""
    out = []
    with FleetLink(key, host="127.0.0.1", port=0) as ground, \
            NetemProxy(("127.0.0.1", ground.port), Impairment(), seed=5) as proxy:
        agents = _agents(1, proxy.port, key_path, 20.0, seconds * len(drops) + 90)
        try:
            ground.wait_for_robots([1], timeout_s=60)
            status, up = ground.status(1), proxy.counters.upstream
            for drop in drops:
                proxy.impairment.drop = drop
                time.sleep(0.5)  # what was in flight at the old rate has arrived
                before = (status.messages, status.packets_expected, status.seq_repeats, up.received)
                time.sleep(seconds)
                after = (status.messages, status.packets_expected, status.seq_repeats, up.received)
                received, expected, repeats, sent = (b - a for a, b in zip(before, after))
                expected += 255 * repeats  # as pymavlink / MAVProxy count a repeated number: a whole lap lost
                out.append((1.0 - received / expected, 1.0 - received / sent, sent))
        finally:
            _stop(agents)
    return out


def run(quick: bool) -> BenchResult:
    """Samples are runs: one measurement window for the telemetry and each sequence-number figure, one
    MAVProxy session, one upload per sample of the upload figures."""
    figures: dict[str, float] = {}
    samples: dict[str, int] = {}
    notes: dict[str, str] = {}
    robots, hz = 32, 10.0
    measure_s = 5.0 if quick else 60.0
    with tempfile.TemporaryDirectory() as tmp:
        key_path = Path(tmp) / "bench.key"
        key = SigningKey.generate()
        key.save(key_path)
        key = SigningKey.load(key_path)
        with FleetLink(key, host="127.0.0.1", port=0, lost_after_s=5.0) as ground:
            agents = _agents(robots, ground.port, key_path, hz, measure_s + 120)
            try:
                ground.wait_for_robots(range(1, robots + 1), timeout_s=90)
                time.sleep(1.0)
                before = {rid: (ground.status(rid).messages, ground.status(rid).packets_expected) for rid in ground.robots}
                cpu0, wall0 = time.process_time(), time.monotonic()
                time.sleep(measure_s)
                cpu, wall = time.process_time() - cpu0, time.monotonic() - wall0
                received = sum(ground.status(r).messages - before[r][0] for r in before)
                expected = sum(ground.status(r).packets_expected - before[r][1] for r in before)
            finally:
                _stop(agents)
        figures["telemetry_loss_32x10hz"] = round(1.0 - received / expected, 5) if expected else 1.0
        figures["telemetry_msgs_per_s"] = round(received / wall, 1)
        figures["ground_cpu_share_per_robot"] = round(cpu / wall / robots, 5)
        figures["relayed_per_s"] = round(ground.stats.relayed / max(wall, 1e-9), 1)
        samples.update(dict.fromkeys(("telemetry_loss_32x10hz", "telemetry_msgs_per_s", "ground_cpu_share_per_robot",
                                      "relayed_per_s"), 1))
        print(f"telemetry: {robots} agents x {len(DEFAULT_STREAMS_HZ)} streams x {hz:g} Hz for {measure_s:g} s: {received} of {expected} packets "
              f"(loss {figures['telemetry_loss_32x10hz']:.3%}), ground CPU {cpu / wall:.1%} "
              f"({figures['ground_cpu_share_per_robot']:.3%} per robot)", flush=True)

        with FleetLink(key, host="127.0.0.1", port=0) as ground:
            clean_ms, lossy_ms = [], []
            agents = _agents(1, ground.port, key_path, None, 600)
            try:
                ground.wait_for_robots([1], timeout_s=60)
                for _ in range(5 if quick else 30):
                    start = time.perf_counter()
                    ground.upload_mission(1, _mission(100))
                    clean_ms.append((time.perf_counter() - start) * 1e3)
            finally:
                _stop(agents)
            with NetemProxy(("127.0.0.1", ground.port), Impairment(drop=0.2), seed=11) as proxy:
                direct = ground.status(1).address
                agents = _agents(1, proxy.port, key_path, None, 900)
                try:
                    deadline = time.monotonic() + 60
                    while ground.status(1).address == direct and time.monotonic() < deadline:
                        time.sleep(0.05)  # the new agent process talks through the proxy
                    for _ in range(1 if quick else 5):
                        start = time.perf_counter()
                        ground.upload_mission(1, _mission(100))
                        lossy_ms.append((time.perf_counter() - start) * 1e3)
                finally:
                    _stop(agents)
        drops = {"seq_loss_error": 0.0, "seq_loss_error_loss20": 0.2}
        measured = _seq_loss(key, key_path, tuple(drops.values()), 3.0 if quick else 30.0)
        for (name, drop), (seq_loss, true_loss, packets) in zip(drops.items(), measured):
            figures[name] = round(abs(seq_loss - true_loss), 5)
            samples[name] = 1
            print(f"sequence numbers at {drop:.0%} drop: a GCS reads {seq_loss:.2%} loss, true loss {true_loss:.2%} "
                  f"({packets} packets): error {figures[name]:.3%}", flush=True)
    gcs = _stock_gcs(quick)
    figures.update(gcs)
    samples.update(dict.fromkeys(gcs, 1))
    for prefix, runs in (("upload100", clean_ms), ("upload100_loss20", lossy_ms)):
        p99, note = percentile_or_max(runs, 0.99)
        figures[f"{prefix}_p50_ms"] = round(statistics.median(runs), 1)
        figures[f"{prefix}_p99_ms"] = round(p99, 1)
        samples[f"{prefix}_p50_ms"] = samples[f"{prefix}_p99_ms"] = len(runs)
        if note:
            notes[f"{prefix}_p99_ms"] = note
    tail = {name: "max" if name in notes else "p99" for name in ("upload100_p99_ms", "upload100_loss20_p99_ms")}
    print(f"upload of 100 items: clean p50 {figures['upload100_p50_ms']:.0f} ms, {tail['upload100_p99_ms']} "
          f"{figures['upload100_p99_ms']:.0f} ms ({len(clean_ms)} runs); 20 % loss p50 "
          f"{figures['upload100_loss20_p50_ms']:.0f} ms, {tail['upload100_loss20_p99_ms']} "
          f"{figures['upload100_loss20_p99_ms']:.0f} ms ({len(lossy_ms)} runs)", flush=True)
    return BenchResult(figures, samples, notes)
