"""The agent process's loop: bridge tick in, decide, wheels out, fleet link and log between."""

from __future__ import annotations

import signal
import sys
import time
from pathlib import Path

from models.bridge import BridgeClient
from models.errors import EpuckFleetError
from models.mavlink_io import mavlink
from models.scenario import Scenario

from agent.battery import BatteryConfig
from agent.core import AgentCore
from agent.telemetry_log import AgentLog
from agent.vehicle import FailsafeConfig, VehicleEndpoint


def load_planner(models_dir: str | None, planner: str):
    """The learned planner, or (None, reason) when it cannot be used."""
    if planner == "astar":
        return None, None
    try:
        from models.learned_planner import LearnedPlanner

        path = Path(models_dir) / "pdqn_general.onnx" if models_dir else None
        return LearnedPlanner(path), None
    except EpuckFleetError as error:
        return None, str(error)


def _write_stats(path: Path, core: AgentCore, tick_s: list[float], log) -> None:
    """Timing and navigation figures for the benchmarks (sense-to-actuate per tick, wall clock)."""
    import json

    import numpy as np

    ticks = np.array(tick_s) * 1e3 if tick_s else np.zeros(1)
    n = max(len(tick_s), 1)
    stats = {
        "ticks": len(tick_s),
        "tick_p50_ms": float(np.percentile(ticks, 50)), "tick_p99_ms": float(np.percentile(ticks, 99)),
        "tick_mean_ms": float(ticks.mean()),
        **{f"{stage}_mean_ms": seconds * 1e3 / n for stage, seconds in core.timing.items()},
        "legs": core.nav.stats.legs, "plans": core.nav.stats.plans, "fallbacks": core.nav.stats.fallbacks,
        "policy_moves": core.nav.stats.moves, "shielded_moves": core.nav.stats.shielded,
        "replans_avoid": core.nav.stats.replans_avoid, "replans_stall": core.nav.stats.replans_stall,
        "emergency_stops": core.counters.emergency_stops, "detections": core.counters.detections,
        "camera_detections": core.counters.camera_detections, "actor_ticks": core.counters.actor_ticks,
        "battery_returns": core.counters.battery_returns, "charges": core.counters.charges,
        "pad_releases": core.counters.pad_releases, "evasions": core.counters.evasions, "battery_margin": round(core.battery.margin, 3),
        "log_messages": log.messages if log else 0,
        "log_total_mean_ms": (log.seconds_spent * 1e3 / n) if log else 0.0,  # all MCAP writes, MAVLink included
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(stats, indent=2) + "\n")


def _load_onnx(models_dir: str | None, name: str, load):
    """``load`` applied to ``name``.onnx in ``models_dir`` (else the shipped one), or (None, reason)."""
    from models.onnx_policy import shipped_model

    try:
        return load(Path(models_dir) / f"{name}.onnx" if models_dir else shipped_model(name)), None
    except EpuckFleetError as error:
        return None, str(error)


def load_detector(models_dir: str | None, perception: str):
    """The camera detector, or (None, reason) when it cannot be used; (None, None) for IR only."""
    if perception == "ir":
        return None, None
    from models.onnx_detector import OnnxDetector

    return _load_onnx(models_dir, "vit_detector", OnnxDetector.load)


def load_actor(models_dir: str | None, controller: str):
    """The MADDPG actor, or (None, reason) when it cannot be used; (None, None) for the classical controller."""
    if controller == "classical":
        return None, None
    from models.onnx_actor import OnnxActor

    return _load_onnx(models_dir, "maddpg_actor", OnnxActor.load)


def run_agent(robot_id: int, scenario: Scenario, bridge_url: str, gcs_url: str, key, failsafe: FailsafeConfig,
              log_path: Path | None, models_dir: str | None = None, planner: str = "pdqn",
              battery: BatteryConfig | None = None, streams_hz=None, duration_s: float | None = None,
              idle_timeout_s: float = 30.0, stats_path: Path | None = None, perception: str = "vit",
              controller: str = "maddpg") -> int:
    stop = {"now": False}

    def _stop(signum, frame):  # noqa: ARG001
        stop["now"] = True

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    learned, model_error = load_planner(models_dir, planner)
    detector, detector_error = load_detector(models_dir, perception)
    actor, actor_error = load_actor(models_dir, controller)
    model_error = "; ".join(e for e in (model_error, detector_error, actor_error) if e) or None
    log = AgentLog(log_path, robot_id) if log_path else None
    started = time.monotonic()
    try:
        with VehicleEndpoint(robot_id, scenario, gcs_url, key, failsafe, streams_hz) as vehicle, \
                BridgeClient(bridge_url, robot_id) as bridge:
            if log is not None:
                vehicle.log_hook = log.mavlink
            if model_error:
                vehicle.arm_blocker = f"model check failed: {model_error}"
                print(f"agent {robot_id}: {vehicle.arm_blocker}", file=sys.stderr, flush=True)
            core = AgentCore(scenario, robot_id, vehicle, learned, battery, log, detector, actor)
            core.nav.shield = planner != "pdqn-unshielded"
            start = scenario.robot(robot_id).start
            vehicle.state.x_m, vehicle.state.y_m = start.x_m, start.y_m
            if model_error:
                vehicle.statustext(mavlink.MAV_SEVERITY_CRITICAL, f"arming blocked: {vehicle.arm_blocker}")
            core._event(f"agent {robot_id} up: scenario {scenario.name}, planner {planner if learned else 'astar'}")
            last_tick = time.monotonic()
            tick_s: list[float] = []
            while not stop["now"] and (duration_s is None or time.monotonic() - started < duration_s):
                frame = bridge.recv_frame(0.05)
                vehicle.poll(0.0)
                if frame is None:
                    if time.monotonic() - last_tick > idle_timeout_s:
                        print(f"agent {robot_id}: no bridge tick for {idle_timeout_s:g} s; exiting", file=sys.stderr)
                        break
                    continue
                last_tick = time.monotonic()
                sensed = time.perf_counter()
                left, right, grip = core.tick(frame)
                if grip is not None:
                    bridge.gripper(grip)
                bridge.send_wheels(frame.time_usec, left, right)
                tick_s.append(time.perf_counter() - sensed)
            if stats_path is not None:
                _write_stats(stats_path, core, tick_s, log)
    finally:
        if log is not None:
            log.close()
    return 0
